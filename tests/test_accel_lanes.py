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


def _reference_tables(sc):
    """The accel's per-triangle arrays computed directly: corner copies,
    norms, the drop rule and the normal fallback written the plain way."""
    V = np.asarray(sc.vertices, np.float64)
    F = np.asarray(sc.triangles, np.int64)
    p = V[F]
    with np.errstate(invalid="ignore", over="ignore"):
        ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        area = np.linalg.norm(ng, axis=1)
    keep = np.isfinite(p).all(axis=(1, 2)) & (area > 0) & np.isfinite(area)
    p, ng, area = p[keep], ng[keep], area[keep]
    ng = ng / area[:, None]
    ns = np.asarray(sc.normals, np.float64)[keep]
    bad = ~np.isfinite(ns).all(axis=2) | (np.linalg.norm(ns, axis=2) < 1e-12)
    ns = np.where(bad[:, :, None], ng[:, None, :], ns)
    return keep, p[:, 0], p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], ng, ns


@pytest.mark.parametrize("aos", [False, True])
@pytest.mark.parametrize("wrong", [False, True])
def test_triangle_tables_match_the_plain_computation(wrong, aos):
    """The tables built in place and a block at a time (p0, e1, e2 as views of
    the position rows; the corner normals' float32 rows filled per block, the
    float64 ones on first use) equal the plain computation, with a NaN and an
    infinite vertex, a degenerate triangle, and a zero, a tiny and a NaN
    corner normal among them, and more triangles than one normal block;
    ``wrong`` skips the normal fallback in the reference (caught).  ``aos``:
    the large meshes' layout, a triangle per table row (``accel.AOS_PRIMS``)."""
    import engine.core.accel as A
    sc = _scene()
    sc.vertices = np.array(sc.vertices, np.float64)
    sc.triangles = np.array(sc.triangles)
    sc.normals = np.array(sc.normals, np.float64)
    sc.vertices[int(sc.triangles[5, 1])] = np.nan
    sc.vertices[int(sc.triangles[40, 2]), 1] = np.inf
    sc.triangles[11] = sc.triangles[11, [0, 0, 2]]
    sc.normals[20, 1] = 0.0
    sc.normals[21, 0] = 1e-14
    sc.normals[22, 2, 1] = np.nan
    saved = A._NORMAL_BLOCK, A.AOS_PRIMS
    A._NORMAL_BLOCK = 97                       # several blocks on this small scene
    A.AOS_PRIMS = 0 if aos else saved[1]
    try:
        accel = Accel(sc)
    finally:
        A._NORMAL_BLOCK, A.AOS_PRIMS = saved
    assert accel._aos == aos
    keep, p0, e1, e2, ng, ns = _reference_tables(sc)
    if wrong:
        ns = np.asarray(sc.normals, np.float64)[keep]
    assert accel.num_prims == int(keep.sum()) < len(sc.triangles)
    assert np.array_equal(accel.index, np.flatnonzero(keep))
    for got, ref in ((accel.p0, p0), (accel.e1, e1), (accel.e2, e2), (accel.ng, ng)):
        assert np.array_equal(got, ref)
    rows = accel._nrm_rows.T if aos else accel._nrm_rows
    same = np.array_equal(accel.ns, ns, equal_nan=True) and np.array_equal(
        rows[3:12], ns.reshape(-1, 9).T.astype(F32), equal_nan=True)
    assert same != wrong
    assert np.array_equal(rows[0:3], ng.T.astype(F32))


@pytest.mark.parametrize("wrong", [False, True])
def test_both_table_layouts_give_the_same_hit_records(wrong, monkeypatch):
    """A triangle per table row (large meshes, ``accel.AOS_PRIMS``) and a
    table row per lane row give the same surface3 records bit for bit, and
    the same image; ``wrong`` swaps the barycentrics u and v in one layout
    (caught)."""
    import engine.core.accel as A
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    sc = _scene()
    rows = Accel(sc)
    monkeypatch.setattr(A, "AOS_PRIMS", 0)
    tri = Accel(sc)
    assert tri._aos and not rows._aos
    o, d = _rays(6000, 37)
    h = rows.intersect(o, d)
    prim = h.prim[h.hit]
    u, v = h.u[h.hit].astype(F32), h.v[h.hit].astype(F32)
    a = rows.surface3(prim, u, v)
    b = tri.surface3(prim, v, u) if wrong else tri.surface3(prim, u, v)
    same = all(np.array_equal(x, y) for x, y in zip(a, b))
    assert same != wrong
    if not wrong:
        s = RenderSettings(method="BIDIR", samples=2, seed=3, max_bounces=4)
        img = render(sc, s, processes=False).image
        monkeypatch.undo()
        assert np.array_equal(img, render(sc, s, processes=False).image)
