"""BIDIR (engine/core/bidir.py) agrees with PATH and LIGHT; its weights sum to one.

These checks pin one light subpath per pixel (``bidir_light_fraction=1``,
issue 10's estimator); the automatic light fraction and thinned light
subpaths have their own checks in test_bidir_fraction.py.

Statistical checks follow DESIGN.md sec. 8: K independent seeds, region
means, |a - b| < 4 combined standard errors.  Each is paired with a
deliberately wrong BIDIR that must fail the same check; the wrong variants
are switched on per tracer instance (an attribute set right after
``BidirTracer.__init__``), so no module that another estimator uses is
patched:

- ``drop_nee``: the NEE strategy (s = 1) left out of the other strategies'
  weights (the weights then sum to more than one);
- ``disk_pdf``: the camera-side weights (s = 0, s = 1) evaluate the DISK
  region's p(y|w) while the photons come from HULL or BOXES;
- ``no_cos``: the first light vertex's area density p_e without |cos theta_x|.
"""
import functools

import numpy as np
import pytest

import scenes
from engine.core import bidir as bidir_mod
from engine.core import plane as plane_mod
from engine.core.renderer import render
from engine.core.scene_data import DIFFUSE, EnvironmentData
from engine.core.settings import RenderSettings
from stats import agree, region_means, render_seeds, z_scores

K = 8
SAMPLES = 8
GRID = (2, 3)
ALL = [(p, d) for p in ("DISK", "RECT", "HULL", "BOXES") for d in ("UNIFORM", "LUMINANCE", "PRODUCT")]


def _wrong(tracer, variant):
    if variant == "drop_nee":
        tracer.drop_nee_from_weights = True
    elif variant == "no_cos":
        tracer.cos_x_in_weights = False
    elif variant == "disk_pdf":
        tracer.pdf_region = plane_mod.make_region("DISK", tracer.ctx.accel.box)
    elif variant is not None:
        raise ValueError(variant)


def wrong_bidir(variant):
    """``render(prepare=...)``: this render's BIDIR tracer uses the variant."""
    def prepare(ctx, tracer):
        _wrong(tracer, variant)
    return prepare


@functools.lru_cache(maxsize=None)
def path_regions(name, samples=16, max_bounces=8):
    imgs = render_seeds(getattr(scenes, name)(), K=K, method="PATH", samples=samples,
                        max_bounces=max_bounces, seed=7)
    return region_means(imgs, GRID)


def bidir_regions(name, plane="BOXES", direction="PRODUCT", samples=SAMPLES, seed=13, **kw):
    imgs = render_seeds(getattr(scenes, name)(), K=K, method="BIDIR", bidir_light_fraction=1.0, samples=samples,
                        plane_domain=plane, direction_sampling=direction, seed=seed, **kw)
    return region_means(imgs, GRID)


# --- agreement with PATH and LIGHT --------------------------------------------
@pytest.mark.parametrize("name", ["scene_sun_diffuse", "scene_mirror", "scene_glass", "scene_flat",
                                  "scene_sparse", "scene_occluder"])
def test_agrees_with_path(name):
    a, b = path_regions(name), bidir_regions(name)
    assert agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("name", ["scene_sparse", "scene_occluder"])
@pytest.mark.parametrize("plane,direction", ALL)
def test_every_region_and_density_agrees(name, plane, direction):
    a, b = path_regions(name), bidir_regions(name, plane, direction, samples=4)
    assert agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("name,plane", [("scene_sun_diffuse", "HULL"), ("scene_glass", "BOXES")])
def test_agrees_with_light(name, plane):
    light = region_means(render_seeds(getattr(scenes, name)(), K=K, method="LIGHT", samples=16,
                                      plane_domain=plane, seed=17), GRID)
    b = bidir_regions(name, plane)
    assert agree(light, b), z_scores(light, b)


def _furnace(samples=8, **kw):
    """Sphere rings (centre, middle, rim; the sphere is ~8.5 pixels in radius)
    and a background corner."""
    imgs = render_seeds(scenes.furnace_scene(), K=K, method="BIDIR", bidir_light_fraction=1.0, samples=samples, seed=21, **kw)
    H, W = imgs.shape[1:3]
    yy, xx = np.mgrid[0:H, 0:W]
    r = np.hypot(yy + 0.5 - H / 2, xx + 0.5 - W / 2)
    rings = [(r < 3), (r >= 3) & (r < 6), (r >= 6) & (r < 7.5)]
    sphere = np.stack([imgs[:, m].mean(axis=(1, 2)) for m in rings], axis=1)
    return sphere, imgs[:, :3, :3]


def test_furnace():
    sphere, corner = _furnace()
    assert agree(sphere, 0.8), z_scores(sphere, 0.8)
    assert np.allclose(corner, 1.0)


def test_furnace_rejects_missing_cosine():
    # 4x the samples: a margin over z = 4
    sphere, _ = _furnace(samples=32, prepare=wrong_bidir("no_cos"))
    print(f"furnace, no |cos theta_x|: max z {z_scores(sphere, 0.8).max():.1f}")
    assert not agree(sphere, 0.8), z_scores(sphere, 0.8)


# --- wrong weights fail the PATH check ------------------------------------------
def test_rejects_nee_dropped_from_weights():
    a = path_regions("scene_sun_diffuse")
    b = bidir_regions("scene_sun_diffuse", prepare=wrong_bidir("drop_nee"))
    print(f"sun_diffuse, NEE dropped from weights: max z {z_scores(a, b).max():.1f}")
    assert not agree(a, b)


@pytest.mark.parametrize("name,plane", [("scene_sun_diffuse", "HULL"), ("scene_sparse", "BOXES")])
def test_rejects_disk_pdf_in_weights(name, plane):
    a = path_regions(name)
    b = bidir_regions(name, plane, samples=24, prepare=wrong_bidir("disk_pdf"))
    print(f"{name}, DISK pdf in weights, photons from {plane}: max z {z_scores(a, b).max():.1f}")
    assert not agree(a, b)


# --- the weights sum to one -------------------------------------------------------
def _strategies(seed, max_bounces=3, samples=4, name="scene_sun_diffuse", prepare=None, **kw):
    return render(getattr(scenes, name)(), RenderSettings(
        method="BIDIR", bidir_light_fraction=1.0, samples=samples, seed=seed, max_bounces=max_bounces,
        bidir_strategy_images=True, **kw), prepare=prepare)


def test_strategy_list():
    st = bidir_mod.STRATEGIES
    assert st[0] == (0, 2) and len(st) == 1 + 3 + 4 + 5 + 6
    s, t = np.array(st).T
    assert (bidir_mod._sid(s, t) == np.arange(len(st))).all()
    assert bidir_mod._sid(3, 5) == bidir_mod.REST


@pytest.mark.parametrize("name", ["scene_sun_diffuse", "scene_glass"])
def test_strategy_images_sum_to_the_image(name):
    # 8 samples: with 4, the rarest strategies here ((3, 3), (1, 5), (0, 6))
    # are empty for some seeds under either sampler
    r = _strategies(6, max_bounces=6, samples=8, name=name)
    total = sum(r.strategies.values())
    assert np.allclose(total, r.image, rtol=1e-5, atol=1e-6)
    assert r.strategies["rest"].max() > 0                 # depths 5-7 land in 'rest'
    # Every strategy that can carry light here does (the identity is not vacuous):
    # on the all-diffuse scene every (s, t) of depths 1-4 is nonzero.
    if name == "scene_sun_diffuse":
        for st, img in r.strategies.items():
            if st != "rest" and st != (0, 2):
                assert img.max() > 0, st
        missing = total - r.strategies[(1, 2)]
        assert not np.allclose(missing, r.image, rtol=1e-5, atol=1e-6)


def _by_depth(r):
    """(H, W, 3) per depth k = 0..4: the sum over s of the (s, t) images."""
    out = np.zeros((5,) + r.image.shape)
    for st, img in r.strategies.items():
        if st != "rest":
            out[st[0] + st[1] - 2] += img
    return out


@functools.lru_cache(maxsize=None)
def _path_cumulative(name="scene_sun_diffuse"):
    """PATH with max_bounces = k - 1 holds the depths 0..k: (K, 4, R)."""
    out = []
    for k in range(1, 5):
        imgs = render_seeds(getattr(scenes, name)(), K=K, method="PATH", samples=16,
                            max_bounces=k - 1, seed=31)
        out.append(region_means(imgs, GRID))
    return np.stack(out, axis=1)


def _bidir_cumulative(name="scene_sun_diffuse", prepare=None):
    out = []
    for k in range(K):
        d = _by_depth(_strategies(400 + k, max_bounces=3, samples=8, name=name, prepare=prepare))
        cum = np.cumsum(d, axis=0)[1:]                         # depths <= 1, 2, 3, 4
        out.append(region_means(cum, GRID))
    return np.stack(out)


def test_each_depth_sums_to_path():
    """For each depth k = 1..4 the weighted strategies of depth <= k sum to
    PATH truncated at k surface vertices."""
    a, b = _path_cumulative(), _bidir_cumulative()
    for k in range(4):
        assert agree(a[:, k], b[:, k]), (k + 1, z_scores(a[:, k], b[:, k]))


def test_depth_check_rejects_nee_dropped_from_weights():
    a, b = _path_cumulative(), _bidir_cumulative(prepare=wrong_bidir("drop_nee"))
    print(f"depth sums, NEE dropped: max z per depth "
          f"{[round(float(z_scores(a[:, k], b[:, k]).max()), 1) for k in range(4)]}")
    assert not agree(a[:, 0], b[:, 0])                          # depth 1 already


# --- a small scene on a vast ground plane --------------------------------------
def _vast_ground(half=5e5, width=24, height=18):
    V = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], np.float32)
    F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    N = np.broadcast_to(np.float32([0, 0, 1]), (2, 3, 3))
    cam = scenes.look_at((0, -4, 2.5), (0, 0, 0.3), fov_deg=40, width=width, height=height)
    mats = scenes.materials((DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.8, 0.3, 0.2)))
    parts = [(V, F, N, 0), (*scenes.box((-0.5, -0.5, 0), (0.5, 0.5, 1)), 1)]
    from envmaps import sky_with_sun
    env = EnvironmentData(image=sky_with_sun(h=32, w=64, sun_radiance=50.0, sun_cos=0.99))
    return scenes.assemble(parts, cam, env, mats)


def test_vast_ground_plane_agrees_with_path_where_light_is_black():
    sc = _vast_ground()
    path = region_means(render_seeds(sc, K=K, method="PATH", samples=8, seed=41), GRID)
    bd = region_means(render_seeds(sc, K=K, method="BIDIR", bidir_light_fraction=1.0, samples=8, seed=43), GRID)
    assert agree(path, bd), z_scores(path, bd)
    light = render(sc, RenderSettings(method="LIGHT", samples=8, seed=45))
    assert light.stats["photon_camera_share"] < 1e-3          # LIGHT alone: next to no photon
    # ... so its floor is (nearly) black where PATH and BIDIR see a lit floor.
    assert light.image[:4].mean() < 0.05 * path[:, :3].mean()


def test_vast_ground_check_rejects_nee_dropped_from_weights():
    sc = _vast_ground()
    path = region_means(render_seeds(sc, K=K, method="PATH", samples=8, seed=41), GRID)
    bd = region_means(render_seeds(sc, K=K, method="BIDIR", bidir_light_fraction=1.0, samples=8, seed=43,
                                   prepare=wrong_bidir("drop_nee")), GRID)
    print(f"vast ground, NEE dropped from weights: max z {z_scores(path, bd).max():.1f}")
    assert not agree(path, bd)


# --- determinism -------------------------------------------------------------------
def test_same_seed_same_image_at_any_thread_count():
    sc = scenes.scene_sun_diffuse()
    imgs = [render(sc, RenderSettings(method="BIDIR", bidir_light_fraction=1.0, samples=2, seed=9, threads=t)).image
            for t in (1, 3)]
    assert np.array_equal(imgs[0], imgs[1])


# --- bad input renders finite, as PATH and LIGHT do ---------------------------------
def test_bad_input_renders_finite():
    from test_robustness_core import _bad_texel_env, two_object_scene
    out = render(two_object_scene(32, 24, env=_bad_texel_env()),
                 RenderSettings(method="BIDIR", bidir_light_fraction=1.0, samples=4, seed=1))
    assert np.isfinite(out.image).all() and out.image.min() >= 0 and out.image.mean() > 0.05
    black = render(two_object_scene(32, 24, env=EnvironmentData(color=np.zeros(3))),
                   RenderSettings(method="BIDIR", bidir_light_fraction=1.0, samples=2))
    assert np.isfinite(black.image).all() and not black.image.any()
    with np.errstate(over="ignore"):
        huge = render(two_object_scene(16, 12, env=EnvironmentData(
            image=np.full((8, 16, 3), 3e38, np.float32), strength=100.0)),
            RenderSettings(method="BIDIR", bidir_light_fraction=1.0, samples=1))
    assert np.isfinite(huge.image).all()


def test_empty_scene_and_no_bounces():
    cam = scenes.look_at((0, -4, 1), (0, 0, 0), width=16, height=12)
    empty = scenes.assemble([], cam, EnvironmentData(color=np.full(3, 0.7)))
    out = render(empty, RenderSettings(method="BIDIR", bidir_light_fraction=1.0, samples=2))
    assert np.allclose(out.image, 0.7)
    # max_bounces = 0: direct light only; s = 0, s = 1 and t = 1 share it
    sc = scenes.scene_sun_diffuse()
    a = region_means(render_seeds(sc, K=K, method="PATH", samples=8, max_bounces=0, seed=51), GRID)
    b = region_means(render_seeds(sc, K=K, method="BIDIR", bidir_light_fraction=1.0, samples=8, max_bounces=0, seed=53), GRID)
    assert agree(a, b), z_scores(a, b)


# --- cancellation: tests/test_robustness_core.py::test_cancel_stops_within_a_bounce[BIDIR-*]
