"""SOBOL renders agree with RANDOM renders; a seed gives one image (issue 9).

SOBOL and RANDOM estimate the same integral: per scene and method, K seeds
of each, region means within 4 combined standard errors (DESIGN.md sec. 8;
the scrambles of different seeds are independent, so the K SOBOL renders
are independent estimates).  Broken SOBOL samplers are passed to
``render(sampler=...)`` (the RANDOM side is untouched) and must fail the
same check:
- PATH: the unscrambled sequence (no shuffle, no scramble: every seed and
  every bounce sees the same points);
- LIGHT: the direction drawn from the plane point's columns (a dimension
  collision: the environment row then follows the BOXES box / HULL face
  choice).
BIDIR (camera subpaths in the camera layout, light subpaths in the light
layout) is checked with both broken samplers.
Determinism: identical images at 1 and 2 threads and for any batch size.
"""
import functools

import numpy as np
import pytest

import scenes
from engine.core import sampler as S
from engine.core.renderer import render
from engine.core.settings import RenderSettings
from stats import agree, region_means, z_scores

K = 8
SAMPLES = 16
GRID = (2, 3)
SCENES = ["furnace_scene", "scene_sun_diffuse", "scene_glass"]
METHODS = ["PATH", "LIGHT", "BIDIR"]


def _regions(name, method, make_sampler, seed0, samples=SAMPLES):
    sc = getattr(scenes, name)()
    imgs = []
    for k in range(K):
        seed = seed0 + k
        # BIDIR with its light subpaths on every lane (c = 1): their sampling is tested
        kw = {"bidir_light_fraction": 1.0} if method == "BIDIR" else {}
        r = render(sc, RenderSettings(method=method, samples=samples, seed=seed, **kw),
                   sampler=make_sampler(seed))
        assert np.isfinite(r.image).all()
        imgs.append(r.image.astype(np.float64))
    return region_means(np.stack(imgs), GRID)


@functools.lru_cache(maxsize=None)
def random_regions(name, method):
    return _regions(name, method, S.RandomSampler, 5000)


@functools.lru_cache(maxsize=None)
def sobol_regions(name, method):
    return _regions(name, method, S.SobolSampler, 0)


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("method", METHODS)
def test_sobol_and_random_agree(name, method):
    a, b = sobol_regions(name, method), random_regions(name, method)
    assert agree(a, b), z_scores(a, b)


def test_render_uses_the_setting():
    sc = scenes.furnace_scene()
    for kind in S.SAMPLERS:
        r = render(sc, RenderSettings(samples=1, sampler=kind))
        assert r.stats["sampler"] == kind


# --- the same check rejects broken SOBOL samplers -------------------------------
def unscrambled(seed):
    s = S.SobolSampler(seed)
    s._shuffle_reversed = lambda rev_index, g: rev_index
    s._scramble = lambda x, seed_: S.reverse_bits(x)
    return s


class DirectionFromThePointsColumns(S.SobolSampler):
    """A dimension collision: the emission draw hands out its first pair
    twice, so the direction (rows by column 2) follows the region choice
    (column 0)."""

    def uniforms(self, lane_seed, index, rev_index, dim, n):
        u = super().uniforms(lane_seed, index, rev_index, dim, n)
        if dim == S.EMISSION and n == 4:
            u = u[:, [0, 1, 0, 1]]
        return u


@pytest.mark.parametrize("name", ["furnace_scene", "scene_glass"])
def test_agreement_rejects_the_unscrambled_sequence_in_path(name):
    bad = _regions(name, "PATH", unscrambled, 0)
    assert not agree(bad, random_regions(name, "PATH"))


@pytest.mark.parametrize("method", ["LIGHT", "BIDIR"])
def test_agreement_rejects_a_direction_drawn_from_the_points_columns(method):
    bad = _regions("furnace_scene", method, DirectionFromThePointsColumns, 0, samples=32)
    ref = _regions("furnace_scene", method, S.RandomSampler, 7000, samples=32)
    z = z_scores(bad, ref)
    print(f"{method} direction from the point's columns: max z {np.abs(z).max():.1f}")
    assert not agree(bad, ref), z


def test_agreement_rejects_the_unscrambled_sequence_in_bidir():
    bad = _regions("scene_glass", "BIDIR", unscrambled, 0)
    z = z_scores(bad, random_regions("scene_glass", "BIDIR"))
    print(f"BIDIR unscrambled: max z {np.abs(z).max():.1f}")
    assert not agree(bad, random_regions("scene_glass", "BIDIR")), z


# --- determinism -----------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", S.SAMPLERS)
def test_same_seed_same_image_at_any_thread_count_and_batch_size(method, kind):
    sc = scenes.scene_glass(width=40, height=30)       # 1200 pixels: 2 batches by default

    def img(threads, batch_pixels=1 << 14):
        s = RenderSettings(method=method, samples=3, seed=42, threads=threads, sampler=kind)
        return render(sc, s, batch_pixels=batch_pixels).image

    ref = img(1)
    assert np.array_equal(ref, img(2))
    for bp in (97, 300):
        other = img(2, bp)
        if method == "PATH":      # BIDIR's inner connections are summed per batch too
            assert np.array_equal(ref, other), bp
        else:
            # light splats are summed per batch: only the order of float64
            # additions changes with the batch size
            np.testing.assert_allclose(other, ref, rtol=1e-6, atol=1e-9)
    s = RenderSettings(method=method, samples=3, seed=43, threads=1, sampler=kind)
    assert not np.array_equal(ref, render(sc, s).image)
