"""Orthographic projections in the core camera (orthographic cameras and
orthographic 3D viewports, issue 14).

- geometry: parallel rays that start on the projection's near plane (ndc z = -1,
  also when it lies behind the view point, as in Blender's orthographic
  viewport), and ``project`` inverts ``generate_rays``, oblique (shifted) too;
- PATH through an orthographic camera matches the known answer of an
  unoccluded diffuse plane under a uniform sky (radiance = albedo);
- LIGHT through an orthographic camera (its connection importance 1 / A_pix,
  DESIGN.md sec. 5 for a camera that sees along one direction) agrees with
  PATH region by region, and a light tracer whose pixel area is 8 % off fails
  the same check.
"""
import numpy as np
import pytest

import scenes
from engine.core.camera import Camera
from engine.core.context import RenderContext
from engine.core.film import Film
from engine.core.light_tracer import LightTracer
from engine.core.path_tracer import trace_camera_paths
from engine.core.scene_data import DIFFUSE, CameraData, EnvironmentData
from engine.core.settings import RenderSettings
from stats import region_means, render_seeds, z_scores


def ortho_camera(eye, target, scale=4.0, width=24, height=18, clip=(0.1, 100.0),
                 shift=(0.0, 0.0)):
    """CameraData of an orthographic camera as Blender builds it (ortho_scale
    over the larger side, shift in units of that side)."""
    base = scenes.look_at(eye, target, width=width, height=height)
    n, f = clip
    aspect = width / height
    sx, sy = (scale, scale / aspect) if aspect >= 1 else (scale * aspect, scale)
    P = np.eye(4)
    P[0, 0], P[1, 1] = 2.0 / sx, 2.0 / sy
    P[2, 2], P[2, 3] = -2.0 / (f - n), -(f + n) / (f - n)
    P[0, 3], P[1, 3] = 2.0 * shift[0] * max(sx, sy) / sx, 2.0 * shift[1] * max(sx, sy) / sy
    return CameraData(cam_to_world=base.cam_to_world, projection=P, width=width, height=height)


def test_orthographic_rays_are_parallel_and_start_on_the_near_plane():
    cam = Camera(ortho_camera((1, -6, 3), (0, 0, 0.5), clip=(-20.0, 40.0), shift=(0.1, -0.05)))
    assert cam.orthographic
    rng = np.random.default_rng(1)
    px, py = rng.random(500) * cam.width, rng.random(500) * cam.height
    o, d = cam.generate_rays(px, py)
    np.testing.assert_allclose(d, np.broadcast_to(cam.forward, d.shape), atol=1e-12)
    # near plane at camera-space z = +20: behind the view point, as in Blender's
    # orthographic viewport (clip start -clip_end/2)
    z = (o - cam.origin) @ cam.R[:, 2]
    np.testing.assert_allclose(z, 20.0, atol=1e-9)
    # project() inverts generate_rays at any depth, and measures the distance back
    t = rng.uniform(0.5, 50.0, 500)
    pix, ok, cos_c, dist, wc = cam.project(o + t[:, None] * d)
    assert ok.all() and (cos_c == 1).all()
    np.testing.assert_array_equal(pix, py.astype(int) * cam.width + px.astype(int))
    np.testing.assert_allclose(dist, t, rtol=1e-9)
    np.testing.assert_allclose(wc, -d, atol=1e-12)
    # points before the near plane are not seen
    _, ok2, _, _, _ = cam.project(o - 1.0 * d)
    assert not ok2.any()
    # the image plane is scale x scale/aspect world units: A_pix = (4 * 3) / (24 * 18)
    assert cam.pixel_area == pytest.approx(4.0 * 3.0 / (24 * 18), rel=1e-12)


def test_oblique_orthographic_projection_keeps_ndc_along_the_ray():
    data = ortho_camera((0, -6, 0), (0, 0, 0))
    data.projection[0, 2] = 0.3            # ndc x drifts with depth: oblique rays
    cam = Camera(data)
    o, d = cam.generate_rays(np.array([3.5, 20.25]), np.array([9.5, 2.75]))
    for t in (1.0, 30.0):
        pix, ok, _, dist, _ = cam.project(o + t * d)
        assert ok.all()
        assert list(pix) == [9 * 24 + 3, 2 * 24 + 20]
        np.testing.assert_allclose(dist, t, rtol=1e-9)
    assert abs(d[0] @ cam.forward) < 0.999


def plane_under_sky(albedo=0.6, width=16, height=12):
    V, F, N = scenes.quad(size=40.0)
    cam = ortho_camera((0.3, -3, 5), (0, 0, 0), scale=3.0, width=width, height=height)
    mats = scenes.materials((DIFFUSE, (albedo,) * 3))
    return scenes.assemble([(V, F, N, 0)], cam, EnvironmentData(color=np.ones(3)), mats)


def test_orthographic_path_tracer_matches_the_plane_under_a_uniform_sky():
    imgs = render_seeds(plane_under_sky(0.6), K=6, method="PATH", samples=4, seed=3)
    z = z_scores(region_means(imgs, (2, 2)), 0.6)
    assert (z < 4).all(), z
    # an answer 5 % off is rejected by the same check
    zw = z_scores(region_means(imgs, (2, 2)), 0.63)
    print(f"ortho PATH vs albedo 0.6: max z {z.max():.2f}; vs 0.63: min z {zw.min():.1f}")
    assert (zw > 4).any()


K = 10
SAMPLES = 16
GRID = (2, 3)


def ortho_sun_scene():
    s = scenes.scene_sun_diffuse()
    s.camera = ortho_camera((0, -5, 2.5), (0, 0, 0.4), scale=4.5,
                            width=s.camera.width, height=s.camera.height)
    return s


def light_images(scene, pixel_area_factor=1.0):
    """K LIGHT renders (the renderer's split: camera paths end at the first
    diffuse vertex, light paths splat there), optionally with the pixel area of
    this context's camera instance scaled: the deliberately wrong variant."""
    out = []
    for k in range(K):
        ctx = RenderContext(scene, RenderSettings(method="LIGHT", seed=k))
        ctx.camera.pixel_area *= pixel_area_factor
        tracer = LightTracer(ctx)
        film = Film(ctx.camera.width, ctx.camera.height)
        pixels = np.arange(ctx.camera.num_pixels)
        for i in range(SAMPLES):
            rng = np.random.default_rng([k, i, 99])
            film.add_camera(pixels, trace_camera_paths(ctx, pixels, rng, first_diffuse_ends=True))
            b = tracer.trace(len(pixels), rng)
            film.add_light(b.image, b.paths)
        out.append(film.image().astype(np.float64))
    return np.stack(out)


def test_orthographic_light_tracer_agrees_with_path_and_a_wrong_pixel_area_fails():
    scene = ortho_sun_scene()
    path = region_means(render_seeds(scene, K=K, method="PATH", samples=SAMPLES, seed=5), GRID)
    light = region_means(light_images(scene), GRID)
    z = z_scores(light, path)
    assert (z < 4).all(), z
    wrong = region_means(light_images(scene, pixel_area_factor=1.08), GRID)
    zw = z_scores(wrong, path)
    assert zw.max() > 4, zw
    print(f"ortho LIGHT vs PATH: max z {z.max():.2f}; pixel area x1.08: max z {zw.max():.2f}")


def test_orthographic_bidir_agrees_with_path_and_a_wrong_pixel_area_fails():
    """BIDIR's splats and its camera pdfs through an orthographic camera
    (importance 1/A_pix, first-hit area pdf cos/A_pix)."""
    scene = ortho_sun_scene()
    path = region_means(render_seeds(scene, K=K, method="PATH", samples=SAMPLES, seed=5), GRID)
    bidir = region_means(render_seeds(scene, K=K, method="BIDIR", bidir_light_fraction=1.0, samples=SAMPLES, seed=7), GRID)
    z = z_scores(bidir, path)

    def wrong_area(ctx, tracer):                  # this render's camera instance only
        ctx.camera.pixel_area *= 1.15
    wrong = region_means(render_seeds(scene, K=K, method="BIDIR", bidir_light_fraction=1.0, samples=SAMPLES, seed=7,
                                      prepare=wrong_area), GRID)
    zw = z_scores(wrong, path)
    print(f"ortho BIDIR vs PATH: max z {z.max():.2f}; pixel area x1.15: max z {zw.max():.2f}")
    assert (z < 4).all(), z
    assert zw.max() > 4, zw
