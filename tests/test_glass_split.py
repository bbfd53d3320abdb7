"""Fresnel splitting on the camera's delta chain (path_tracer.SPLIT_VERTICES).

A camera path that meets glass with only delta vertices before it traces
both lobes, each weighted by its Fresnel probability, instead of drawing
one.  The image keeps its expectation (the same as the drawn lobes'), and
light seen through the chain (a sun reflected in glass) loses the draw's
variance.  Each check is shown to fail on a deliberately wrong split
(``RenderContext.split_flaw``, one render's own context):
- "drawn": the drawn lobe keeps its whole weight (the other lobe's share
  counted twice);
- "eta": the other lobe's refraction without its 1/eta^2 (radiance through
  one interface only: a few per cent of the ball's pixels);
- "distinct": the repeated lanes summed as if distinct (a repeated lane's
  earlier contribution lost).
"""
import numpy as np
import pytest

import scenes as S
from engine.core.context import RenderContext
from envmaps import sky_with_sun
from stats import region_means, render_seeds, z_scores

K = 8
SAMPLES = 32
METHODS = ("PATH", "BIDIR")
FLAWS = ("drawn", "eta", "distinct")


def close_glass(width=24, height=18):
    """A glass ball (IOR 1.5) filling most of the view, on a grey floor,
    under a soft sky: through the ball every pixel mixes reflection and
    refraction, and no small bright source makes the estimates heavy-tailed
    (the drawn lobes' standard errors then hold)."""
    cam = S.look_at((0, -2.0, 1.2), (0, 0, 0.6), fov_deg=40, width=width, height=height)
    mats = S.materials((S.DIFFUSE, (0.7, 0.7, 0.7)), (S.GLASS, (1.0, 1.0, 1.0), 1.5))
    V, F, N = S.quad(size=6.0)
    parts = [(V, F, N, 0), (*S.uv_sphere((0, 0, 0.6), 0.6, 32, 16), 1)]
    return S.assemble(parts, cam, S.EnvironmentData(image=S._soft_sky()), mats)


def glint_ball(width=24, height=18):
    """A glass ball alone under a sky with a sun (8 degrees wide, 500x the
    sky) in front of it: its reflection and the images through the ball
    after internal reflections cover whole pixels, so the variance of the
    lobe draw, not of the pixel footprint, is what the check sees."""
    cam = S.look_at((0, -3.0, 0.6), (0, 0, 0.6), fov_deg=30, width=width, height=height)
    img = sky_with_sun(h=256, w=512, sun_dir=(0.3, -0.6, 0.74), sun_radiance=500.0, sun_cos=0.99)
    return S.assemble([(*S.uv_sphere((0, 0, 0.6), 0.6, 48, 24), 0)], cam,
                      S.EnvironmentData(image=img), S.materials((S.GLASS, (1.0, 1.0, 1.0), 1.5)))


def flawed(flaw):
    def make(scene, settings, cancel=None, accel=None):
        ctx = RenderContext(scene, settings, cancel, accel=accel)
        ctx.split_flaw = flaw
        return ctx
    return make


@pytest.fixture(scope="module")
def drawn_lobes():
    """Per method, the close-glass scene's region means with one lobe drawn
    (glass_split off): the reference of the checks below."""
    scene = close_glass()
    return scene, {m: region_means(render_seeds(scene, K, method=m, samples=SAMPLES,
                                                glass_split=False, seed=1))
                   for m in METHODS}


@pytest.mark.parametrize("method", METHODS + ("LIGHT",))
def test_split_agrees_with_drawn_lobes(drawn_lobes, method):
    scene, ref = drawn_lobes
    split = region_means(render_seeds(scene, K, method=method, samples=SAMPLES, glass_split=True,
                                      seed=2))
    if method == "LIGHT":       # its camera half is PATH's loop; checked against PATH's lobes
        ref = {"LIGHT": ref["PATH"]}
    z = z_scores(split, ref[method])
    assert z.max() < 4.0, z.round(2)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("flaw", FLAWS)
def test_split_check_rejects_a_wrong_split(drawn_lobes, method, flaw):
    """The agreement check above, on a wrong split: it must fail.  Measured
    (2026-12-16, these seeds, PATH and BIDIR): z of 46 (drawn), 11.5-11.8
    (eta), 170-210 (distinct) against the threshold 4."""
    scene, ref = drawn_lobes
    wrong = region_means(render_seeds(scene, K, method=method, samples=SAMPLES, glass_split=True,
                                      seed=2, make_context=flawed(flaw)))
    assert z_scores(wrong, ref[method]).max() > 4.0


@pytest.mark.parametrize("method", METHODS)
def test_split_removes_the_lobe_draws_variance(method):
    """On the glint ball the per-pixel variance over seeds falls by two
    orders of magnitude (measured 0.003-0.007 of the drawn lobes' over
    three seed sets); the check asks for 20x, and the image keeps its mean."""
    scene = glint_ball()
    drawn = render_seeds(scene, K, method=method, samples=16, glass_split=False, seed=3)
    split = render_seeds(scene, K, method=method, samples=16, glass_split=True, seed=3)
    v_drawn = drawn.var(axis=0, ddof=1).sum()
    v_split = split.var(axis=0, ddof=1).sum()
    assert v_split < v_drawn / 20, (v_split, v_drawn)
    # the whole image's mean agrees (the drawn lobes' standard error rules)
    se = np.sqrt(drawn.mean(axis=(1, 2, 3)).var(ddof=1) / K + split.mean(axis=(1, 2, 3)).var(ddof=1) / K)
    assert abs(drawn.mean() - split.mean()) < 4 * se


def test_split_only_on_the_delta_chain():
    """Glass seen after a diffuse vertex is drawn as before: with the ball
    hidden from the camera's direct view and from every chain of delta
    vertices, the split and the drawn renders are the same image (the same
    samples, no lane repeated)."""
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    cam = S.look_at((0, -2.0, 2.0), (0, 0, 0), fov_deg=30)
    mats = S.materials((S.DIFFUSE, (0.7, 0.7, 0.7)), (S.GLASS, (1.0, 1.0, 1.0), 1.5))
    # the camera looks down at a diffuse floor; the ball is behind the camera
    V, F, N = S.quad(size=6.0)
    parts = [(V, F, N, 0), (*S.uv_sphere((0, -3.0, 3.0), 0.8, 24, 12), 1)]
    scene = S.assemble(parts, cam, S.EnvironmentData(image=S._soft_sky()), mats)
    imgs = [render(scene, RenderSettings(method="PATH", samples=4, seed=5, glass_split=g),
                   processes=False).image for g in (False, True)]
    assert imgs[0].max() > 0
    np.testing.assert_array_equal(imgs[0], imgs[1])


def test_roulette_sees_the_throughput_without_the_split_share():
    """A split lane's throughput carries its lobes' probabilities (``share``):
    the roulette from RR_START on ignores them, on the chain and past it
    (else it would draw the lobes again: a lane with share 0.04 would
    survive 1 time in 25); before RR_START no lane is rouletted, and the
    shares are left as they are."""
    from engine.core.path_tracer import RR_START, _survival
    F32 = np.float32
    bmax = np.array([0.5, 0.04 * 0.8, 0.96 * 0.5, 0.04 * 0.9], F32)
    share = np.array([1.0, 0.04, 0.96, 0.04], F32)
    # lanes 0, 1: non-delta (past the chain); lanes 2, 3: glass on the chain
    s = share.copy()
    q = _survival(RR_START, bmax, s)
    np.testing.assert_allclose(q, [0.5, 0.8, 0.5, 0.9], rtol=1e-6)
    np.testing.assert_array_equal(s, share)
    assert _survival(RR_START - 1, bmax, s) is None
    assert _survival(1, bmax, s) is None
    np.testing.assert_array_equal(s, share)
    q = _survival(RR_START, bmax, None)                           # nothing split
    np.testing.assert_allclose(q, np.minimum(bmax, 0.95), rtol=1e-6)
