"""Rough metal (GLOSSY, GGX) rendered by PATH, LIGHT and BIDIR: the three agree
region by region (DESIGN.md sec. 8), and a wrong alpha (roughness not squared)
in one render's own context fails the same check."""
import functools

import numpy as np
import pytest

import scenes
from stats import agree, region_means, render_seeds, z_scores

K = 8
SAMPLES = 16
GRID = (2, 3)


@functools.lru_cache(maxsize=None)
def regions(method, wrong=False):
    prepare = None
    if wrong:
        def prepare(ctx, tracer):                      # alpha = roughness, not roughness^2
            ctx.mat_alpha = np.sqrt(ctx.mat_alpha)
            if hasattr(tracer, "mat_rec"):
                tracer.mat_rec[:, 4] = ctx.mat_alpha
    imgs = render_seeds(scenes.scene_rough_metal(), K=K, method=method, samples=SAMPLES,
                        seed=3 if method == "PATH" else 5, prepare=prepare)
    return region_means(imgs, GRID)


@pytest.mark.parametrize("method", ["LIGHT", "BIDIR"])
def test_glossy_agrees_with_path(method):
    z = z_scores(regions(method), regions("PATH"))
    assert (z < 4.0).all(), z


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR"])
def test_wrong_alpha_fails(method):
    other = "BIDIR" if method == "PATH" else "PATH"        # LIGHT's noise would hide PATH's error
    z = z_scores(regions(method, wrong=True), regions(other))
    assert z.max() > 4.0, z
