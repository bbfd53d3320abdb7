"""The light paths' lane kernels ((3, n) float32, issue 11) against the (n, 3)
float64 reference implementations they stand beside: the adjoint BSDF
(sampling and camera connections), the camera projection, the shadow ray to
the camera, and the light streams' shared lane seed.

Deterministic checks (no Monte Carlo): the same inputs through both, equal
to float32 precision (or exactly, where the arithmetic is the same); each
comparison is also shown to catch a deliberately wrong input.
"""
import numpy as np
import pytest

from engine.core import bsdf, sampler as S
from engine.core.accel import Accel
from engine.core.camera import Camera
from engine.core.light_tracer import connection_f
from engine.core.scene_data import DIFFUSE

import scenes as T
from lane_inputs import kind_mix, lanes, pair_mix

F32 = np.float32


@pytest.mark.parametrize("wrong", [False, True])
def test_sample3_importance_is_sample_in_importance_mode(wrong):
    """``wrong``: the radiance kernel's weights (no adjoint factor, 1/eta^2)."""
    kind, wo, ng, ns, color, ior, alpha, u, b = kind_mix(np.random.default_rng(16))
    wi, weight, pdf, delta, valid = bsdf.sample(kind, color, ior, wo, ng, ns, u, bsdf.IMPORTANCE,
                                                alpha=alpha)
    kernel = bsdf.sample3 if wrong else bsdf.sample3_importance
    wi3, w3, p3, v3 = kernel(b, lanes(color), ior.astype(F32), alpha.astype(F32),
                             lanes(wo), lanes(ng), lanes(ns), lanes(u))
    ok = valid & v3
    assert np.allclose(wi3.T[ok], wi[ok], atol=2e-4)
    assert (valid != v3).mean() < 2e-3 and np.allclose(p3[ok], pdf[ok], rtol=2e-3, atol=1e-5)
    # diffuse light from below the shading hemisphere carries nothing
    below = (kind == DIFFUSE) & (np.einsum("ij,ij->i", wo, bsdf.facing(wo, ng, ns)[1]) <= 0)
    assert below.sum() > 20
    same = np.allclose(w3.T[ok], weight[ok], rtol=2e-3, atol=1e-5)
    assert same != wrong


@pytest.mark.parametrize("wrong", [False, True])
def test_connect3_is_connection_f(wrong):
    """``wrong``: the radiance form (f |wi.ns|) for the same pair."""
    nd = 900
    kind, wo, wi, ng, ns, color, alpha = pair_mix(np.random.default_rng(17), nd)
    f, _, _ = connection_f(kind, color, alpha, wo, wi, ng, ns, bsdf.IMPORTANCE)
    if wrong:
        f3, _ = bsdf.eval3(lanes(color), alpha.astype(F32), lanes(wo), lanes(wi),
                           lanes(ng), lanes(ns), nd)
    else:
        f3 = bsdf.connect3(lanes(color), alpha.astype(F32), lanes(wo), lanes(wi),
                           lanes(ng), lanes(ns), nd)
    assert (f > 0).any(axis=1).mean() > 0.2
    assert np.allclose(f3.T, f, rtol=2e-3, atol=1e-5) != wrong


def _camera():
    return Camera(T.look_at((3.0, -4.0, 2.5), (0.0, 0.3, 0.2), width=64, height=48))


def _ortho_camera():
    from test_camera_ortho import ortho_camera
    cam = Camera(ortho_camera((3.0, -4.0, 2.5), (0.0, 0.3, 0.2), scale=6.0, width=64, height=48))
    assert cam.orthographic
    return cam


# (camera, seed of the points, a pixel's worth of displacement for ``wrong``)
PROJECTIONS = {"pinhole": (_camera, 18, 0.02), "orthographic": (_ortho_camera, 36, 0.1)}


@pytest.mark.parametrize("wrong", [False, True])
@pytest.mark.parametrize("kind", list(PROJECTIONS))
def test_project3_is_project(kind, wrong):
    """The same pixels, masks, cosines and distances, and the same
    shadow-ray lengths to the camera, for a pinhole and an orthographic
    camera; ``wrong`` projects points moved by a pixel's worth."""
    make, seed, shift = PROJECTIONS[kind]
    cam = make()
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(20000, 3)) * 2.0
    pix, ok, cos_t, dist, to_cam = cam.project(p)
    q = p + (0.0, shift, 0.0) if wrong else p
    pix3, ok3, cos3, dist3, to3 = cam.project3(np.ascontiguousarray(q.T))
    assert ok.mean() > 0.2
    # the same pixel except where round-off moves a point across a pixel edge
    agree = (ok == ok3).mean() > 0.999 and (pix[ok & ok3] == pix3[ok & ok3]).mean() > 0.999
    assert agree != wrong
    if not wrong:
        assert np.allclose(cos3, cos_t) and np.allclose(dist3, dist)
        assert np.allclose(to3.T, to_cam, atol=1e-6)
        o = np.ascontiguousarray(p.T)
        assert np.allclose(cam.connection_tmax3(o, dist3), cam.connection_tmax(p, dist))


@pytest.mark.parametrize("wrong", [False, True])
def test_occluded3_tmax_is_occluded(wrong):
    """Shadow rays from points around a box towards the camera, some blocked
    by the box and some not; ``wrong`` asks the lanes query for twice the
    distance, so blockers behind the camera count."""
    scene = T.assemble([(*T.box((-1, -1, -1), (1, 1, 1)), 0), (*T.box((-1.5, 4.5, -1), (1.5, 6.0, 1)), 0)],
                       T.look_at((0, 10, 0), (0, 0, 0)))
    accel = Accel(scene)
    rng = np.random.default_rng(19)
    n = 4000
    o = rng.uniform(-3, 3, size=(n, 3))
    target = np.array([0.0, 5.2, 0.0]) + rng.normal(size=(n, 3)) * 2.0
    d = target - o
    dist = np.linalg.norm(d, axis=1)
    d /= dist[:, None]
    d = d.astype(F32).astype(np.float64)
    tmax = 0.5 * dist
    skip = np.zeros(n, np.int64)                    # a triangle of the first box
    ref = accel.occluded(o, d, tmax, skip)
    got = accel.occluded3_tmax(np.ascontiguousarray(o.T), lanes(d),
                               2.0 * tmax if wrong else tmax, skip)
    assert 0.1 < ref.mean() < 0.9
    assert ((got == ref).mean() > 0.999) != wrong


def test_a_shared_lane_stream_is_the_per_lane_stream():
    """Light paths (one lane, an index per photon): the lane's seed hashed
    once gives the same numbers as per row; a different lane does not."""
    for kind in ("SOBOL", "RANDOM"):
        s = S.make_sampler(kind, 7)
        n = 3000
        photons = np.arange(500, 500 + n)
        shared = s.stream(np.zeros(n, np.int64), photons)
        assert shared._one_seed is not None
        rows = np.arange(0, n, 3)
        for dim, k in ((0, 4), (12, 2), (S.QMC_DIMS + 4, 4)):
            per_row = [s.stream(np.zeros(1, np.int64), photons[i:i + 1]).draw32(dim, k)[:, 0]
                       for i in rows[:50]]
            assert np.array_equal(shared.draw32(dim, k, rows)[:, :50], np.array(per_row).T)
            assert np.array_equal(shared.draw(dim, k, rows), shared.draw32(dim, k, rows).T)
        other = s.stream(np.ones(n, np.int64), photons)
        assert not np.array_equal(shared.draw32(0, 4), other.draw32(0, 4))
