"""Pair-driven sampling keeps every density (issue 9).

The SOBOL light tracer hands the plane regions a *pair* of uniforms (the box
and face choice folded into the first, what is left of it reused in the
face, ``plane._FaceRegion``) and the environment tables a pair (row by the
marginal, column by the conditional, ``Distribution2D.sample_2d``).  Both
maps must draw exactly the density their ``pdf`` states: the chi-square
checks of tests/test_plane.py and tests/test_environment.py, run on the pair
interface.  Wrong variants: the choice's uniform reused unchanged as the
in-face coordinate, and the column drawn with the row's uniform.
"""

import numpy as np
import pytest

import test_plane as tp
from engine.core.distribution import Distribution2D

CASES = [("HULL", "box"), ("HULL", "flat"), ("BOXES", "sparse"), ("BOXES", "overlap"),
         ("DISK", "box"), ("RECT", "box")]


def pair_chi2_pvalue(region, w, sample=None, n=60000, seed=5, nb=10, sub=32):
    """tests/test_plane.chi2_pvalue with (n, 2) uniforms (and the returned
    pdf checked against ``region.pdf``)."""
    rng = np.random.default_rng(seed)
    sample = sample or region.sample
    y, p = sample(np.broadcast_to(w, (n, 3)), rng.random((n, 2)))
    assert np.allclose(p, region.pdf(np.broadcast_to(w, (n, 3)), y))
    return tp.points_pvalue(region, w, y, nb, sub)


@pytest.mark.parametrize("kind,scene", CASES, ids=[f"{k}-{s}" for k, s in CASES])
@pytest.mark.parametrize("wi", [0, 6, 7, 9])
def test_region_pair_sampling_matches_pdf(kind, scene, wi):
    region = tp.region_for(kind, scene)
    assert pair_chi2_pvalue(region, tp.DIRS[wi]) > tp.P_MIN


def test_pair_check_rejects_the_choice_reused_unchanged():
    region = tp.region_for("BOXES", "sparse")

    def reused(w, u):      # first in-face coordinate = the choice's own uniform
        return region.sample(w, np.column_stack([u[:, 0], u[:, 0], u[:, 1]]))
    assert pair_chi2_pvalue(region, tp.DIRS[7], sample=reused) < tp.P_MIN


def _table(seed=3):
    rng = np.random.default_rng(seed)
    t = rng.random((16, 32)) ** 6
    t[4] = 0.0
    t[:, 7] = 0.0
    t[10, 20] = 50.0
    return t


def table_pvalue(dist, sample_2d=None, n=200_000, seed=9):
    """Chi-square of the texel counts of ``sample_2d`` against the texel
    probabilities, plus the in-texel offsets (4 x 4 sub-bins, pooled)."""
    rng = np.random.default_rng(seed)
    sample_2d = sample_2d or dist.sample_2d
    u, v, p, r, c = sample_2d(rng.random(n), rng.random(n))
    assert np.allclose(p, dist.pdf(u, v))
    prob = (dist.texel_pdf / (dist.rows * dist.cols)).ravel()
    O = np.bincount(r * dist.cols + c, minlength=prob.size)
    if O[prob == 0].any():
        return 0.0
    E = n * prob
    big = E >= 5
    chi = float(((O[big] - E[big]) ** 2 / E[big]).sum())
    fx = np.minimum((u * dist.cols - c) * 4, 3).astype(int)
    fy = np.minimum((v * dist.rows - r) * 4, 3).astype(int)
    Os = np.bincount(fx * 4 + fy, minlength=16)
    chi_s = float(((Os - n / 16) ** 2 / (n / 16)).sum())
    return min(tp.chi2_sf(chi, int(big.sum()) - 1), tp.chi2_sf(chi_s, 15))


def test_environment_pair_sampling_matches_pdf():
    assert table_pvalue(Distribution2D(_table())) > tp.P_MIN


def test_table_check_rejects_the_column_drawn_with_the_rows_uniform():
    d = Distribution2D(_table())
    assert table_pvalue(d, sample_2d=lambda a, b: d.sample_2d(a, a)) < tp.P_MIN
