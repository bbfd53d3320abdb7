"""BIDIR's and VCM's helpers written for speed equal their plain formulas:
light_tracer's row reductions (max3, finite_rows, dot3), bsdf's
cosine_hemisphere / sign / facing, and Accel.surface / Accel.spawn.  (The
BSDF terms of BIDIR's strategies are the lane kernels of
tests/test_bidir_lanes.py.)
"""
import numpy as np

from engine.core import bsdf
from engine.core.light_tracer import dot3, finite_rows, max3


def _unit(v):
    return v / np.sqrt((v * v).sum(axis=1))[:, None]


def test_lane_helpers_equal_numpy_reductions():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(1000, 3)), rng.normal(size=(1000, 3))
    a[3, 1], a[7, 2], a[11, 0], a[12] = np.nan, np.inf, -np.inf, [np.inf, -np.inf, 0.0]
    fin = np.isfinite(a).all(axis=1)
    assert np.array_equal(finite_rows(a), fin)
    assert np.array_equal(max3(a[fin]), a[fin].max(axis=1))
    assert np.isnan(max3(a[3:4]))[0]
    assert np.allclose(dot3(a[fin], b[fin]), np.einsum("ij,ij->i", a[fin], b[fin]), rtol=1e-13)


# -- the lean sampling and surface helpers (same operations, same values) ----------

def _assert_same(a, b):
    assert a.shape == b.shape
    assert np.array_equal(a, b, equal_nan=True), float(np.nanmax(np.abs(a - b)))


def _cosine_hemisphere_reference(n, u1, u2):
    r = np.sqrt(u1)
    phi = 2.0 * np.pi * u2
    x, y = r * np.cos(phi), r * np.sin(phi)
    z = np.sqrt(np.maximum(0.0, 1.0 - u1))
    t, b = bsdf.frame(n)
    return t * x[:, None] + b * y[:, None] + n * z[:, None]


def _facing_reference(wo, ng, ns):
    ngf = ng * np.where(bsdf.dot(wo, ng) >= 0, 1.0, -1.0)[:, None]
    return ngf, ns * np.where(bsdf.dot(ns, ngf) >= 0, 1.0, -1.0)[:, None]


def test_cosine_hemisphere_sign_and_facing_equal_their_plain_formulas():
    """bsdf.cosine_hemisphere (column by column), bsdf.sign (mask
    arithmetic) and bsdf.facing give the plain formulas' values exactly,
    poles, signed zeros, NaN and infinities included."""
    rng = np.random.default_rng(4)
    n = _unit(rng.normal(size=(2000, 3)))
    n[:5] = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 0, 0.0], [0.6, 0, -0.8]]
    n[3, 2] = -0.0
    u1, u2 = rng.random(2000), rng.random(2000)
    _assert_same(bsdf.cosine_hemisphere(n, u1, u2), _cosine_hemisphere_reference(n, u1, u2))
    x = np.array([1.0, -1.0, 0.0, -0.0, np.nan, np.inf, -np.inf, 1e-320, -1e-320])
    _assert_same(bsdf.sign(x), np.where(x >= 0, 1.0, -1.0))
    wo = _unit(rng.normal(size=(2000, 3)))
    for a, b in zip(bsdf.facing(wo, n, _unit(n + 0.3 * wo)), _facing_reference(wo, n, _unit(n + 0.3 * wo))):
        _assert_same(a, b)


def _accel_hits(seed=2):
    import scenes
    from engine.core.context import RenderContext
    from engine.core.settings import RenderSettings
    ctx = RenderContext(scenes.scene_shading_normals(), RenderSettings())
    rng = np.random.default_rng(seed)
    n = 4000
    o = _unit(rng.normal(size=(n, 3))) * 6.0
    d = _unit(rng.uniform(-0.3, 0.3, (n, 3)) - o / 6.0)
    return ctx.accel, ctx.accel.intersect(o, d), rng


def _surface_reference(accel, h, idx):
    """Accel.surface's values written plainly: barycentric position, the
    corners' shading normals interpolated and normalized, the geometric
    normal where that length vanishes."""
    prim = h.prim[idx]
    u, v = h.u[idx][:, None], h.v[idx][:, None]
    p = accel.p0[prim] + accel.e1[prim] * u + accel.e2[prim] * v
    nc = accel.ns[prim]
    ns = nc[:, 0] * (1.0 - u - v) + nc[:, 1] * u + nc[:, 2] * v
    ln = np.sqrt(np.einsum("ij,ij->i", ns, ns))[:, None]
    ng = accel.ng[prim]
    ns = np.where(ln > 1e-12, ns / np.maximum(ln, 1e-300), ng)
    return p, ng, ns, accel.material[prim]


def _spawn_reference(accel, p, ng, d):
    side = np.sign(d[:, 0] * ng[:, 0] + d[:, 1] * ng[:, 1] + d[:, 2] * ng[:, 2])
    side = np.where(side == 0, 1.0, side)
    scale = accel.eps + 4e-7 * np.abs(p).max(axis=1, keepdims=True)
    return p + ng * (side[:, None] * scale)


def test_spawn_and_surface_equal_their_plain_formulas():
    """Accel.surface and Accel.spawn (in-place products, no where(), no
    short-axis max: BIDIR's and VCM's hot path) give the plain formulas'
    values exactly, on a scene with interpolated shading normals, with
    rays along +ng, -ng and the tangent plane, and with degenerate shading
    normals (zero length: the geometric normal)."""
    accel, h, rng = _accel_hits()
    idx = np.flatnonzero(h.hit)
    assert len(idx) > 1000
    got, ref = accel.surface(h, idx), _surface_reference(accel, h, idx)
    for a, b in zip(got, ref):
        _assert_same(a, b)
    p, ng, ns, _ = ref
    assert not np.allclose(ns, ng)                       # the shading normals matter here
    d = _unit(rng.normal(size=p.shape))
    d[:10] = ng[:10] * np.tile([1.0, -1.0], 5)[:, None]    # along +ng and -ng
    d[10] = np.cross(ng[10], [0.0, 0.0, 1.0])            # tangent: d.ng 0 (or rounding)
    o = accel.spawn(p, ng, d)
    _assert_same(o, _spawn_reference(accel, p, ng, d))
    assert (np.abs(o - p).max(axis=1) > 0).all()
    saved = accel.ns
    try:                                                 # degenerate shading normals
        accel.ns = np.zeros_like(saved)
        got, ref = accel.surface(h, idx), _surface_reference(accel, h, idx)
        for a, b in zip(got, ref):
            _assert_same(a, b)
        _assert_same(got[2], got[1])
    finally:
        accel.ns = saved
