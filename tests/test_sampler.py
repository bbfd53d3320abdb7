"""The sampler (engine/core/sampler.py): uniform, unbiased, stratified, independent.

Each statistical check is a function returning a statistic; the real sampler
must pass it, and a deliberately broken *instance* (one step of
``SobolSampler`` replaced on the instance, never on the class) must fail the
same check.  Chi-square statistics are turned into a z value by the
Wilson-Hilferty approximation and rejected above Z_MAX (one-sided p ~ 3e-7,
so the ~40 checks here flake with probability below 1e-5; every seed is
fixed, so a run is reproducible).
"""
import numpy as np
import pytest

from engine.core import sampler as S

Z_MAX = 5.0
U32 = np.uint32


def chi2_z(stat, dof):
    """Wilson-Hilferty: chi-square(dof) statistic -> approximately N(0, 1)."""
    a = 2.0 / (9.0 * dof)
    return ((stat / dof) ** (1.0 / 3.0) - (1.0 - a)) / np.sqrt(a)


def draw(sampler, lanes, index, dim, n):
    lanes = np.asarray(lanes)
    st = sampler.stream(lanes, index)
    return st.draw(dim, n, np.arange(len(lanes)))


# --- broken instances -----------------------------------------------------
def unscrambled():
    s = S.SobolSampler(5)
    s._shuffle_reversed = lambda rev_index, g: rev_index
    s._scramble = lambda x, seed: S.reverse_bits(x)
    return s


def badly_hashed():
    """A full-avalanche hash of (value, seed) instead of a nested scramble:
    every point uniform, but the net structure is gone."""
    s = S.SobolSampler(5)
    s._scramble = lambda x, seed: S.mix32(x ^ seed)
    return s


def one_scramble_for_all_groups(seed=5):
    """Every draw reuses the scramble and shuffle of dimension 0 (the
    padding forgotten): two groups are the same points."""
    s = S.SobolSampler(seed)
    orig = s._group_seed
    s._group_seed = lambda lane_seed, dim: orig(lane_seed, 0)
    return s


def non_bijective_scramble():
    """Laine-Karras mixing with an even multiplier: bits are lost, so the
    scrambled values are not uniform."""
    s = S.SobolSampler(5)
    s._scramble = lambda x, seed: S.reverse_bits(x * (seed & U32(0xFFFFFFFE)))
    return s


# --- the Sobol matrices ----------------------------------------------------
def test_unscrambled_sobol_dimensions_are_the_standard_ones():
    # first points of dimensions 1..4 of Joe and Kuo's table (facts, times 16)
    want = [[0, 8, 4, 12, 2, 10, 6, 14],
            [0, 8, 12, 4, 10, 2, 6, 14],
            [0, 8, 12, 4, 6, 14, 10, 2],
            [0, 8, 12, 4, 2, 10, 14, 6]]
    for d in range(4):
        got = S.sobol(np.arange(8), d) >> U32(28)
        assert got.tolist() == want[d], d


def test_reverse_bits_is_an_involution_and_reverses():
    x = np.random.default_rng(0).integers(0, 2 ** 32, 1000, dtype=np.uint64).astype(U32)
    assert (S.reverse_bits(S.reverse_bits(x)) == x).all()
    assert S.reverse_bits(np.array([1], U32))[0] == U32(1 << 31)


# --- 1. uniform over scrambles ----------------------------------------------
BINS = 64
M = 16384


def uniformity_z(sampler, index, dim, n=4):
    """Max over the group's columns of the chi-square z of one sample index
    over M lanes (M independent scrambles)."""
    u = draw(sampler, np.arange(M), index, dim, n)
    zs = []
    for j in range(n):
        c = np.bincount(np.minimum((u[:, j] * BINS).astype(int), BINS - 1), minlength=BINS)
        e = M / BINS
        zs.append(chi2_z(((c - e) ** 2 / e).sum(), BINS - 1))
    return max(zs)


@pytest.mark.parametrize("kind", ["SOBOL", "RANDOM"])
@pytest.mark.parametrize("index,dim", [(0, 0), (1, 12), (7, 4), (1000, 36), (3, 44)])
def test_each_dimension_is_uniform_over_scrambles(kind, index, dim):
    assert uniformity_z(S.make_sampler(kind, 3), index, dim) < Z_MAX


@pytest.mark.parametrize("broken", [unscrambled, non_bijective_scramble])
def test_uniformity_check_rejects(broken):
    assert uniformity_z(broken(), 1, 12) > Z_MAX


def test_values_are_in_the_unit_interval():
    for kind in S.SAMPLERS:
        u = draw(S.make_sampler(kind, 1), np.arange(4096), 9, 8, 4)
        assert u.min() >= 0.0 and u.max() < 1.0


# --- 2. unbiased over scrambles ---------------------------------------------
K = 400            # independent scrambles (lanes)
N = 16             # samples per estimate


def _points(sampler, dims, seed_lanes=K, n_samples=N):
    """{dim: (K, N, 4)} uniforms of groups ``dims`` for samples 0..N-1 of K lanes."""
    lanes = np.repeat(np.arange(seed_lanes), n_samples)
    index = np.tile(np.arange(n_samples), seed_lanes)
    return {d: draw(sampler, lanes, index, d, 4).reshape(seed_lanes, n_samples, 4) for d in dims}


INTEGRANDS = {
    # name: (f(points of groups A = 8, B = 12), exact integral)
    "product": (lambda A, B: 4.0 * A[..., 0] * A[..., 1], 1.0),
    "disk": (lambda A, B: ((A[..., 0] - 0.5) ** 2 + (A[..., 1] - 0.4) ** 2 < 0.09), np.pi * 0.09),
    "step_xy": (lambda A, B: A[..., 0] < A[..., 1], 0.5),
    "four_d": (lambda A, B: A.sum(axis=-1) < 1.7, None),          # volume from the formula below
    "cross_groups": (lambda A, B: A[..., 0] < B[..., 0], 0.5),
    "cross_product": (lambda A, B: 4.0 * A[..., 1] * B[..., 1], 1.0),
    "cross_columns": (lambda A, B: 4.0 * A[..., 2] * B[..., 3], 1.0),
}


def _simplex_cdf(t, d=4):
    """P(sum of d uniforms < t) (Irwin-Hall)."""
    from math import comb, factorial, floor
    return sum((-1) ** k * comb(d, k) * (t - k) ** d for k in range(floor(t) + 1)) / factorial(d)


def bias_z(sampler, name):
    f, exact = INTEGRANDS[name]
    if exact is None:
        exact = _simplex_cdf(1.7)
    P = _points(sampler, (8, 12))
    est = f(P[8], P[12]).astype(float).mean(axis=1)       # (K,) one estimate per scramble
    se = est.std(ddof=1) / np.sqrt(K)
    return abs(est.mean() - exact) / max(se, 1e-15)


@pytest.mark.parametrize("kind", ["SOBOL", "RANDOM"])
@pytest.mark.parametrize("name", list(INTEGRANDS))
def test_estimates_are_unbiased_over_scrambles(kind, name):
    assert bias_z(S.make_sampler(kind, 11), name) < 4.0


def test_bias_check_rejects_the_unscrambled_sequence():
    # a deterministic point set: no randomization, its QMC error stays
    assert bias_z(unscrambled(), "disk") > 4.0


@pytest.mark.parametrize("name", ["cross_groups", "cross_product"])
def test_bias_check_rejects_one_scramble_for_two_groups(name):
    assert bias_z(one_scramble_for_all_groups(), name) > 4.0


def test_sobol_beats_random_on_a_smooth_integrand():
    """Not a correctness condition, the point of it: at 16 samples the
    variance of a smooth 2D estimate is far below independent sampling."""
    f, _ = INTEGRANDS["product"]
    var = {k: f(*_points(S.make_sampler(k, 2), (8, 12)).values()).mean(axis=1).var()
           for k in S.SAMPLERS}
    assert var["SOBOL"] < var["RANDOM"] / 10


def independent_variance_z(sampler, name="disk"):
    """RANDOM must behave like independent samples: the variance of an
    N-sample mean is Var(f) / N.  (K - 1) s^2 / (Var(f) / N) ~ chi-square(K - 1)."""
    f, exact = INTEGRANDS[name]
    P = _points(sampler, (8, 12))
    est = f(P[8], P[12]).astype(float).mean(axis=1)
    var_f = exact * (1.0 - exact)                         # a Bernoulli integrand
    stat = (K - 1) * est.var(ddof=1) / (var_f / N)
    return abs(stat - (K - 1)) / np.sqrt(2 * (K - 1))


def test_random_has_the_variance_of_independent_samples():
    assert independent_variance_z(S.RandomSampler(4)) < Z_MAX


def test_independence_check_rejects_stratified_samples():
    assert independent_variance_z(S.SobolSampler(4)) > Z_MAX


# --- 3. stratification -------------------------------------------------------
def net_violations(x, y, k):
    """Elementary intervals of [0,1)^2 of volume 2^-k (all 2^a x 2^(k-a)
    shapes) that do not hold exactly one of the 2^k points."""
    bad = 0
    for a in range(k + 1):
        cx = np.minimum((x * (1 << a)).astype(np.int64), (1 << a) - 1)
        cy = np.minimum((y * (1 << (k - a))).astype(np.int64), (1 << (k - a)) - 1)
        c = np.bincount(cx * (1 << (k - a)) + cy, minlength=1 << k)
        bad += int((c != 1).sum())
    return bad


def stratification_violations(sampler, ks=(1, 3, 6, 10), lanes=(0, 17, 4099)):
    """Over lanes, groups (camera film, vertex draws, photon emission) and
    aligned blocks of 2^k samples (0..2^k-1 and a later block): columns 0-1 of
    a group must be a (0,k,2)-net."""
    bad = 0
    for lane in lanes:
        for dim in (0, 4, 8, 12, 20):
            for k in ks:
                for start in (0, 5 << k):
                    idx = np.arange(start, start + (1 << k))
                    u = draw(sampler, np.full(len(idx), lane), idx, dim, 2)
                    bad += net_violations(u[:, 0], u[:, 1], k)
    return bad


def test_every_pair_is_a_02_net_for_sobol():
    assert stratification_violations(S.SobolSampler(9)) == 0


def test_photon_sequence_of_a_pass_is_stratified():
    """Light paths: one sequence over the photon number (lane 0); a pass of
    2^k photons starting at pass x 2^k is a net in the plane point (columns
    0-1 of the emission draw), and every column is stratified in 1D (the
    direction pair, Sobol 2-3, is a (t, 2)-net with t > 0, not checked)."""
    s = S.SobolSampler(2)
    k = 10
    for pass_index in (0, 1, 6):
        photons = pass_index * (1 << k) + np.arange(1 << k)
        u = s.stream(np.zeros(len(photons), np.int64), photons).draw(S.EMISSION, 4,
                                                                     np.arange(1 << k))
        assert net_violations(u[:, 0], u[:, 1], k) == 0
        for j in range(4):
            c = np.bincount((u[:, j] * (1 << k)).astype(int), minlength=1 << k)
            assert (c == 1).all(), j


def test_stratification_check_rejects_a_badly_hashed_scramble():
    assert stratification_violations(badly_hashed(), ks=(3, 6)) > 0


def test_stratification_check_rejects_random_numbers():
    assert stratification_violations(S.RandomSampler(9), ks=(3, 6)) > 0


def cross_pair_z(sampler, k=10, lanes=64):
    """Two groups of one lane must be uncorrelated: per lane, the sample
    correlation 12 mean((A_i - 1/2)(B_j - 1/2)) of 2^k points; over lanes its
    mean must be 0 within 4 standard errors (max |z| over the column pairs).
    (A chi-square of the (A_i, B_j) table has no simple null here: padding
    by shuffling makes the top bits of B, in each aligned block, the top
    bits of A xor a per-block constant, a Latin structure.)"""
    idx = np.tile(np.arange(1 << k), lanes)
    ln = np.repeat(np.arange(lanes), 1 << k)
    A = draw(sampler, ln, idx, 8, 2).reshape(lanes, -1, 2)
    B = draw(sampler, ln, idx, 12, 2).reshape(lanes, -1, 2)
    zs = []
    for i in range(2):
        for j in range(2):
            r = 12.0 * ((A[..., i] - 0.5) * (B[..., j] - 0.5)).mean(axis=1)
            zs.append(abs(r.mean()) / max(r.std(ddof=1) / np.sqrt(lanes), 1e-15))
    return max(zs)


def within_lane_correlation(sampler, k=10, lanes=64):
    """Max over column pairs of the lane average of N r^2, r the sample
    correlation of two groups within one lane over N = 2^k samples: about 1
    for independent samples (chi-square(1)), ~1.5 for padded Sobol (the
    per-block xor structure), N when the groups are the same points."""
    idx = np.tile(np.arange(1 << k), lanes)
    ln = np.repeat(np.arange(lanes), 1 << k)
    A = draw(sampler, ln, idx, 8, 2).reshape(lanes, -1, 2)
    B = draw(sampler, ln, idx, 12, 2).reshape(lanes, -1, 2)
    out = []
    for i in range(2):
        for j in range(2):
            r = 12.0 * ((A[..., i] - 0.5) * (B[..., j] - 0.5)).mean(axis=1)
            out.append(float(((1 << k) * r ** 2).mean()))
    return max(out)


class PixelOnlyShuffle(S.SobolSampler):
    """DESIGN.md sec. 10 read literally: the index shuffled per pixel only
    (every decision of a pixel visits the Sobol points in one order), each
    decision scrambled with a seed of its own.  Unbiased over lanes, but
    within a pixel the top bits of two decisions are the same bit flipped."""

    def uniforms(self, lane_seed, index, rev_index, dim, n):
        g = self._group_seed(lane_seed, dim)
        r = S.owen_reversed(rev_index, S.mix32(lane_seed))
        s = g[None, :] * S._COL_MUL[:n] + S._COL_ADD[:n]
        s ^= s >> U32(16)
        return (self._scramble(S.sobol_reversed_dims(r, n), s) * S.INV_2_32).T


@pytest.mark.parametrize("seed", [1, 2])
def test_groups_are_uncorrelated_within_a_lane(seed):
    assert within_lane_correlation(S.SobolSampler(seed)) < 5.0
    assert within_lane_correlation(S.RandomSampler(seed)) < 5.0


@pytest.mark.parametrize("broken", [one_scramble_for_all_groups, PixelOnlyShuffle])
def test_within_lane_check_rejects_shared_orders(broken):
    assert within_lane_correlation(broken(5)) > 50.0


@pytest.mark.parametrize("seed", [1, 2])
def test_groups_are_uncorrelated(seed):
    assert cross_pair_z(S.SobolSampler(seed)) < 4.0


def test_independence_of_groups_rejects_one_scramble_for_two_pairs():
    assert cross_pair_z(one_scramble_for_all_groups()) > Z_MAX


# --- 4. a pure function of (seed, lane, index, dimension) --------------------
@pytest.mark.parametrize("kind", ["SOBOL", "RANDOM"])
def test_draws_do_not_depend_on_the_batch(kind):
    s = S.make_sampler(kind, 21)
    lanes = np.arange(1000, 3000)
    full = s.stream(lanes, 5).draw(12, 4, np.arange(len(lanes)))
    rows = np.array([3, 1999, 0, 700])
    part = s.stream(lanes[rows], 5).draw(12, 4, np.arange(len(rows)))
    assert np.array_equal(full[rows], part)
    assert np.array_equal(s.stream(lanes, 5).draw(12, 4, rows), part)
    other = S.make_sampler(kind, 22).stream(lanes, 5).draw(12, 4, np.arange(len(lanes)))
    assert not np.isclose(full, other).any(axis=1).all()


@pytest.mark.parametrize("kind", ["SOBOL", "RANDOM"])
def test_repeated_rows_draw_their_lanes_numbers(kind):
    """Fresnel splitting repeats camera lanes (more rows than lanes): a
    repeated row draws exactly its lane's numbers, float64 and float32."""
    s = S.make_sampler(kind, 4)
    lanes = np.arange(50, 60)
    st = s.stream(lanes, 9)
    rows = np.concatenate([np.arange(10), [2, 7, 7, 0, 9, 3]])       # 16 rows of 10 lanes
    once = st.draw(6, 3, np.arange(10))
    assert np.array_equal(st.draw(6, 3, rows), once[rows])
    assert np.array_equal(st.draw32(6, 3, rows), st.draw32(6, 3, np.arange(10))[:, rows])


def test_fallback_past_the_qmc_depth_is_the_random_sampler():
    s, r = S.SobolSampler(8), S.RandomSampler(8)
    lanes = np.arange(64)
    d = S.QMC_DIMS
    assert np.array_equal(s.stream(lanes, 2).draw(d, 4, lanes), r.stream(lanes, 2).draw(d, 4, lanes))
    assert not np.array_equal(s.stream(lanes, 2).draw(d - 4, 4, lanes),
                              r.stream(lanes, 2).draw(d - 4, 4, lanes))


def test_unknown_sampler_is_refused():
    from engine.core.settings import RenderSettings
    with pytest.raises(ValueError):
        RenderSettings(sampler="HALTON").validated()
    with pytest.raises(ValueError):
        S.make_sampler("HALTON")
    assert RenderSettings().sampler == "SOBOL"
