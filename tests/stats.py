"""Statistical comparison helpers (DESIGN.md sec. 8)."""
from __future__ import annotations

import numpy as np

from engine.renderer import render
from engine.settings import RenderSettings


# Counts the renderer keeps of NaN/Inf estimates (engine/film.py): camera samples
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


def render_seeds(scene, K=8, **settings):
    """K independent renders -> (K, H, W, 3)."""
    base = settings.pop("seed", 0)
    prepare = settings.pop("prepare", None)        # render(prepare=): one render's instances
    out = []
    for k in range(K):
        r = render(scene, RenderSettings(seed=base * 1000 + k, **settings), prepare=prepare)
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
