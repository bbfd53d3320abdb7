"""The accel's and the orthographic camera's lane kernels ((3, n) lanes,
issue 11) against the (n, 3) float64 queries they stand beside: hit records
(``surface3``), ray origins off a surface (``spawn3``), closest hits that
skip the triangle a ray leaves (``intersect3``); the cameras' projections,
pinhole and orthographic, are in test_light_lanes.py.

Deterministic checks: the same inputs through both, equal to float32
precision (or exactly, where the arithmetic is the same); each comparison
is also shown to catch a deliberately wrong input.
"""
import numpy as np
import pytest

from engine.core.accel import Accel

import scenes as T
from lane_inputs import lanes

F32 = np.float32


def _scene():
    """A smooth ball, a box and a coarse ball with smooth normals (shading and
    geometric normals apart by up to ~40 degrees)."""
    parts = [(*T.uv_sphere((0, 0, 0.8), 0.8, 24, 12), 0), (*T.box((1.2, -0.5, 0), (2.2, 0.5, 1)), 0),
             (*T.uv_sphere((-1.8, 0.3, 0.6), 0.6, 5, 3), 0)]
    return T.assemble(parts, T.look_at((0, -6, 2), (0, 0, 0.5)))


def _rays(n, seed):
    """Rays from a shell around the scene towards points near it, as float32
    directions (what the lanes carry)."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o *= 5.0 / np.linalg.norm(o, axis=1)[:, None]
    d = rng.normal(size=(n, 3)) * 0.8 + (0.0, 0.0, 0.6) - o
    d /= np.linalg.norm(d, axis=1)[:, None]
    return o, d.astype(F32).astype(np.float64)


@pytest.mark.parametrize("wrong", [False, True])
def test_surface3_is_surface(wrong):
    """The same positions, geometric and shading normals and materials from
    the same hits; ``wrong`` reads the neighbouring triangle's records."""
    accel = Accel(_scene())
    o, d = _rays(6000, 31)
    h = accel.intersect(o, d)
    assert 0.3 < h.hit.mean() < 0.95
    p, ng, ns, mid = accel.surface(h, np.nonzero(h.hit)[0])
    prim = h.prim[h.hit]
    u, v = h.u[h.hit].astype(F32), h.v[h.hit].astype(F32)
    if wrong:
        prim = (prim + 1) % accel.num_prims
    p3, ng3, ns3, mid3 = accel.surface3(prim, u, v)
    same = (np.allclose(p3.T, p, atol=1e-6) and np.allclose(ng3.T, ng, atol=1e-6)
            and np.allclose(ns3.T, ns, atol=1e-6) and np.array_equal(mid3, mid))
    assert same != wrong


@pytest.mark.parametrize("wrong", [False, True])
def test_spawn3_is_spawn(wrong):
    """Origins on the side the new direction leaves towards, at the same
    offset (exactly the same arithmetic up to float32 normals); ``wrong``
    flips the directions, so the origins move to the other side."""
    accel = Accel(_scene())
    o, d = _rays(6000, 32)
    h = accel.intersect(o, d)
    p, ng, _, _ = accel.surface(h, np.nonzero(h.hit)[0])
    ng = ng.astype(F32).astype(np.float64)
    rng = np.random.default_rng(33)
    w = rng.normal(size=p.shape)
    w /= np.linalg.norm(w, axis=1)[:, None]
    w = w.astype(F32).astype(np.float64)
    ref = accel.spawn(p, ng, w)
    got = accel.spawn3(np.ascontiguousarray(p.T), lanes(ng), lanes(-w if wrong else w))
    assert np.allclose(got.T, ref, rtol=0, atol=1e-12) != wrong


@pytest.mark.parametrize("wrong", [False, True])
def test_intersect3_with_a_skip_is_intersect(wrong):
    """Rays that start exactly on a surface (no offset) along a random
    direction and skip the triangle they leave: the same next triangle as
    ``intersect`` with the same skip.  ``wrong`` passes no skip to the lanes
    query, which then finds its own triangle again at t ~ 0 on part of them."""
    accel = Accel(_scene())
    o, d = _rays(6000, 34)
    h = accel.intersect(o, d)
    p, ng, _, _ = accel.surface(h, np.nonzero(h.hit)[0])
    leave = h.prim[h.hit]
    rng = np.random.default_rng(35)
    w = rng.normal(size=p.shape)
    w /= np.linalg.norm(w, axis=1)[:, None]
    w = w.astype(F32).astype(np.float64)
    ref = accel.intersect(p, w, leave)
    prim3, u3, v3 = accel.intersect3(np.ascontiguousarray(p.T), lanes(w),
                                     None if wrong else leave)
    assert ref.hit.mean() > 0.2
    agree = np.where(ref.hit, ref.prim, -1) == prim3
    assert (agree.mean() > 0.999) != wrong
    if not wrong:
        both = agree & ref.hit
        assert np.allclose(u3[both], ref.u[both], atol=1e-4)
        assert np.allclose(v3[both], ref.v[both], atol=1e-4)
