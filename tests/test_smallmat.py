"""Small inverses without numpy's all-columns solve (engine/core/smallmat.py).

``numpy.linalg.inv`` (and ``solve`` against a matrix) wake the helper
threads of numpy's OpenBLAS, which then spin for about 0.1 CPU-seconds in
the process that starts the render, beside its workers.  The render path
of that process and the exporter use ``smallmat.inverse`` instead; these
tests prove it equal to ``inv`` and check that a render on processes, the
camera and the exporter's world transform call neither ``inv`` nor a
many-column ``solve`` (the check fails with ``np.linalg.inv`` back in the
camera: ``test_the_check_sees_an_inv``).
"""
import numpy as np
import pytest

from engine.core import camera as camera_mod
from engine.core.renderer import render
from engine.core.settings import RenderSettings
from engine.core.smallmat import inverse
from scenes import assemble, box, look_at, materials, quad
from engine.core.scene_data import DIFFUSE, EnvironmentData


@pytest.mark.parametrize("n", [2, 3, 4])
def test_inverse_is_numpys(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        m = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 3)
        assert np.allclose(inverse(m), np.linalg.inv(m), rtol=1e-12, atol=0)
        assert np.allclose(inverse(m) @ m, np.eye(n), atol=1e-9)
    with pytest.raises(np.linalg.LinAlgError):
        inverse(np.diag([1.0, 0.0, 2.0]))
    with pytest.raises(np.linalg.LinAlgError):
        inverse(np.ones((2, 3)))


def _forbid_many_column_solves(monkeypatch):
    calls = []
    solve = np.linalg.solve

    def no_inv(*a, **k):
        calls.append("inv")
        raise AssertionError("np.linalg.inv called in the render's own process")

    def one_column_solve(a, b):
        if np.ndim(b) != 1:
            calls.append("solve")
            raise AssertionError("a many-column solve in the render's own process")
        return solve(a, b)

    monkeypatch.setattr(np.linalg, "inv", no_inv)
    monkeypatch.setattr(np.linalg, "solve", one_column_solve)
    return calls


def _scene():
    cam = look_at((3.0, -4.0, 2.5), (0, 0, 0.4), width=16, height=12)
    parts = [(*quad((0, 0, 0), 6.0), 0), (*box((-0.6, -0.6, 0.0), (0.6, 0.6, 1.0)), 0)]
    return assemble(parts, cam, EnvironmentData(color=np.array([0.9, 0.8, 1.0])),
                    materials((DIFFUSE, (0.7, 0.7, 0.7))))


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_the_parent_of_a_render_never_inverts_with_numpys_inv(method, monkeypatch):
    calls = _forbid_many_column_solves(monkeypatch)
    s = RenderSettings(method=method, samples=1, threads=1, seed=3, max_bounces=2)
    r = render(_scene(), s, processes=True)
    assert r.stats["worker_mode"] == "processes" and r.image.mean() > 0
    assert calls == []


def test_the_exporters_world_transform_never_uses_inv(monkeypatch):
    from engine import export
    calls = _forbid_many_column_solves(monkeypatch)
    co = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    nrm = np.tile(np.array([0.0, 0.0, 1.0]), (1, 3, 1))
    m = np.diag([2.0, 3.0, 0.5, 1.0])
    m[:3, 3] = (1.0, 2.0, 3.0)
    wco, _, wn, _, _ = export._to_world((co, np.array([[0, 1, 2]]), nrm, np.zeros(1, int), None), m)
    assert np.allclose(wco[1], (3.0, 2.0, 3.0))
    assert np.allclose(wn[0, 0] / np.linalg.norm(wn[0, 0]), (0, 0, 1))
    assert calls == []


def test_the_check_sees_an_inv(monkeypatch):
    """The wrong variant: the camera inverting with ``np.linalg.inv`` again."""
    monkeypatch.setattr(camera_mod, "inverse", lambda m: np.linalg.inv(m))
    calls = _forbid_many_column_solves(monkeypatch)
    with pytest.raises(AssertionError):
        render(_scene(), RenderSettings(method="PATH", samples=1, threads=1, seed=3),
               processes=True)
    assert calls == ["inv"]
