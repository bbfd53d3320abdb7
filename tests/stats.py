"""Statistical comparison helpers (DESIGN.md sec. 8)."""
from __future__ import annotations

import numpy as np

from engine.core.renderer import render
from engine.core.settings import RenderSettings


# Counts the renderer keeps of NaN/Inf estimates (engine/core/film.py): camera samples
# and light splats dropped where they arise, and pixels the film's last guard zeroed.
NONFINITE_STATS = ("nonfinite_samples", "nonfinite_splats", "nonfinite_pixels")


def nonfinite_counts(result) -> dict:
    """{name: count} from a RenderResult or a stats dict (Blender's LAST_STATS);
    a missing count is None, so that it fails ``assert_clean``."""
    stats = result.stats if hasattr(result, "stats") else result
    return {k: stats.get(k) for k in NONFINITE_STATS}


def assert_clean(result, image=None):
    """No estimate of this render was NaN or Inf, and its image is finite.

    ``np.isfinite(image)`` alone proves nothing: the film drops non-finite
    estimates, so a renderer returning NaN for every sample gives a black,
    finite image.  The counts are what show it."""
    counts = nonfinite_counts(result)
    assert all(isinstance(v, int) and v == 0 for v in counts.values()), counts
    img = result.image if image is None and hasattr(result, "image") else image
    if img is not None:
        assert np.isfinite(img).all()


def render_seeds(scene, K=8, make_light_tracer=None, make_context=None, **settings):
    """K independent renders -> (K, H, W, 3).

    ``make_light_tracer`` / ``make_context`` / ``prepare`` inject a
    deliberately wrong estimator into these renders only (engine.core.renderer.render).
    """
    base = settings.pop("seed", 0)
    hooks = {"make_light_tracer": make_light_tracer, "prepare": settings.pop("prepare", None)}
    if make_context is not None:
        hooks["make_context"] = make_context
    out = []
    for k in range(K):
        r = render(scene, RenderSettings(seed=base * 1000 + k, **settings), **hooks)
        assert_clean(r)
        out.append(r.image.astype(np.float64))
    return np.stack(out)


def region_means(images, grid=(3, 4), channel_mean=True):
    """(K, H, W, 3) -> (K, R) luminance-like means over a grid of regions."""
    K, H, W, _ = images.shape
    gy, gx = grid
    ys = np.linspace(0, H, gy + 1).astype(int)
    xs = np.linspace(0, W, gx + 1).astype(int)
    vals = []
    for i in range(gy):
        for j in range(gx):
            blk = images[:, ys[i]:ys[i + 1], xs[j]:xs[j + 1]]
            vals.append(blk.mean(axis=(1, 2, 3)) if channel_mean else blk.mean(axis=(1, 2)))
    return np.stack(vals, axis=1)


def mean_se(samples):
    """Mean and standard error over axis 0."""
    K = samples.shape[0]
    return samples.mean(axis=0), samples.std(axis=0, ddof=1) / np.sqrt(K)


def z_scores(a, b):
    """|mean_a - mean_b| / sqrt(se_a^2 + se_b^2) per region; b may be a constant."""
    ma, sa = mean_se(a)
    if np.ndim(b) == 0 or (hasattr(b, "shape") and b.shape == ma.shape):
        mb, sb = np.broadcast_to(b, ma.shape), 0.0
    else:
        mb, sb = mean_se(b)
    se = np.sqrt(sa ** 2 + sb ** 2)
    return np.abs(ma - mb) / np.maximum(se, 1e-12)


def agree(a, b, z=4.0):
    return bool((z_scores(a, b) < z).all())


def power_z(a, b, b_scaled):
    """The z a check of ``a`` against ``b`` can expect when the light-traced
    part of ``b`` is off by some fraction e: ``b_scaled`` is ``b`` rendered
    with the same seeds by a tracer whose flux is (1 + e) times too large
    (``flux_scaled``), so ``b_scaled - b`` is exactly e times the light-traced
    part (the same paths; roulette is relative, so it does not change).  The
    largest over the regions (the check fails when any region does)."""
    _, sa = mean_se(a) if np.ndim(a) == 2 else (None, 0.0)      # a may be a known answer
    _, sb = mean_se(b)
    shift = np.abs((b_scaled - b).mean(axis=0))
    return float((shift / np.maximum(np.sqrt(sa ** 2 + sb ** 2), 1e-12)).max())


# --- deliberately wrong estimators -----------------------------------------
# Each breaks one estimator instance, never a module other estimators share,
# so a wrong variant cannot leak into another test (any test order).

class PdfScaled:
    """A sampler (plane region or direction density) that delegates to
    ``inner`` but reports ``factor`` times its pdf."""

    def __init__(self, inner, factor):
        self.inner, self.factor = inner, factor

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def sample(self, *args):
        x, p = self.inner.sample(*args)
        return x, p * self.factor

    def pdf(self, *args):
        return self.inner.pdf(*args) * self.factor


def wrong_light_tracer(edit):
    """A ``make_light_tracer`` for render(): a LightTracer of which
    ``edit(tracer)`` breaks this one instance (its region, directions or
    BSDF hooks)."""
    from engine.core.light_tracer import LightTracer

    def make(ctx):
        tracer = LightTracer(ctx)
        edit(tracer)
        return tracer
    return make


def tracer_attrs(**attrs):
    """A ``prepare`` hook for render(): sets ``attrs`` on that render's own
    tracer only (VCM's and BIDIR's wrong-variant switches)."""
    def prepare(ctx, tracer):
        for k, v in attrs.items():
            setattr(tracer, k, v)
    return prepare


def flux_scaled(factor=1.05):
    """A light tracer whose every light path carries ``factor`` times its flux
    (beta0, through a plane pdf divided by ``factor``): the light-traced part
    of the image, and nothing else, is off by ``factor``."""
    return wrong_light_tracer(lambda t: setattr(t, "region", PdfScaled(t.region, 1.0 / factor)))


def light_traced_pixels(scene):
    """(H, W) mask of the pixels whose centre sees a diffuse surface first:
    where LIGHT mode's light-traced part lives (DESIGN.md sec. 6).  A region
    made of them leaves out the camera-side noise (a sun seen in a mirror)."""
    from engine.core.context import RenderContext
    from engine.core.scene_data import DIFFUSE
    ctx = RenderContext(scene, RenderSettings())
    cam = ctx.camera
    pix = np.arange(cam.num_pixels)
    o, d = cam.generate_rays(pix % cam.width + 0.5, pix // cam.width + 0.5)
    h = ctx.accel.intersect(o, d)
    mask = np.zeros(cam.num_pixels, bool)
    idx = np.nonzero(h.hit)[0]
    if len(idx):
        mid = ctx.accel.surface(h, idx)[3]
        mask[idx] = ctx.mat_kind[mid] == DIFFUSE
    return mask.reshape(cam.height, cam.width)


def check_regions(images, mask, grid=(2, 3)):
    """(K, R) region means for the LIGHT = PATH checks: the whole image, the
    light-traced pixels ``mask`` (most power against an error in the
    light-traced part), then a grid (against a local error)."""
    masked = images[:, mask].mean(axis=(1, 2))[:, None]
    return np.concatenate([region_means(images, (1, 1)), masked, region_means(images, grid)],
                          axis=1)
