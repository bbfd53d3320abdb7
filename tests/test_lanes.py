"""The camera loop's lane kernels ((3, n) float32, issue 11) against the
(n, 3) float64 reference implementations they stand beside.

Deterministic checks (no Monte Carlo): the same inputs through both, equal
to float32 precision (or exactly, where the arithmetic is the same); each
comparison is also shown to catch a deliberately wrong input.
"""
import numpy as np
import pytest

from engine.core import bsdf, sampler as S
from engine.core.distribution import Distribution2D
from engine.core.environment import Environment, eval_and_pdf3
from engine.core.scene_data import GLASS, MIRROR, EnvironmentData

from lane_inputs import kind_mix, lanes, pair_mix

F32 = np.float32


# --- sampler -------------------------------------------------------------------
def test_fused_reversal_is_the_reversal_then_24_bits():
    x = np.random.default_rng(1).integers(0, 2 ** 32, 50000, dtype=np.uint64).astype(np.uint32)
    x[:4] = [0, 1, 0xFFFFFFFF, 0x80000000]
    a = S.reversed_to_unit32(x)
    assert np.array_equal(a, S.u32_to_unit32(S.reverse_bits(x)))
    assert a.dtype == F32 and a.max() < 1.0 and a[2] == S.ONE_BELOW
    assert not np.array_equal(a, S.u32_to_unit32(x))         # the check sees a missing reversal


@pytest.mark.parametrize("kind", ["SOBOL", "RANDOM"])
def test_draw32_is_draw(kind):
    s = S.make_sampler(kind, 7)
    st = s.stream(np.arange(5000), 3)
    rows = np.arange(0, 5000, 3)
    for dim, n in ((0, 2), (8, 3), (12, 4), (S.QMC_DIMS, 4)):
        a = st.draw(dim, n, rows)
        b = st.draw32(dim, n, rows)
        assert b.shape == (n, len(rows)) and b.dtype == F32
        assert np.array_equal(a, b.T.astype(np.float64))
        # a draw of fewer columns is the first columns of a longer one
        assert np.array_equal(st.draw32(dim, 1, rows)[0], b[0])
    assert not np.array_equal(st.draw32(8, 2, rows), st.draw32(12, 2, rows))


def test_draw32_sees_an_overridden_uniforms():
    class Swapped(S.SobolSampler):
        def uniforms(self, lane_seed, index, rev_index, dim, n):
            return super().uniforms(lane_seed, index, rev_index, dim, n)[:, ::-1]
    st, ref = Swapped(3).stream(np.arange(100), 1), S.SobolSampler(3).stream(np.arange(100), 1)
    assert np.array_equal(st.draw32(8, 2), ref.draw32(8, 2)[::-1])


# --- the distribution's guide tables ---------------------------------------------
_BELOW = np.nextafter(1.0, 0.0)


def _plain_search(d, u_row, u_col):
    r = d._row_search(u_row)
    k = d._column_entry(r, u_col)
    return r, k - r * (d.cols + 1) - 1


@pytest.mark.parametrize("shape", [(64, 128), (5, 3), (3, 2000), (300, 7)])
def test_guided_sampling_is_the_plain_search(shape):
    rng = np.random.default_rng(4)
    w = rng.random(shape) ** 12
    w[1] = 0
    w[:, 2 % shape[1]] = 0
    d = Distribution2D(w)
    u0, u1 = rng.random(40000), rng.random(40000)
    u0[:500] = np.floor(u0[:500] * 4096) / 4096          # cell boundaries
    u1[:500] = np.floor(u1[:500] * 1024) / 1024
    # the cdfs' own values and their neighbours: where a guide cell's one
    # boundary is decided by a single comparison (catches >= written as >)
    m = min(3000, d.rows)
    u0[500:500 + m] = d.row_cdf[:m]
    u0[3500:3500 + m] = np.nextafter(d.row_cdf[:m], 0.0)
    rr = rng.integers(0, d.rows, 4000)
    cc = rng.integers(0, d.cols, 4000)
    edge = d._cond_pad[rr * (d.cols + 1) + cc + 1] - rr
    u0[6500:10500] = (d.row_cdf[rr] + np.r_[0.0, d.row_cdf][rr]) / 2     # inside row rr
    u1[6500:10500] = edge
    u1[10500:14500] = np.nextafter(edge, 0.0)
    u0[10500:14500] = u0[6500:10500]
    u0, u1 = np.clip(u0, 0.0, _BELOW), np.clip(u1, 0.0, _BELOW)
    _, _, _, r, c = d.sample_2d(u0, u1)
    r0, c0 = _plain_search(d, u0, u1)
    assert np.array_equal(r, r0) and np.array_equal(c, c0)
    assert not np.array_equal(c, _plain_search(d, u0, u0)[1])     # the check sees a wrong column


def _searched_guide(d, high=lambda j, K: np.nextafter((j + 1.0) / K, 0.0)):
    """The guide table as the search gives it at every cell's two ends (the
    definition that ``Distribution2D._build_guide`` counts instead)."""
    from engine.core.distribution import GUIDE_CELLS as K, _guide_code
    j = np.arange(K, dtype=np.float64)
    r = np.repeat(np.arange(d.rows, dtype=np.int64), K)
    base = r * (d.cols + 1) + 1
    a = d._column_entry(r, np.tile(j / K, d.rows)) - base
    b = d._column_entry(r, np.tile(high(j, K), d.rows)) - base
    return _guide_code(a, b).astype(np.int64)


def _guide_tables():
    rng = np.random.default_rng(11)
    out = []
    for t in range(60):
        rows, cols = int(rng.integers(1, 70)), int(rng.integers(1, 3000))
        w = rng.random((rows, cols)) ** (1 + 20 * rng.random())
        if t % 4 == 1:
            w[rng.random(w.shape) < 0.7] = 0          # sparse rows: cdfs that round above 1
        if t % 4 == 2:
            w = np.exp(rng.normal(0, 20, w.shape))
        out.append(w)
    flat = np.ones((40, 1024))                        # every cdf entry on a cell's end
    flat[:, :300] = 0
    out += [flat, rng.random((4096, 8)) ** 4, rng.random((512, 1024)) ** 4]
    return out


def test_counted_guide_is_the_searched_guide():
    """The guide is counted from the cdf entries (distribution._build_guide),
    not searched for: the same table, cell for cell, on sparse, spiky and
    flat tables, rows of 8 to 3000 columns and up to 4096 rows (the high
    end's query rounds differently above row 0); and the padded table
    increases across rows (cdfs that sum a few ulps above 1 are capped)."""
    for w in _guide_tables():
        d = Distribution2D(w)
        assert (np.diff(d._cond_pad) >= 0).all()
        assert np.array_equal(d._build_guide().astype(np.int64), _searched_guide(d))
    # the comparison sees a guide whose high ends were taken at the cell's end
    # itself (entries exactly on it: the flat table)
    d = Distribution2D(_guide_tables()[-3])
    assert not np.array_equal(d._build_guide().astype(np.int64),
                              _searched_guide(d, high=lambda j, K: (j + 1.0) / K))


# --- environment ------------------------------------------------------------------
def _env(closest=False, mapping=None):
    rng = np.random.default_rng(2)
    img = rng.random((16, 32, 3), dtype=np.float32) * 3
    img[3, 7] = 400.0
    kw = {} if mapping is None else {"mapping": mapping}
    return Environment(EnvironmentData(image=img, strength=1.5,
                                       interpolation="Closest" if closest else "Linear", **kw))


def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("closest", [False, True])
@pytest.mark.parametrize("mapping", [None, _rot(0.7)])
def test_world_lanes_are_the_reference(closest, mapping):
    env = _env(closest, mapping)
    s = env.sampler("LUMINANCE")
    rng = np.random.default_rng(5)
    u = rng.random((2, 4000)).astype(F32)
    w, pdf, uu, tt = s.sample3(u[0], u[1])
    w_ref, pdf_ref = s.sample(u.T.astype(np.float64))
    assert np.allclose(w.T, w_ref, atol=2e-6)
    assert np.allclose(pdf, pdf_ref, rtol=1e-5)
    L, p = eval_and_pdf3(env, s, w)
    L_ref = env.eval(w.T.astype(np.float64))
    assert np.allclose(L.T, L_ref, rtol=2e-3, atol=1e-4)
    assert np.allclose(p, s.pdf(w.T.astype(np.float64)), rtol=1e-4)
    if not closest:     # the sampled (u, t) give the radiance at the sampled direction
        assert np.allclose(env.eval_ut3(uu, tt).T, L_ref, rtol=2e-3, atol=1e-4)
    assert not np.allclose(env.eval3(-w).T, L_ref, rtol=2e-3, atol=1e-4)


# --- BSDFs ---------------------------------------------------------------------------
@pytest.mark.parametrize("swap", [False, True])
def test_sample3_is_sample(swap):
    kind, wo, ng, ns, color, ior, alpha, u, b = kind_mix(np.random.default_rng(6))
    wi, weight, pdf, delta, valid = bsdf.sample(kind, color, ior, wo, ng, ns, u, bsdf.RADIANCE,
                                                alpha=alpha)
    u3 = lanes(u[:, [1, 0, 2, 3]] if swap else u)
    wi3, w3, p3, v3 = bsdf.sample3(b, lanes(color), ior.astype(F32), alpha.astype(F32),
                                   lanes(wo), lanes(ng), lanes(ns), u3)
    ok = valid & v3
    same = (np.allclose(wi3.T[ok], wi[ok], atol=2e-4)
            and np.allclose(w3.T[ok], weight[ok], rtol=2e-3, atol=1e-5)
            and np.allclose(p3[ok], pdf[ok], rtol=2e-3, atol=1e-5)
            and (valid != v3).mean() < 2e-3 and (p3[delta] == 0).all() and (p3[ok & ~delta] > 0).all())
    assert same != swap                                   # the swapped direction pair is caught


@pytest.mark.parametrize("wrong", [False, True])
def test_eval3_is_eval_terms(wrong):
    nd = 900
    kind, wo, wi, ng, ns, color, alpha = pair_mix(np.random.default_rng(7), nd)
    f, pf, _ = bsdf.eval_terms(kind, color, alpha, wo, wi, ng, ns)
    f3, p3 = bsdf.eval3(lanes(color), alpha.astype(F32), lanes(wo), lanes(-wi if wrong else wi),
                        lanes(ng), lanes(ns), nd)
    same = np.allclose(f3.T, f, rtol=2e-3, atol=1e-5) and np.allclose(p3, pf, rtol=2e-3, atol=1e-5)
    assert same != wrong
    assert MIRROR not in kind and GLASS not in kind


@pytest.mark.parametrize("mapping", [None, _rot(0.7)])
def test_second_pdf_from_the_same_lookup(mapping):
    """``eval_and_pdf3(env, s, w, other)``: the second sampler's pdf read
    from the first one's (u, t) is its own ``pdf3(w)``, bit for bit, for a
    PRODUCT table of the same mapping and for the uniform sphere; a table of
    another mapping is not read through env's (u, t)."""
    from engine.core.environment import UniformSphere
    env = _env(False, mapping)
    s = env.sampler("LUMINANCE")
    prod = env.sampler("PRODUCT", area=lambda d: 1.0 + d[:, 2] ** 2)
    rng = np.random.default_rng(8)
    w = rng.normal(size=(3, 3000)).astype(F32)
    w /= np.sqrt((w * w).sum(axis=0))
    for other in (prod, UniformSphere()):
        L, p, q = eval_and_pdf3(env, s, w, other)
        L0, p0 = eval_and_pdf3(env, s, w)
        assert np.array_equal(L, L0) and np.array_equal(p, p0)
        assert np.array_equal(q, other.pdf3(w))
    turned = _env(False, _rot(1.9) if mapping is None else None)
    t = turned.sampler("PRODUCT", area=lambda d: 1.0 + d[:, 2] ** 2)
    _, _, q = eval_and_pdf3(env, s, w, t)
    assert np.array_equal(q, t.pdf3(w))
    assert not np.allclose(q, t.pdf3(w, dir_to_ut3_and_z(env, w)), rtol=1e-3)


def dir_to_ut3_and_z(env, w):
    """(u, t, z) of w under env's mapping (what ``eval_and_pdf3`` reads)."""
    from engine.core.environment import dir_to_ut3
    d = env.lookup3(w)
    return dir_to_ut3(d) + (d[2],)
