"""Small inverses without numpy's all-columns solve (engine/core/smallmat.py).

``numpy.linalg.inv`` (and ``solve`` against a matrix) wake the helper
threads of numpy's OpenBLAS, which then spin for about 0.1 CPU-seconds in
the process that starts the render, beside its workers.  The render path
of that process and the exporter use ``smallmat.inverse`` instead; these
tests prove it equal to ``inv`` and check that a render on processes, the
camera and the exporter's world transform call neither ``inv`` nor a
many-column ``solve`` (the check fails with ``np.linalg.inv`` back in the
camera: ``test_the_check_sees_an_inv``).  The kernels' products of many
3-vectors (``dot_rows``, ``rotate_rows``, ``times_matrix``) are numpy's, and
a render on threads leaves OpenBLAS's helper threads asleep (that check
fails with the plane's area back on ``@``).
"""
import os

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


def _scene(width=16, height=12):
    cam = look_at((3.0, -4.0, 2.5), (0, 0, 0.4), width=width, height=height)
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


# --- the kernels on threads ----------------------------------------------------------
def test_row_products_are_numpys():
    from engine.core.smallmat import dot_rows, rotate_rows, times_matrix
    rng = np.random.default_rng(7)
    a, m = rng.normal(size=(500, 3)), rng.normal(size=(3, 3))
    assert np.allclose(dot_rows(a, m[0]), a @ m[0], rtol=1e-12, atol=1e-12)
    assert np.allclose(dot_rows(a.reshape(50, 10, 3), m[1]), (a @ m[1]).reshape(50, 10),
                       rtol=1e-12, atol=1e-12)
    assert np.allclose(times_matrix(a, m), a @ m, rtol=1e-12, atol=1e-12)
    x = rng.normal(size=(3, 400)).astype(np.float32)
    r = rotate_rows(m, x)
    assert r.dtype == np.float32 and np.allclose(r, m.astype(np.float32) @ x, rtol=1e-5,
                                                 atol=1e-5)
    assert not np.allclose(times_matrix(a, m), a @ m.T)          # the check sees a transpose


def _spin_after(fn):
    """CPU of the threads this process had before ``fn`` over it and 0.3 s after."""
    import time
    from bench.bench_parent import other_threads, threads_cpu
    before = other_threads()
    time.sleep(0.3)
    c0 = threads_cpu(before)
    fn()
    time.sleep(0.3)
    return threads_cpu(before) - c0


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads /proc (Linux)")
@pytest.mark.parametrize("method", ["LIGHT", "BIDIR", "VCM"])
def test_a_render_on_threads_leaves_openblas_asleep(method, monkeypatch):
    """On threads (the fallback, the Rendered viewport: Blender's own
    process) the kernels make no BLAS call that wakes OpenBLAS's helper
    threads (smallmat.dot_rows and friends instead of (n, 3) @ (3,)): the
    threads this process had before the render use no CPU during it.  Skipped
    where one gemv does not wake them (an OpenBLAS on one thread).  The check
    fails with the plane's area back on ``@``."""
    from engine.core import plane
    big = np.random.default_rng(0).random((262144, 3))
    if _spin_after(lambda: big @ np.ones(3)) < 0.03:
        pytest.skip("numpy's BLAS does not wake helper threads here")
    sc = _scene()
    s = RenderSettings(method=method, samples=2, threads=2, seed=3, max_bounces=3)
    assert _spin_after(lambda: render(sc, s, processes=False)) < 0.03
    if method == "LIGHT":         # the wrong variant: one (n, 3) @ (3,) per emission
        monkeypatch.setattr(plane.BoxesRegion, "area",
                            lambda self, w: np.abs(plane._dirs(w)) @ self._face_sum)
        big_sc = _scene(160, 120)
        assert _spin_after(lambda: render(big_sc, s, processes=False)) >= 0.03
