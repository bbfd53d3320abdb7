"""NaN and Inf estimates are counted where they arise, and reported (issue 8).

The film drops a non-finite camera sample and the light tracer a non-finite
splat, so the image stays finite either way: ``np.isfinite(image)`` cannot
tell a clean render from one whose every sample was NaN.  The counts in
``RenderResult.stats`` and the warning can, and ``stats.assert_clean`` checks
them.  The wrong variants inject NaN or Inf into one render's own instances
(through ``render(prepare=...)``), never into a shared module.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

import scenes
from engine.core.film import Film
from engine.core.renderer import render
from engine.core.scene_data import DIFFUSE, EnvironmentData
from engine.core.settings import RenderSettings
from probes import BadEnvironment, nan_camera_paths
from stats import assert_clean, nonfinite_counts

W, H, SPP = 16, 12, 2


def small_scene():
    """A ground quad and a box on it under a uniform sky: every estimator sees
    the environment on nearly every path."""
    cam = scenes.look_at((0, -4, 2.5), (0, 0, 0.3), fov_deg=40, width=W, height=H)
    mats = scenes.materials((DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.8, 0.3, 0.2)))
    parts = [(*scenes.quad(size=6.0), 0), (*scenes.box((-0.5, -0.5, 0), (0.5, 0.5, 1)), 1)]
    return scenes.assemble(parts, cam, EnvironmentData(), mats)


def inf_light_paths(ctx, tracer):
    """prepare(): this render's light paths start with infinite flux from the
    upper sky (the camera paths keep the true sky)."""
    tracer.ctx = copy.copy(ctx)
    tracer.ctx.env = BadEnvironment(ctx.env, np.inf, z_min=0.5)


def test_film_drops_and_counts_nonfinite_camera_samples():
    f = Film(2, 2)
    f.add_camera(np.arange(4), np.array([[np.nan, 0, 0], [1, 1, 1], [np.inf, 1, 1], [2, 2, 2]]))
    f.add_camera(np.arange(4), np.ones((4, 3)))
    img = f.image()
    assert f.nonfinite_samples == 2 and f.nonfinite == 0
    assert np.allclose(img.reshape(4, 3)[:, 0], [0.5, 1.0, 0.5, 1.5])   # a bad sample adds 0
    f.add_light(np.zeros((4, 3)), 4, nonfinite=3)
    assert f.nonfinite_splats == 3
    assert "2 of 8 camera samples and 3 light-path splats" in f.warnings()[0]


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR"])
def test_clean_render_has_zero_nonfinite_counts(method):
    r = render(small_scene(), RenderSettings(method=method, samples=SPP, seed=1))
    assert_clean(r)
    assert r.image.mean() > 0.05
    assert not any("NaN" in w for w in r.warnings), r.warnings


def test_path_returning_nan_for_every_sample_is_caught():
    """The issue's case: a PATH that returns NaN for every sample.  Its image is
    black and finite (the old ``isfinite`` checks pass); the count does not."""
    r = render(small_scene(), RenderSettings(method="PATH", samples=SPP, seed=1),
               prepare=nan_camera_paths())
    total = W * H * SPP
    n = r.stats["nonfinite_samples"]
    print(f"all-NaN PATH: {n} of {total} samples counted non-finite, image max "
          f"{r.image.max():.3g}")
    assert np.isfinite(r.image).all() and r.image.max() == 0.0     # what isfinite saw
    assert n >= 0.95 * total              # nearly every path sees the sky (not one killed early)
    assert any(f"{n} of {total} camera samples" in w for w in r.warnings), r.warnings
    with pytest.raises(AssertionError):
        assert_clean(r)


def test_some_nan_camera_samples_are_counted_and_dropped():
    """NaN only from the sky near the zenith: some samples, not all."""
    clean = render(small_scene(), RenderSettings(method="PATH", samples=SPP, seed=1))
    r = render(small_scene(), RenderSettings(method="PATH", samples=SPP, seed=1),
               prepare=nan_camera_paths(np.nan, z_min=0.9))
    n = r.stats["nonfinite_samples"]
    print(f"zenith-NaN PATH: {n} of {W * H * SPP} samples non-finite; image mean "
          f"{r.image.mean():.3f} (clean {clean.image.mean():.3f})")
    assert 0 < n < W * H * SPP
    assert any(f"{n} of {W * H * SPP} camera samples" in w for w in r.warnings), r.warnings
    assert 0 < r.image.mean() < clean.image.mean()      # dropped samples add nothing
    with pytest.raises(AssertionError):
        assert_clean(r)


def test_light_mode_camera_half_nan_is_counted():
    """LIGHT mode's camera half (the sky seen directly): a NaN sky there."""
    sc = small_scene()
    cam = scenes.look_at((0, -4, 1.0), (0, 0, 1.2), fov_deg=60, width=W, height=H)
    sc.camera = cam                                  # sees the sky above the horizon
    r = render(sc, RenderSettings(method="LIGHT", samples=SPP, seed=1),
               prepare=nan_camera_paths())
    counts = nonfinite_counts(r)
    print(f"LIGHT with a NaN sky for its camera half: {counts}")
    assert counts["nonfinite_samples"] > 0 and counts["nonfinite_splats"] == 0
    with pytest.raises(AssertionError):
        assert_clean(r)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")     # inf / inf in roulette
def test_infinite_light_splats_are_counted_and_dropped():
    r = render(small_scene(), RenderSettings(method="LIGHT", samples=SPP, seed=1),
               prepare=inf_light_paths)
    counts = nonfinite_counts(r)
    print(f"LIGHT with infinite flux from the upper sky: {counts}, image mean "
          f"{r.image.mean():.3f}")
    assert counts["nonfinite_splats"] > 0 and counts["nonfinite_samples"] == 0
    assert np.isfinite(r.image).all()                       # hidden from isfinite ...
    n = counts["nonfinite_splats"]
    assert any(f"{n} light-path splats" in w for w in r.warnings), r.warnings   # ... not from the user
    with pytest.raises(AssertionError):
        assert_clean(r)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_bidir_infinite_splats_are_counted_and_dropped():
    """BIDIR's own splats (t = 1) from an infinite upper sky are dropped and
    counted, like LIGHT's (its camera side sees the same sky and counts too)."""
    r = render(small_scene(), RenderSettings(method="BIDIR", samples=SPP, seed=1),
               prepare=inf_light_paths)
    counts = nonfinite_counts(r)
    print(f"BIDIR with infinite flux from the upper sky: {counts}")
    assert counts["nonfinite_splats"] > 0
    assert np.isfinite(r.image).all()
    n = counts["nonfinite_splats"]
    assert any(f"{n} light-path splats" in w for w in r.warnings), r.warnings
    with pytest.raises(AssertionError):
        assert_clean(r)


def test_assert_clean_needs_the_counts():
    """A result without the counts (an old renderer) does not pass as clean."""
    with pytest.raises(AssertionError):
        assert_clean({"nonfinite_pixels": 0})
