"""Determinism, cancellation, time limit and degenerate input in the core."""
import numpy as np
import pytest

import scenes
from engine.renderer import render
from engine.scene_data import EnvironmentData, SceneError
from engine.settings import RenderSettings


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_same_seed_same_image_any_thread_count(method):
    sc = scenes.scene_sun_diffuse(width=40, height=30)
    kw = dict(method=method, samples=3, seed=5)
    a = render(sc, RenderSettings(threads=1, **kw), batch_pixels=256).image
    b = render(sc, RenderSettings(threads=2, **kw), batch_pixels=256).image
    c = render(sc, RenderSettings(threads=2, **kw), batch_pixels=256).image
    d = render(sc, RenderSettings(threads=2, **dict(kw, seed=6)), batch_pixels=256).image
    assert np.array_equal(a, b) and np.array_equal(b, c)
    assert not np.array_equal(a, d)


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_cancel_leaves_a_valid_partial_image(method):
    sc = scenes.scene_sun_diffuse(width=64, height=48)
    done = []                      # Esc pressed after a few batches have finished

    r = render(sc, RenderSettings(method=method, samples=1000), cancel=lambda: len(done) >= 3,
               progress=lambda f, s: done.append(f), batch_pixels=512)
    assert r.cancelled and r.passes < 1000
    assert np.isfinite(r.image).all() and r.image.max() > 0


def test_time_limit_stops_the_render():
    sc = scenes.scene_sun_diffuse(width=32, height=24)
    r = render(sc, RenderSettings(samples=100000, time_limit=0.5))
    assert not r.cancelled and 1 <= r.passes < 100000
    assert r.stats["wall_seconds"] < 30       # a stop, not a speed claim


def test_progress_and_updates_are_reported():
    sc = scenes.scene_flat()
    seen, images = [], []
    r = render(sc, RenderSettings(samples=4), progress=lambda f, s: seen.append((f, s)),
               update=images.append)
    assert len(images) == 4 and images[-1].shape == (18, 24, 3)
    assert seen[-1][0] == pytest.approx(1.0) and "Pass" in seen[-1][1]
    assert r.stats["rays"] > 0 and 0 <= r.stats["embree_share"] <= 1


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_empty_scene_renders_the_background(method):
    sc = scenes.assemble([], scenes.look_at((0, -3, 0), (0, 0, 0)), EnvironmentData(color=np.full(3, 0.5)))
    r = render(sc, RenderSettings(method=method, samples=2))
    assert np.allclose(r.image, 0.5)


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_nan_and_degenerate_triangles_give_a_finite_image(method):
    sc = scenes.scene_sun_diffuse()
    V = np.vstack([sc.vertices, [[np.nan, 0, 0], [1, 1, 1], [1, 1, 1]]]).astype(np.float32)
    n = len(sc.vertices)
    F = np.vstack([sc.triangles, [[n, n + 1, n + 2], [n + 1, n + 1, n + 2], [0, 0, 0]]]).astype(np.int32)
    sc.vertices, sc.triangles = V, F
    sc.normals = np.concatenate([sc.normals, np.zeros((3, 3, 3), np.float32)])
    sc.material = np.concatenate([sc.material, [0, 0, 0]]).astype(np.int32)
    sc.object_id = np.concatenate([sc.object_id, [0, 0, 0]]).astype(np.int32)
    r = render(sc, RenderSettings(method=method, samples=2))
    assert np.isfinite(r.image).all() and r.image.max() > 0
    assert any("degenerate" in w for w in r.warnings)


def test_unknown_projection_is_refused_clearly():
    sc = scenes.scene_flat()
    P = np.eye(4)
    P[3] = (0.0, 0.0, -0.5, 0.5)            # neither pinhole nor orthographic
    sc.camera.projection = P
    with pytest.raises(SceneError, match="perspective"):
        render(sc, RenderSettings(samples=1))


def test_camera_inside_an_object_is_finite():
    sc = scenes.furnace_scene()
    sc.camera = scenes.look_at((0, 0, 0), (0, 1, 0), width=16, height=12)
    for method in ("PATH", "LIGHT"):
        r = render(sc, RenderSettings(method=method, samples=2))
        assert np.isfinite(r.image).all()
