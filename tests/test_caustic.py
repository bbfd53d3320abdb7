"""The caustic of a glass ball: LIGHT against an independent PATH reference.

The view is the caustic scene's camera zoomed onto the ball's shadow on the
floor (same eye, 22 degree field of view).  Pixels whose centre sees the floor
directly are grouped by where the floor point lies relative to the ball's
shadow: the distance of its line towards the sun from the ball's centre, in
ball radii, is below 0.9 in SHADOW (all its sunlight comes through the glass:
the caustic and its halo), 0.9 to 1.5 in EDGE, above in LIT.  The view through
the ball (E S+ D paths) is path traced by both methods and left out.

The reference is PATH with many samples.  Per pixel it does not converge in
the shadow (it finds the sun through the glass by rare fireflies), but over a
whole region it does: region means with standard errors over K seeds.

1. Mean: LIGHT's region means agree with PATH's, |z| < 4 in every region.
2. Error ratio at equal samples, on SHADOW: the mean squared error of one
   render's region mean is bias^2 + variance.  PATH is unbiased, so its MSE is
   its variance; LIGHT's is its variance plus an unbiased estimate of its bias^2
   against the reference, (m_L - m_P)^2 - se_L^2 - se_P^2 (clipped at 0).
   Variances are scaled from the rendered samples to RATIO_SPP per pixel.
Both checks must reject a LIGHT whose paths die at the glass (no caustic: the
issue's variant) and a LIGHT whose direction pdf is reported 2x too small.
Variants change one render's light tracer instance (``render(prepare=...)``).
"""
from __future__ import annotations

import copy
import functools

import numpy as np
import pytest

import scenes
from engine.core.context import RenderContext
from engine.core.renderer import render
from engine.core.scene_data import DIFFUSE, GLASS
from engine.core.settings import RenderSettings
from stats import assert_clean

W, H, FOV = 48, 36, 22.0
EYE, TARGET = (0, -3.2, 2.0), (0, -0.375, 0.0)    # the target: the ball's centre seen from the sun
SUN = np.array([0.0, 0.5, 0.866]) / np.linalg.norm([0.0, 0.5, 0.866])     # scenes.scene_caustic
BALL_C, BALL_R = np.array([0.0, 0.0, 0.65]), 0.5
REGIONS = {"SHADOW": (0.0, 0.9), "EDGE": (0.9, 1.5), "LIT": (1.5, np.inf)}
K = 8
REF_SPP = 128           # PATH: 8 x 128 spp at 48x36 (= 8 x 512 at 24x18)
LIGHT_SPP = 16
# "Equal samples" of the error ratio (at 48x36; 32 spp at 24x18).  Small enough
# that the reference is precise against one PATH render: the bias^2 estimate's
# noise (se_P^2 (z^2 - 1)) stays below PATH's MSE / MIN_RATIO up to |z| = 3.7.
RATIO_SPP = 8
MIN_RATIO = 10.0


def caustic_view():
    sc = scenes.scene_caustic(W, H)
    sc.camera = scenes.look_at(EYE, TARGET, fov_deg=FOV, width=W, height=H)
    return sc


@functools.lru_cache(maxsize=None)
def region_masks():
    """{name: (H, W) bool} from pixel-centre rays (geometry only, no rendering)."""
    ctx = RenderContext(caustic_view(), RenderSettings())
    cam = ctx.camera
    pix = np.arange(cam.num_pixels)
    o, d = cam.generate_rays(pix % W + 0.5, pix // W + 0.5)
    h = ctx.accel.intersect(o, d)
    floor = np.zeros(len(pix), bool)
    floor[h.hit] = ctx.mat_kind[ctx.accel.material[h.prim[h.hit]]] == DIFFUSE
    x = o + d * np.where(h.hit, h.t, 0.0)[:, None]
    dist = np.linalg.norm(np.cross(BALL_C - x, SUN), axis=1) / BALL_R
    return {k: (floor & (dist >= lo) & (dist < hi)).reshape(H, W)
            for k, (lo, hi) in REGIONS.items()}


def region_stats(method, spp, seed, prepare=None, sampler="SOBOL"):
    """(K, regions) region means of K seeds."""
    masks = region_masks()
    out = []
    for k in range(K):
        r = render(caustic_view(), RenderSettings(method=method, samples=spp, seed=seed + k,
                                                  sampler=sampler),
                   prepare=prepare)
        assert_clean(r)
        lum = r.image.astype(np.float64).mean(axis=2)
        out.append([lum[m].mean() for m in masks.values()])
    return np.array(out)


@functools.lru_cache(maxsize=None)
def path_reference():
    # Independent samples for the reference.  PATH reaches the caustic through
    # the glass only by rare hits (a heavy tail); with Owen-scrambled Sobol the
    # bulk variance nearly vanishes, so 8 seeds that happen to miss the tail
    # report a standard error far below it (EDGE 10.14 +- 0.005 at seed 5000,
    # 11.44 +- 0.49 at seed 7000, against LIGHT's 10.49 +- 0.04).  With RANDOM
    # the spread over seeds carries the per-sample noise that hides the tail
    # (10.38 +- 0.16 at seed 7000).
    return region_stats("PATH", REF_SPP, seed=5000, sampler="RANDOM")


def glass_dead(ctx, tracer):
    """The issue's variant: light paths die at glass (no caustic); camera paths
    keep the glass."""
    tracer.ctx = copy.copy(ctx)
    tracer.ctx.mat_color = np.where((ctx.mat_kind == GLASS)[:, None], 0.0, ctx.mat_color)


class _HalfPdf:
    def __init__(self, sampler):
        self._s = sampler

    def sample(self, u):
        w, p = self._s.sample(u)
        return w, 0.5 * p

    def __getattr__(self, name):
        return getattr(self._s, name)


def wrong_pdf(ctx, tracer):
    """Directions drawn with a pdf reported 2x too small (flux 2x too high)."""
    tracer.directions = _HalfPdf(tracer.directions)


VARIANTS = {"light": None, "glass_dead": glass_dead, "wrong_pdf": wrong_pdf}


@functools.lru_cache(maxsize=None)
def light_stats(variant):
    return region_stats("LIGHT", LIGHT_SPP, seed=6000, prepare=VARIANTS[variant])


def mean_se(a):
    return a.mean(axis=0), a.std(axis=0, ddof=1) / np.sqrt(len(a))


def mean_z(variant):
    (mp, sp), (ml, sl) = mean_se(path_reference()), mean_se(light_stats(variant))
    return (ml - mp) / np.hypot(sp, sl), mp, sp, ml, sl


def error_ratio(variant):
    """PATH's MSE / LIGHT's MSE of the SHADOW region mean at RATIO_SPP spp."""
    i = list(REGIONS).index("SHADOW")
    p, l = path_reference()[:, i], light_stats(variant)[:, i]
    var_p = p.var(ddof=1) * REF_SPP / RATIO_SPP           # one render at RATIO_SPP
    var_l = l.var(ddof=1) * LIGHT_SPP / RATIO_SPP
    bias2 = (l.mean() - p.mean()) ** 2 - p.var(ddof=1) / len(p) - l.var(ddof=1) / len(l)
    return var_p / (var_l + max(bias2, 0.0)), var_p, var_l, bias2


def test_regions_cover_the_caustic():
    m = region_masks()
    n = {k: int(v.sum()) for k, v in m.items()}
    assert min(n.values()) >= 100, n
    ref = path_reference().mean(axis=0)
    assert ref[0] > 0.5 * ref[2], ref                 # the shadow is lit, by the caustic


def _say(variant):
    z, mp, sp, ml, sl = mean_z(variant)
    ratio, var_p, var_l, bias2 = error_ratio(variant)
    print(f"caustic {variant}: " + ", ".join(
        f"{k} LIGHT {a:.3f}+-{b:.3f} PATH {c:.3f}+-{d:.3f} z {e:+.1f}"
        for k, a, b, c, d, e in zip(REGIONS, ml, sl, mp, sp, z)) +
        f"; SHADOW MSE at {RATIO_SPP} spp: PATH {var_p:.3g}, LIGHT {var_l:.3g} + bias^2 "
        f"{bias2:.3g}, ratio {ratio:.1f}")
    return z, ratio


def test_light_agrees_with_the_path_reference():
    z, _ = _say("light")
    assert (np.abs(z) < 4).all(), z


def test_light_has_ten_times_lower_error_on_the_caustic():
    _, ratio = _say("light")
    assert ratio >= MIN_RATIO, ratio


@pytest.mark.parametrize("variant", ["glass_dead", "wrong_pdf"])
def test_both_checks_reject_a_wrong_light_tracer(variant):
    z, ratio = _say(variant)
    assert not (np.abs(z) < 4).all(), z
    assert ratio < MIN_RATIO, ratio
