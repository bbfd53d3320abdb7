"""VCM (engine/core/vcm.py): BIDIR plus merging, weighted by the VCM weights.

Statistical checks follow DESIGN.md sec. 8 (K seeds, region means, 4
combined standard errors).  Wrong variants are set on one render's own
tracer through ``render(prepare=...)``:
- ``kernel_area_scale``: merges normalized by 1.25 x pi r^2 instead of pi r^2;
- ``merge_weighted = False``: merges added with weight 1 (no VCM weight);
- ``primary_in_weights = True``: no merges at the primary camera vertex x1
  (the default) but the other strategies' weights still count them.
The furnace is the sharp test for merging: on a sphere the photons within
a ball of radius r lie on a cap of area exactly pi r^2, so merging there is
unbiased at any radius and a large radius gives merges a large share.  By
default VCM does not merge at x1 (``merge_at_primary = False``); on the
furnace sphere alone every merge would be at x1, so the furnace tests of
merging itself use SmallVCM's rule (``merge_at_primary = True``), and the
mirror furnace (the sphere also seen in a mirror: merges at x2) tests the
default rule.  Consistency is tested twice: on scene_caustic's directly
seen caustic (x1 merges, SmallVCM's rule, against BIDIR) and on
scene_caustic_glass, the caustic seen through a glass ball (merges at x3,
the default rule, against PATH).
"""
import functools

import numpy as np
import pytest

import scenes
from bench.metrics import direct_view
from engine.core import vcm
from engine.core.renderer import render
from engine.core.settings import RenderSettings
from stats import agree, assert_clean, region_means, render_seeds, tracer_attrs, z_scores

K = 8
GRID = (2, 3)
SMALL_RADIUS = 0.05          # scene units; the scenes are 2-6 units wide


@functools.lru_cache(maxsize=None)
def bidir_regions(name, samples=4, seed=1):
    return region_means(render_seeds(getattr(scenes, name)(), K=K, method="BIDIR", bidir_light_fraction=1.0,
                                     samples=samples, seed=seed), GRID)


def vcm_regions(name, samples=4, seed=2, prepare=None, **kw):
    return region_means(render_seeds(getattr(scenes, name)(), K=K, method="VCM", samples=samples,
                                     seed=seed, prepare=prepare, **kw), GRID)


# --- agreement with BIDIR where there are no S D S paths ----------------------------
@pytest.mark.parametrize("name", ["furnace_scene", "scene_sun_diffuse", "scene_mirror", "scene_glass",
                                  "scene_flat", "scene_sparse", "scene_occluder"])
def test_agrees_with_bidir_at_a_small_radius(name):
    a, b = vcm_regions(name, vcm_radius=SMALL_RADIUS), bidir_regions(name)
    assert agree(a, b), z_scores(a, b)


@functools.lru_cache(maxsize=None)
def furnace_bidir():
    return bidir_regions("furnace_scene", samples=8)


PRIMARY = dict(merge_at_primary=True)      # SmallVCM's rule: x1 merges too


def _furnace_vcm(**attrs):
    return vcm_regions("furnace_scene", samples=8, vcm_radius=0.3, prepare=tracer_attrs(**attrs))


def test_furnace_at_a_large_radius_agrees():
    a, b = _furnace_vcm(**PRIMARY), furnace_bidir()
    assert agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("attrs", [dict(kernel_area_scale=1.25), dict(merge_weighted=False)],
                         ids=["kernel_area_x1.25", "unweighted_merge"])
def test_furnace_check_rejects_wrong_merges(attrs):
    a, b = _furnace_vcm(**PRIMARY, **attrs), furnace_bidir()
    print(f"furnace VCM {attrs}: max z {np.abs(z_scores(a, b)).max():.1f}")
    assert not agree(a, b)


# --- no merging at the primary camera vertex (the default) ----------------------------
def _furnace_image(method, seed=4, **attrs):
    return render(scenes.furnace_scene(), RenderSettings(method=method, samples=4, seed=seed,
                                                         vcm_radius=0.3, bidir_light_fraction=1.0),
                  prepare=tracer_attrs(**attrs) if attrs else None, processes=False).image


def test_without_merges_beyond_x1_vcm_is_bidir():
    """On the furnace sphere alone (convex: every camera vertex is x1) the
    default VCM merges nowhere, and every weight that counts a merge at x1
    has left it out: the image is BIDIR's, sample for sample.  The wrong
    variant (x1 merges skipped but still in the weights) loses their share."""
    b = _furnace_image("BIDIR")
    np.testing.assert_allclose(_furnace_image("VCM"), b, rtol=1e-9, atol=1e-12)
    wrong = _furnace_image("VCM", primary_in_weights=True)
    print(f"furnace: mean BIDIR {b.mean():.4f}, x1 merges skipped but weighted {wrong.mean():.4f}")
    assert wrong.mean() < 0.9 * b.mean()


def mirror_furnace(width=24, height=18):
    """The furnace sphere (albedo 0.8, uniform sky 1) above a perfect mirror
    floor, the camera looking down at the mirror: the top of the image sees
    the sphere (x1), the bottom its reflection (x1 the mirror, x2 the
    sphere, where the default VCM merges; light tracing cannot reach it)."""
    V, F, N = scenes.uv_sphere((0, 0, 1.2), 1.0)
    M = scenes.quad(size=12.0)
    cam = scenes.look_at((0, -4.5, 0.9), (0, 0, -0.6), fov_deg=45, width=width, height=height)
    mats = scenes.materials((scenes.DIFFUSE, (0.8,) * 3), (scenes.MIRROR, (1.0,) * 3))
    return scenes.assemble([(V, F, N, 0), (*M, 1)], cam,
                           scenes.EnvironmentData(color=np.ones(3)), mats)


@functools.lru_cache(maxsize=None)
def mirror_furnace_bidir():
    return region_means(render_seeds(mirror_furnace(), K=K, method="BIDIR", bidir_light_fraction=1.0, samples=16, seed=1),
                        GRID)


def _mirror_vcm(**attrs):
    # r = 0.5: the cap is still exact on the unit sphere, and the merges at
    # x2 carry 10-15 % of the reflection (16 samples: a 1.25x kernel area
    # shows at z ~ 6, measured 4.4 at 8)
    return region_means(render_seeds(mirror_furnace(), K=K, method="VCM", samples=16, seed=2,
                                     vcm_radius=0.5, prepare=tracer_attrs(**attrs) if attrs else None),
                        GRID)


def test_mirror_furnace_at_a_large_radius_agrees():
    a, b = _mirror_vcm(), mirror_furnace_bidir()
    assert agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("attrs", [dict(kernel_area_scale=1.25), dict(merge_weighted=False),
                                   dict(primary_in_weights=True)],
                         ids=["kernel_area_x1.25", "unweighted_merge", "x1_merges_in_weights"])
def test_mirror_furnace_check_rejects_wrong_merges(attrs):
    a, b = _mirror_vcm(**attrs), mirror_furnace_bidir()
    print(f"mirror furnace VCM {attrs}: max z {np.abs(z_scores(a, b)).max():.1f}")
    assert not agree(a, b)


# --- the strategy images split the image exactly (bookkeeping: the weights
# themselves meet a known answer in test_vcm_bowl.py) ---------------------------
@pytest.mark.parametrize("rule", ["default", "merge_at_primary"])
def test_strategy_images_with_merges_sum_to_the_image(rule):
    scene, attrs = ((mirror_furnace(), {}) if rule == "default"
                    else (scenes.scene_sun_diffuse(), PRIMARY))
    r = render(scene, RenderSettings(method="VCM", samples=4, seed=3, max_bounces=6,
                                     bidir_strategy_images=True,
                                     vcm_radius=0.5 if rule == "default" else 0.0),
               prepare=tracer_attrs(**attrs) if attrs else None)
    assert_clean(r)
    total = sum(r.strategies.values())
    assert np.allclose(total, r.image, rtol=1e-5, atol=1e-6)
    merge = sum(img for k, img in r.strategies.items() if k[0] == "merge")
    print(f"{rule}: merge share {merge.mean() / r.image.mean():.3f}")
    assert merge.mean() > 0.05 * r.image.mean()            # merges carry a real share here
    assert not np.allclose(total - merge, r.image, rtol=1e-5, atol=1e-6)


# --- consistency on the caustic ------------------------------------------------------
# scene_caustic's caustic is seen directly (E D S S L), where BIDIR's light
# tracing makes a reference that converges; the default VCM leaves those x1
# merges to light tracing, so these tests merge at x1 (SmallVCM's rule): the
# merge estimator and the radius schedule are the same at every depth.
@functools.lru_cache(maxsize=None)
def caustic_reference():
    imgs = render_seeds(scenes.scene_caustic(), K=K, method="BIDIR", bidir_light_fraction=1.0, samples=16, seed=1)
    return imgs


def test_bias_at_a_fixed_radius_falls_as_the_radius_shrinks():
    ref = region_means(caustic_reference(), GRID)
    big = vcm_regions("scene_caustic", samples=8, vcm_radius=0.4, vcm_alpha=1.0,
                      prepare=tracer_attrs(**PRIMARY))
    small = vcm_regions("scene_caustic", samples=8, vcm_radius=0.1, vcm_alpha=1.0,
                        prepare=tracer_attrs(**PRIMARY))
    assert_bias_falls(big, small, ref, "caustic, fixed radius 0.4", "0.1")


def assert_bias_falls(big, small, ref, big_label, small_label):
    """The larger fixed radius disagrees with the reference, the smaller one
    agrees, and its largest region bias is under half the larger's."""
    bias_big = np.abs(big.mean(0) - ref.mean(0)).max()
    bias_small = np.abs(small.mean(0) - ref.mean(0)).max()
    print(f"{big_label}: max z {z_scores(big, ref).max():.1f}, bias {bias_big:.3g}; "
          f"{small_label}: max z {z_scores(small, ref).max():.1f}, bias {bias_small:.3g}")
    assert not agree(big, ref)
    assert agree(small, ref)
    assert bias_small < 0.5 * bias_big


def _mse_vs_passes(passes, alpha, r0, seeds=2):
    """The MSE over the pixels that see the floor or the sky directly, where
    the caustic and every merge are.  The ball's pixels are left out: there
    the camera sees the 0.6 deg sun reflected (E S+ L), a rare bright sample
    of the camera paths alone, the same in every method, whose one hit in a
    2-seed sample outweighs the rest (measured at 32 passes with Fresnel
    splitting: 84 % of the MSE in one pixel of the ball, 89 of 105)."""
    scene = scenes.scene_caustic()
    mask = direct_view(scene)
    ref_imgs = caustic_reference()[:, mask]
    ref = ref_imgs.mean(axis=0)
    ref_var = ref_imgs.var(axis=0, ddof=1).mean() / len(ref_imgs)   # the reference's own noise
    out = []
    for p in passes:
        imgs = render_seeds(scene, K=seeds, method="VCM", samples=p, seed=50 + p,
                            vcm_radius=r0, vcm_alpha=alpha, prepare=tracer_attrs(**PRIMARY))
        out.append(max(((imgs[:, mask] - ref) ** 2).mean() - ref_var, 1e-12))
    return np.array(out)


PASSES = (2, 8, 32)


def footprint(scene):
    """One pixel footprint at the scene's centre, whatever ``vcm.RADIUS_PIXELS``
    (the automatic r_0 is that many footprints)."""
    from engine.core.accel import Accel
    from engine.core.camera import Camera
    return vcm.automatic_radius(Camera(scene.camera), Accel(scene).box) / vcm.RADIUS_PIXELS


def two_footprints(scene):
    """r_0 of two pixel footprints (the automatic radius when the slope below
    was measured)."""
    return 2.0 * footprint(scene)


def _slope(passes, mse):
    return np.polyfit(np.log(passes), np.log(mse), 1)[0]


SLOPE = -0.4       # measured -0.51 with the shrinking radius, -0.25 with a fixed one


@pytest.mark.parametrize("alpha", [0.75, 1.0], ids=["shrinking", "wrong_fixed_radius"])
def test_error_falls_with_the_passes(alpha):
    """MSE against the BIDIR reference (its own noise subtracted) at 2, 8 and
    32 passes: the log-log slope.  A fixed radius (alpha = 1, the same
    seeds) must fail: its error stalls at the merging bias."""
    mse = _mse_vs_passes(PASSES, alpha, two_footprints(scenes.scene_caustic()))
    s = _slope(PASSES, mse)
    print(f"caustic VCM (r_0 two footprints, alpha {alpha}): MSE {np.round(mse, 2)} at passes {PASSES}, "
          f"log-log slope {s:.2f}")
    if alpha < 1:
        assert s < SLOPE
    else:
        assert not s < SLOPE


# --- consistency on a caustic seen through glass (the default rule) ------------------
# scene_caustic_glass: most pixels see the caustic through a glass ball
# (E S D S L), so VCM merges at the floor vertex x3, behind two refractions,
# under its default rule.  The reference is PATH (no merging, unbiased):
# its camera paths reach the 2.6 deg sun through the lens by BSDF sampling.
# BIDIR agrees with it there but is noisier per CPU second.
@functools.lru_cache(maxsize=None)
def glass_view_reference():
    return render_seeds(scenes.scene_caustic_glass(), K=K, method="PATH", samples=512, seed=1)


def glass_view_vcm(radius_footprints, samples=32, alpha=1.0, seed=2, prepare=None):
    sc = scenes.scene_caustic_glass()
    return region_means(render_seeds(sc, K=K, method="VCM", samples=samples, seed=seed,
                                     vcm_radius=footprint(sc) * radius_footprints,
                                     vcm_alpha=alpha, prepare=prepare), GRID)


def test_glass_view_bias_at_a_fixed_radius_falls_as_the_radius_shrinks():
    """At a fixed radius (alpha = 1) of one pixel footprint (the automatic
    r_0) VCM's view through the glass is biased (the caustic blurred over r
    on a floor patch the viewer magnifies 3x: measured -21 % in the
    brightest regions, z 9.7); at a quarter of it the bias is a fifth of that
    and the check cannot tell VCM from the reference."""
    ref = region_means(glass_view_reference(), GRID)
    assert_bias_falls(glass_view_vcm(1.0), glass_view_vcm(0.25), ref,
                      "through glass, fixed r = 1 footprint", "0.25")


@pytest.mark.parametrize("attrs", [dict(kernel_area_scale=1.25), dict(merge_weighted=False)],
                         ids=["kernel_area_1.25", "unweighted_merges"])
def test_glass_view_check_rejects_wrong_merges(attrs):
    """The small-radius agreement above has power: merges normalized by
    1.25 pi r^2 (measured max z 6.8) or added without their VCM weight (9.0)
    fail it, with the same seeds."""
    ref = region_means(glass_view_reference(), GRID)
    bad = glass_view_vcm(0.25, prepare=tracer_attrs(**attrs))
    print(f"{attrs}: max z {z_scores(bad, ref).max():.1f}")
    assert not agree(bad, ref)


GLASS_PASSES = (4, 16, 64, 256)
GLASS_SLOPE = -0.45      # measured -0.64 and -0.59 (two seed sets) shrinking, -0.29 and -0.25 fixed


@pytest.mark.parametrize("alpha", [0.75, 1.0], ids=["shrinking", "wrong_fixed_radius"])
def test_glass_view_error_falls_with_the_passes(alpha):
    """Per-pixel MSE against the PATH reference (its own noise subtracted) at
    4 to 256 passes from r_0 = one footprint: the log-log slope.  The
    merges sit behind the viewer ball (default rule).  A fixed radius must
    fail: its error stalls at the merging bias."""
    sc = scenes.scene_caustic_glass()
    ref_imgs = glass_view_reference()
    ref = ref_imgs.mean(axis=0)
    ref_var = ref_imgs.var(axis=0, ddof=1).mean() / len(ref_imgs)
    mse = []
    for p in GLASS_PASSES:
        imgs = render_seeds(sc, K=2, method="VCM", samples=p, seed=50 + p,
                            vcm_radius=footprint(sc), vcm_alpha=alpha)
        mse.append(max(((imgs - ref) ** 2).mean() - ref_var, 1e-12))
    s = _slope(GLASS_PASSES, np.array(mse))
    print(f"through glass, VCM alpha {alpha}: MSE {np.round(mse)} at passes {GLASS_PASSES}, "
          f"slope {s:.2f} (reference noise {ref_var:.0f})")
    if alpha < 1:
        assert s < GLASS_SLOPE
    else:
        assert not s < GLASS_SLOPE


def test_glass_view_reference_is_sound():
    """The PATH reference agrees with BIDIR (no merging either) on every
    region, so the checks above measure VCM, not the reference."""
    ref = region_means(glass_view_reference(), GRID)
    b = region_means(render_seeds(scenes.scene_caustic_glass(), K=K, method="BIDIR", bidir_light_fraction=1.0,
                                  samples=32, seed=3), GRID)
    assert agree(b, ref), z_scores(b, ref)


# --- settings, schedule, determinism -------------------------------------------------
def test_radius_schedule_and_automatic_radius():
    assert vcm.pass_radius(0.2, 0.75, 0) == pytest.approx(0.2)
    assert vcm.pass_radius(0.2, 0.75, 15) == pytest.approx(0.2 * 16 ** -0.125)
    assert vcm.pass_radius(0.2, 1.0, 99) == pytest.approx(0.2)
    r = render(scenes.scene_caustic(), RenderSettings(method="VCM", samples=3, seed=1))
    assert_clean(r)
    r0 = r.stats["vcm_radius0"]
    assert 0 < r0 < 0.5
    assert r.stats["vcm_radius_last"] == pytest.approx(vcm.pass_radius(r0, 0.75, 2))
    r = render(scenes.scene_caustic(), RenderSettings(method="VCM", samples=1, vcm_radius=0.07))
    assert r.stats["vcm_radius0"] == pytest.approx(0.07)


@pytest.mark.parametrize("bad", [dict(vcm_radius=-1.0), dict(vcm_radius=float("nan")),
                                 dict(vcm_alpha=0.0), dict(vcm_alpha=1.5)])
def test_bad_settings_are_refused_with_a_message(bad):
    with pytest.raises(ValueError, match="vcm_"):
        RenderSettings(method="VCM", **bad).validated()


def test_same_seed_same_image_at_any_thread_count_and_batch_size():
    sc = scenes.scene_glass(width=40, height=30)

    def img(threads, batch_pixels=1 << 14, seed=42):
        s = RenderSettings(method="VCM", samples=3, seed=seed, threads=threads)
        return render(sc, s, batch_pixels=batch_pixels).image

    ref = img(1)
    assert np.array_equal(ref, img(2))
    for bp in (97, 300):
        np.testing.assert_allclose(img(2, bp), ref, rtol=1e-6, atol=1e-9)
    assert not np.array_equal(ref, img(1, seed=43))
