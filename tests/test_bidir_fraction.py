"""BIDIR's light fraction c (engine/core/bidir.py, LightFractionPilot).

A pass traces light subpaths with probability c (``light_pass``); c enters
the light subpaths' emission density and the camera strategies' weights, so
every c in [0, 1] renders the same image in expectation.  The pilot picks c per render
from the moments of its c = 1 passes.  Checks (DESIGN.md sec. 8: K seeds,
region means, 4 combined standard errors), each with a wrong variant that
must fail it:

- thinned BIDIR (c = 1/4) agrees with PATH; with c left out of the s = 0 and
  s = 1 weights (``fraction_in_weights = False``) it does not;
- the automatic c agrees with PATH, and with strategy images the images sum
  to the image (the pilot's passes are not in it when c < 1);
- the pilot's prediction of the second moment at c (from c = 1 samples)
  matches the moment measured at c, and with the same uniforms every single
  contribution at c = 1/2 is its c = 1 value over q + c (1 - q); with the
  camera-only share of dVC left out (``dvcc_in_moments = False``) neither
  holds;
- c = 0 renders PATH's image (PATH's loop), and the choice follows the light:
  c = 0 where PATH's strategies carry it, c > 0 on a caustic;
- the choice and the image do not depend on the worker count.
"""
import functools

import numpy as np
import pytest

import scenes
from engine.core import bidir as bidir_mod
from engine.core.context import RenderContext
from engine.core.environment import LUMA
from engine.core.renderer import render
from engine.core.settings import RenderSettings
from stats import agree, mean_se, region_means, render_seeds, z_scores

K = 8
GRID = (2, 3)


@functools.lru_cache(maxsize=None)
def path_regions(name, samples=16):
    return region_means(render_seeds(getattr(scenes, name)(), K=K, method="PATH",
                                     samples=samples, seed=7), GRID)


def bidir_regions(name, fraction, samples=8, seed=13, prepare=None):
    return region_means(render_seeds(getattr(scenes, name)(), K=K, method="BIDIR",
                                     samples=samples, seed=seed, bidir_light_fraction=fraction,
                                     prepare=prepare), GRID)


def no_fraction_in_weights(ctx, tracer):
    tracer.fraction_in_weights = False


# --- thinned light subpaths --------------------------------------------------------
@pytest.mark.parametrize("name", ["scene_sun_diffuse", "scene_glass"])
def test_thinned_agrees_with_path(name):
    a, b = path_regions(name), bidir_regions(name, 0.25)
    assert agree(a, b), z_scores(a, b)


def test_thinned_rejects_fraction_left_out_of_camera_weights():
    a = path_regions("scene_sun_diffuse")
    b = bidir_regions("scene_sun_diffuse", 0.25, prepare=no_fraction_in_weights)
    print(f"c = 1/4 left out of the s = 0, 1 weights: max z {z_scores(a, b).max():.1f}")
    assert not agree(a, b)


def test_fraction_zero_is_path():
    sc = scenes.scene_sun_diffuse()
    p = render(sc, RenderSettings(method="PATH", samples=4, seed=3)).image
    b = render(sc, RenderSettings(method="BIDIR", samples=4, seed=3, bidir_light_fraction=0.0))
    assert np.array_equal(p, b.image)
    assert b.stats["bidir_light_fraction"] == 0.0


def test_fraction_zero_on_bidirs_own_loop_agrees_with_path():
    """With strategy images c = 0 runs BIDIR's camera loop (balance weights of
    s = 0 and s = 1 only), not PATH's."""
    a = path_regions("scene_sun_diffuse")
    imgs = np.stack([render(scenes.scene_sun_diffuse(), RenderSettings(
        method="BIDIR", samples=8, seed=600 + k, bidir_light_fraction=0.0,
        bidir_strategy_images=True)).image for k in range(K)])
    b = region_means(imgs, GRID)
    assert agree(a, b), z_scores(a, b)


# --- the automatic choice ------------------------------------------------------------
def test_automatic_fraction_agrees_with_path():
    """(Here the pilot chooses c = 0; where it chooses c = 1 the image is the
    c = 1 render's, bit for bit: test_pilot_samples_are_not_reused.)"""
    a = path_regions("scene_sun_diffuse")
    b = bidir_regions("scene_sun_diffuse", -1.0, samples=8)
    assert agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("fraction", [-1.0, 0.25])
def test_strategy_images_sum_to_the_image(fraction):
    r = render(scenes.scene_sun_diffuse(), RenderSettings(
        method="BIDIR", samples=8, seed=5, max_bounces=3, bidir_strategy_images=True,
        bidir_light_fraction=fraction))
    total = sum(r.strategies.values())
    assert np.allclose(total, r.image, rtol=1e-5, atol=1e-6)


def test_choice_follows_the_light():
    """PATH's strategies carry a furnace (c = 0); a caustic of a small bright
    sun through glass needs the light subpaths (c > 0; here 1/4)."""
    f = render(scenes.furnace_scene(), RenderSettings(method="BIDIR", samples=8, seed=1))
    c = render(scenes.scene_caustic(), RenderSettings(method="BIDIR", samples=8, seed=1))
    print("furnace", f.stats["bidir_pilot"], "caustic", c.stats["bidir_pilot"])
    assert f.stats["bidir_light_fraction"] == 0.0
    assert c.stats["bidir_light_fraction"] > 0.0


def test_pilot_samples_are_not_reused():
    """The pilot takes the last PILOT_PASSES sample indices and is left out
    of the image (the choice depends on its samples): where it chooses c = 0
    the image is PATH's of the first samples - PILOT_PASSES, bit for bit;
    where it chooses c > 0, that of a render at that c of samples -
    PILOT_PASSES.  The stats count the passes in the image."""
    P = bidir_mod.PILOT_PASSES
    f = scenes.furnace_scene()
    auto = render(f, RenderSettings(method="BIDIR", samples=8, seed=8))
    assert auto.stats["bidir_light_fraction"] == 0.0
    assert auto.passes == 8 - P and auto.stats["bidir_pilot_passes_dropped"] == P
    assert auto.stats["samples_per_pixel"] == 8 - P
    path = render(f, RenderSettings(method="PATH", samples=8 - P, seed=8))
    assert np.array_equal(auto.image, path.image)
    c = scenes.scene_caustic()
    auto = render(c, RenderSettings(method="BIDIR", samples=8, seed=8))
    chosen = auto.stats["bidir_light_fraction"]
    assert chosen > 0.0
    k = auto.stats["bidir_camera_samples"]
    if k == 1:
        one = render(c, RenderSettings(method="BIDIR", samples=8 - P, seed=8,
                                       bidir_light_fraction=chosen))
    else:       # more camera samples behind the glass: a pilot marks those pixels
        one = render(c, RenderSettings(method="BIDIR", samples=8, seed=8,
                                       bidir_light_fraction=chosen, bidir_camera_samples=k))
        assert one.passes == 8 - P and one.stats["bidir_pilot_passes_dropped"] == P
    assert np.array_equal(auto.image, one.image)


def test_a_render_ending_in_the_pilot_keeps_its_image():
    """A time limit inside the first pass after the pilot: the image (and the
    last progressive update) is the pilot's, never a black film."""
    shown = []
    # three batches a pass (24,576 pixels, min_batches=3); the clock runs out
    # once the pilot's passes are shown, so the first pass after it stays partial
    P = bidir_mod.PILOT_PASSES
    sc = scenes.furnace_scene(width=192, height=128)
    r = render(sc, RenderSettings(method="BIDIR", samples=50, seed=3, time_limit=10.0,
                                  threads=1),
               clock=lambda: 1e9 if len(shown) >= P else 0.0, update=shown.append,
               processes=False, min_batches=3)
    assert r.stats["bidir_pilot_passes_dropped"] == 0 and r.passes == P
    assert r.stats["samples_per_pixel"] == P
    assert r.image.mean() > 0.5 and len(shown) == P + 1 and shown[-1].mean() > 0.5


def test_delta_sun_behind_glass_keeps_light_paths():
    """Light that only light subpaths carry (a delta sun and glass): no pilot, c = 1."""
    from engine.core.lights import SunData
    sc = scenes.scene_glass()
    sc.suns = [SunData(np.array([0.3, -0.2, 0.93]), np.ones(3), 5.0, 0.0)]
    r = render(sc, RenderSettings(method="BIDIR", samples=8, seed=1))
    assert r.stats["bidir_light_fraction"] == 1.0 and r.stats["bidir_pilot"] is None


def test_too_few_passes_keep_one_light_subpath_per_pixel():
    r = render(scenes.furnace_scene(), RenderSettings(
        method="BIDIR", samples=bidir_mod.PILOT_MIN_SAMPLES - 1, seed=1))
    assert r.stats["bidir_light_fraction"] == 1.0 and r.stats["bidir_pilot"] is None


@pytest.mark.parametrize("name,light", [("scene_caustic", True), ("furnace_scene", False)])
def test_same_choice_and_image_on_processes_and_threads(name, light):
    sc = getattr(scenes, name)()
    out = []
    for workers in (1, 2):
        s = RenderSettings(method="BIDIR", samples=8, seed=4, threads=workers)
        a = render(sc, s, processes=True)
        assert a.stats["worker_mode"] == "processes"
        out += [a, render(sc, s, processes=False)]
    c = out[0].stats["bidir_light_fraction"]
    assert (c > 0.0) if light else (c == 0.0)
    assert all(r.stats["bidir_light_fraction"] == c for r in out)
    assert all(np.array_equal(out[0].image, r.image) for r in out[1:])


def test_bad_fraction_is_refused():
    for bad in (1.5, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="bidir_light_fraction"):
            RenderSettings(method="BIDIR", bidir_light_fraction=bad).validated()


# --- the pilot's moments -----------------------------------------------------------------
def _moment_totals(c0, batches, dvcc=True, name="scene_sparse"):
    """Per batch (one pass of every pixel, fresh uniforms): the moment
    sums over pixels for each candidate c, from samples taken at c0."""
    sc = getattr(scenes, name)()
    ctx = RenderContext(sc, RenderSettings(method="BIDIR", max_bounces=3))
    tr = bidir_mod.BidirTracer(ctx)
    tr.dvcc_in_moments = dvcc
    pix = np.arange(ctx.camera.num_pixels)
    rng = np.random.default_rng(int(c0 * 1000) + 17)
    # each batch a pass: with light subpaths with probability c0 (light_pass's marginal)
    return np.stack([tr.trace(pix, rng, None, fraction=c0, moments=True,
                              light_paths=bool(rng.random() < c0)).moment_totals()
                     for _ in range(batches)])


@functools.lru_cache(maxsize=None)
def _predicted(dvcc=True):
    return _moment_totals(1.0, 400, dvcc)


@functools.lru_cache(maxsize=None)
def _measured(c):
    k = bidir_mod.LIGHT_FRACTIONS.index(c)
    return _moment_totals(c, 400 if c == 0.5 else 1600)[:, k]


def test_light_pass_schedule():
    """Each pass has light subpaths with probability c over the seeds, and
    any run of P passes holds floor(c P) or ceil(c P) of them."""
    for c in (0.0625, 0.25, 0.5):
        hits = np.array([[bidir_mod.light_pass(seed, p, c) for p in range(64)]
                         for seed in range(400)])
        per_pass = hits.mean(axis=0)
        se = np.sqrt(c * (1 - c) / 400)
        assert (np.abs(per_pass - c) < 4.5 * se).all(), (c, per_pass)
        for P in (3, 8, 17):
            runs = np.stack([hits[:, a:a + P].sum(axis=1) for a in range(0, 64 - P)])
            assert runs.min() >= np.floor(c * P) and runs.max() <= np.ceil(c * P)
    assert all(bidir_mod.light_pass(3, p, 1.0) for p in range(5))
    assert not any(bidir_mod.light_pass(3, p, 0.0) for p in range(5))


def test_light_passes_take_the_light_sequence_in_order():
    """The k-th pass with light subpaths takes block k of the light sequence
    (photon numbers k x pixels + pixel), so the light subpaths of the first K
    such passes are the sequence's first K blocks, as at c = 1; numbering
    them by the pass index (the wrong variant) leaves gaps."""
    for c in (0.0625, 0.25, 0.5, 0.75):
        for seed in range(50):
            lit = [p for p in range(96) if bidir_mod.light_pass(seed, p, c)]
            ks = [bidir_mod.light_pass_index(seed, p, c) for p in lit]
            assert ks == list(range(len(lit))), (c, seed)
            assert lit != list(range(len(lit)))        # the pass index would leave gaps
    assert [bidir_mod.light_pass_index(7, p, 1.0) for p in range(6)] == list(range(6))


def test_render_draws_thinned_light_paths_from_the_sequence_prefix():
    """What the renderer hands the light stream: at c = 1/4 over 12 passes,
    the photon numbers of the passes with light subpaths are exactly the
    first (light passes x pixels) numbers of the light sequence."""
    photons = []

    def prepare(ctx, tracer):
        real = ctx.sampler.stream

        def spy(lanes, index):
            if np.ndim(index):                    # the light stream (per-lane photon numbers)
                photons.append(np.asarray(index).copy())
            return real(lanes, index)
        ctx.sampler.stream = spy

    s = RenderSettings(method="BIDIR", samples=12, seed=5, bidir_light_fraction=0.25,
                       threads=1, max_bounces=2)
    sc = scenes.scene_sparse()
    npix = sc.camera.width * sc.camera.height
    # one pass a job (a job of several passes hands all its lanes' numbers at once)
    render(sc, s, prepare=prepare, batch_pixels=npix)
    lit = sum(bidir_mod.light_pass(5, p, 0.25) for p in range(12))
    assert 0 < lit < 12 and len(photons) == 12
    # every pass makes the stream; the light passes' numbers are the prefix
    used = np.sort(np.concatenate([ph for p, ph in enumerate(photons)
                                   if bidir_mod.light_pass(5, p, 0.25)]))
    assert np.array_equal(used, np.arange(lit * npix))


@pytest.mark.parametrize("c", [0.25, 0.5])
def test_pilot_predicts_the_moment_at_c(c):
    """E_1[F^2 / (q + c (1 - q))] (the pilot, c = 1) = E_c[F^2] (measured at c),
    on the sparse scene, where the light strategies carry much of the floor
    (the prediction at c = 1/4 is 2.3 % above the c = 1 moment, the wrong
    variant's 0.9 % more; standard errors 0.05 % and, measured with light
    subpaths in a quarter of the passes, 0.1 %)."""
    k = bidir_mod.LIGHT_FRACTIONS.index(c)
    pred, meas = _predicted()[:, k], _measured(c)
    (mp, sp), (mm, sm) = mean_se(pred[:, None]), mean_se(meas[:, None])
    z = abs(mp - mm) / np.hypot(sp, sm)
    print(f"c = {c}: predicted {mp[0]:.4g} +- {sp[0]:.2g}, measured {mm[0]:.4g} +- {sm[0]:.2g}, "
          f"z {z[0]:.2f}")
    assert z[0] < 4


def test_moment_check_rejects_camera_share_without_dvcc():
    k = bidir_mod.LIGHT_FRACTIONS.index(0.25)
    pred, meas = _predicted(False)[:, k], _measured(0.25)
    (mp, sp), (mm, sm) = mean_se(pred[:, None]), mean_se(meas[:, None])
    z = abs(mp - mm) / np.hypot(sp, sm)
    print(f"no dvcc: predicted {mp[0]:.4g}, measured {mm[0]:.4g}, z {z[0]:.2f}")
    assert z[0] > 4


def _contributions(sc, c, dvcc=True, seed=5):
    """Every pilot-moment call of one batch traced at light fraction c with
    light subpaths (fixed uniforms): [(luminance of the rows, q)]."""
    ctx = RenderContext(sc, RenderSettings(method="BIDIR", max_bounces=4))
    tr = bidir_mod.BidirTracer(ctx)
    tr.dvcc_in_moments = dvcc
    calls = []
    orig = bidir_mod._Accum.moment

    def record(self, where, rows, q, splat=False):
        calls.append((rows @ LUMA, np.broadcast_to(np.asarray(q, float),
                                                               (len(rows),)).copy()))
        return orig(self, where, rows, q, splat)
    bidir_mod._Accum.moment = record
    try:
        tr.trace(np.arange(ctx.camera.num_pixels), np.random.default_rng(seed), None,
                 fraction=c, moments=True, light_paths=True)
    finally:
        bidir_mod._Accum.moment = orig
    return calls


@pytest.mark.parametrize("name", ["scene_sun_diffuse", "scene_glass", "scene_mirror",
                                  "scene_sparse"])
def test_each_contribution_scales_by_its_camera_share(name):
    """The same uniforms at c = 1 and c = 1/2: every contribution F_c equals
    F_1 / (q + c (1 - q)) with q its camera-only share at c = 1 (balance
    heuristic) -- the identity the pilot's prediction rests on, for every
    strategy and depth; with dVC's camera-only part left out it fails."""
    sc = getattr(scenes, name)()
    one, half = _contributions(sc, 1.0), _contributions(sc, 0.5)
    assert len(one) == len(half) and sum(len(f) for f, _ in one) > 100
    f1 = np.concatenate([f for f, _ in one])
    q1 = np.concatenate([q for _, q in one])
    fh = np.concatenate([f for f, _ in half])
    pred = f1 / (q1 + 0.5 * (1 - q1))
    assert np.allclose(fh, pred, rtol=1e-5, atol=1e-9 * np.abs(f1).max())
    wrong = _contributions(sc, 1.0, dvcc=False)
    qw = np.concatenate([q for _, q in wrong])
    bad = f1 / (qw + 0.5 * (1 - qw))
    print(f"{name}: max rel error {np.max(np.abs(fh - pred) / (np.abs(fh) + 1e-12)):.2g}, "
          f"without dVC's camera part {np.max(np.abs(fh - bad) / (np.abs(fh) + 1e-12)):.2g}")
    assert not np.allclose(fh, bad, rtol=1e-3, atol=1e-9 * np.abs(f1).max())
