"""bench/metrics.py on synthetic images with known answers (no bpy)."""
import math

import numpy as np
import pytest

from bench import metrics as M


def _img(h=30, w=40, value=0.5):
    return np.full((h, w, 3), value, np.float64)


def test_rmse_and_mse_known_offset():
    r = _img()
    a = r + 0.1
    assert M.mse(a, r) == pytest.approx(0.01)
    assert M.rmse(a, r) == pytest.approx(0.1)
    assert M.rmse(r, r) == 0.0


def test_rmse_half_pixels_wrong():
    r = _img(10, 10, 1.0)
    a = r.copy()
    a[:5] += 2.0                               # half the pixels off by 2
    assert M.rmse(a, r) == pytest.approx(math.sqrt(2.0))


def test_rel_mse_definition():
    r = _img(value=2.0)
    a = r * 1.1                                # 10% high everywhere
    expect = (0.2 ** 2) / (4.0 + M.REL_EPS)
    assert M.rel_mse(a, r) == pytest.approx(expect)
    # scale invariant well above the epsilon
    assert M.rel_mse(a * 100, r * 100) == pytest.approx(0.01, rel=1e-5)
    # a black reference pixel is weighed by 1 / eps, not infinity
    z = np.zeros((2, 2, 3))
    assert M.rel_mse(z + 0.1, z) == pytest.approx(0.01 / M.REL_EPS)


def test_nonfinite_count_counts_pixels():
    a = _img(4, 4)
    a[0, 0, 0] = np.nan
    a[1, 2, :] = np.inf
    a[3, 3, 2] = -np.inf
    assert M.nonfinite_count(a) == 3
    assert M.nonfinite_count(_img()) == 0
    # errors ignore the bad pixels (counted separately) instead of turning NaN
    assert np.isfinite(M.rmse(a, _img(4, 4)))


def test_firefly_share_known():
    r = _img(10, 10, 0.5)
    a = r.copy()
    a[0, :5] = 100.0                           # 5 of 100 pixels far above 10x
    a[1, :5] = 4.0                             # 8x: not a firefly
    assert M.firefly_share(a, r) == pytest.approx(0.05)
    # floor: over a black reference pixel, a small value is no firefly, a big one is
    r2 = _img(10, 10, 1.0)
    r2[0, 0] = 0.0
    a2 = r2.copy()
    a2[0, 0] = 0.3                             # floor 5% of mean ~0.05 -> threshold ~0.5
    assert M.firefly_share(a2, r2) == 0.0
    a2[0, 0] = 5.0
    assert M.firefly_share(a2, r2) == pytest.approx(0.01)


def test_downsample_box_mean():
    img = np.arange(4 * 6 * 3, dtype=float).reshape(4, 6, 3)
    d = M.downsample(img, 2)
    assert d.shape == (2, 3, 3)
    assert d[0, 0, 0] == pytest.approx(img[:2, :2, 0].mean())
    with pytest.raises(ValueError):
        M.downsample(img, 4)


def _noisy_runs(times, rng, bias=0.0, sigma=1.0, h=60, w=80):
    """Images of an unbiased (or biased) estimator whose variance ~ 1/time."""
    ref = _img(h, w, 1.0)
    out = []
    for t in times:
        a = ref + bias + rng.normal(0, sigma / math.sqrt(t), ref.shape)
        out.append(M.mse(a, ref))
    return out


def test_slope_recovers_minus_one_on_exact_data():
    t = np.array([0.25, 0.5, 1, 2, 4])
    slope, icpt, r2 = M.loglog_slope(t, 3.0 / t)
    assert slope == pytest.approx(-1.0)
    assert icpt == pytest.approx(math.log(3.0))
    assert r2 == pytest.approx(1.0)


def test_slope_recovers_minus_one_on_noisy_images():
    rng = np.random.default_rng(1)
    t = [0.25, 0.5, 1, 2, 4]
    slope, _, _ = M.loglog_slope(t, _noisy_runs(t, rng))
    assert slope == pytest.approx(-1.0, abs=0.1)
    a = M.assess(t, _noisy_runs(t, rng), [0] * 5, [0.0] * 5)
    assert a["verdict"] == "stable"


def test_plateau_flagged_for_biased_estimator():
    rng = np.random.default_rng(2)
    t = [0.25, 0.5, 1, 2, 4]
    mses = _noisy_runs(t, rng, bias=0.5, sigma=0.05)   # bias^2 dominates
    slope, _, _ = M.loglog_slope(t, mses)
    assert slope > -0.3
    assert M.assess(t, mses, [0] * 5, [0.0] * 5)["verdict"] == "plateau (bias?)"


def test_floor_removes_reference_noise():
    t = np.array([0.5, 1, 2, 4, 8])
    floor = 0.01
    mses = 1.0 / t + floor                     # converging, but measured against a noisy ref
    assert M.loglog_slope(t, mses)[0] > -1.0
    assert M.loglog_slope(t, mses, floor=floor)[0] == pytest.approx(-1.0)


def test_verdicts_nan_fireflies_jump():
    t = [0.5, 1, 2]
    good = [1.0, 0.5, 0.25]
    assert M.assess(t, good, [0, 1, 0], [0, 0, 0])["verdict"] == "NaN/Inf"
    assert M.assess(t, good, [0, 0, 0], [0, 0, 0.01])["verdict"] == "fireflies"
    jump = [1.0, 0.1, 0.3]                     # more time, 3x worse: a firefly arrived
    assert M.has_jump(t, jump)
    assert M.assess(t, jump, [0] * 3, [0] * 3)["verdict"] == "fireflies"
    assert M.assess(t, [1.0, 0.9, 0.85], [0] * 3, [0] * 3)["verdict"] == "plateau (bias?)"
    assert M.assess(t, [1.0, 0.7, 0.5], [0] * 3, [0] * 3)["verdict"].startswith("slow")
    assert M.assess(t, [1.0, 0.1, 0.01], [0] * 3, [0] * 3)["verdict"].startswith("unsettled")
    assert M.assess([1.0], [1.0], [0], [0])["verdict"] == "n/a"


def test_tonemap_display_only():
    img = np.zeros((2, 3, 3))
    img[0] = 1e6
    img[1, 0, 0] = np.nan
    out = M.tonemap(img, 1.0)
    assert out.shape == img.shape and np.isfinite(out).all()
    assert out.min() >= 0 and out.max() <= 1
    assert out[-1, 0, 0] > 0.99                 # rows flipped: image row 0 is the bottom


def test_plateau_at_the_end_is_flagged():
    t = [0.25, 0.5, 1, 2, 4]
    mses = [1.0, 0.5, 0.25, 0.24, 0.245]        # fell, then stopped: bias shows late
    a = M.assess(t, mses, [0] * 5, [0] * 5)
    assert a["slope"] < -0.3 and a["tail_slope"] > -0.2
    assert a["verdict"] == "plateau (bias?)"
    ok = M.assess(t, [1.0 / x for x in t], [0] * 5, [0] * 5)
    assert ok["tail_slope"] == pytest.approx(-1.0) and ok["verdict"] == "stable"


def test_fireflies_take_precedence_over_a_late_plateau():
    t = [0.25, 0.5, 1, 2]
    mses = [5.9, 0.62, 0.86, 0.52]              # PATH on the caustic: falls, then outliers
    a = M.assess(t, mses, [0] * 4, [0.0012, 0.0006, 0.0008, 0.0012])
    assert a["tail_slope"] > -0.2 and a["verdict"] == "fireflies"


def test_chart_sees_nan_behind_the_films_nan_to_num():
    from bench import chart
    from engine.core.film import Film
    chart._instrument_film()
    f = Film(2, 2)
    f.add_camera(np.array([0, 1]), np.array([[np.nan, 0, 0], [1, 1, 1]]))
    f.add_light(np.array([[0, 0, 0], [0, 0, 0], [np.inf, 0, 0], [0, 0, 0]]), 4)
    img = f.image()
    assert np.isfinite(img).all()               # the film hides them ...
    assert chart._NONFINITE["last"] == 2        # ... the bench still counts them
