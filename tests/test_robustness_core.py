"""Robustness of the core (issue 5), without bpy: cancellation, memory of the
environment's sampling tables, bad environment texels, degenerate geometry, a
camera inside an object, and scene bounds far larger than the view.

Each case must end in a finite image and a clear warning (or error), never a
crash.  Timings are printed (``pytest -s``) for the record, never asserted:
the cancellation bounds count the work done after the flag was raised.
Lines starting with ``[robustness]`` are the measurements quoted in reports.
"""
from __future__ import annotations

import functools
import threading
import time
import tracemalloc

import numpy as np
import pytest

import scenes
from probes import STAGES, check_stage, count_work_after_flag, reset_counters, snapshot
from engine.core import accel as accel_mod
from engine.core import plane
from engine.core import renderer as renderer_mod
from engine.core.environment import Environment
from engine.core.renderer import render
from engine.core.scene_data import DIFFUSE, EnvironmentData
from engine.core.settings import RenderSettings
from stats import assert_clean, region_means, z_scores
from engine.core.light_tracer import LOW_SHARE_MIN_PATHS


def say(msg):
    print(f"[robustness] {msg}", flush=True)


def grid(n, half=4.0, z=0.0):
    """An n x n quad grid in the plane z (2 (n-1)^2 triangles), normals +Z."""
    x, y = np.meshgrid(np.linspace(-half, half, n), np.linspace(-half, half, n))
    V = np.stack([x.ravel(), y.ravel(), np.full(n * n, z)], 1).astype(np.float32)
    i = np.arange(n - 1)
    I, J = np.meshgrid(i, i)
    a = (I * n + J).ravel()
    F = np.concatenate([np.stack([a, a + 1, a + n + 1], 1),
                        np.stack([a, a + n + 1, a + n], 1)]).astype(np.int32)
    N = np.broadcast_to(np.float32([0, 0, 1]), (len(F), 3, 3)).copy()
    return V, F, N


def two_object_scene(width=64, height=48, env=None):
    """A ground quad and a red box on it, under a uniform (or given) sky."""
    cam = scenes.look_at((0, -4, 2.5), (0, 0, 0.3), fov_deg=40, width=width, height=height)
    mats = scenes.materials((DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.8, 0.3, 0.2)))
    parts = [(*scenes.quad(size=6.0), 0), (*scenes.box((-0.5, -0.5, 0), (0.5, 0.5, 1)), 1)]
    return scenes.assemble(parts, cam, env if env is not None else EnvironmentData(), mats)


# ---------------------------------------------------------------------------
# 1. cancellation: work done after the flag is raised, and its latency

class CancelProbe:
    """A cancel callback that starts returning True at the first poll of a
    named render stage (``probes.STAGES``) or after a number of complete
    passes, with counters of the work done before and after that moment."""

    def __init__(self, stage=None, flip_after_passes=None):
        self.stage = stage
        self.flip_after_passes = flip_after_passes
        self.polls = 0
        self.polls_after = 0
        self.passes = 0
        reset_counters(self)

    @property
    def flipped(self):
        return self.t_flip is not None

    def __call__(self):
        with self.lock:
            self.polls += 1
            if self.flipped:
                self.polls_after += 1
                return True
            if ((self.stage is not None and STAGES[self.stage](self)) or
                    (self.flip_after_passes is not None and self.passes >= self.flip_after_passes)):
                self.t_flip = time.perf_counter()
                self.at_flip = snapshot(self)
                return True
            return False

    def update(self, image):
        self.passes += 1

    def install(self, monkeypatch, renderer, accel):
        """Count batches and Embree queries of ``renderer``/``accel`` modules."""
        count_work_after_flag(monkeypatch, self, renderer, accel)


WHEN = {"setup": dict(stage="setup"),                    # inside RenderContext.__init__
        "first_bounce": dict(stage="first_bounce"),      # a batch of pass 0, after its first query
        "mid_first_pass": dict(stage="mid_first_pass"),  # one of the 3 batches of pass 0 done
        "later_pass": dict(flip_after_passes=3)}         # after three complete passes
PER_PASS = 3                                             # 3072 pixels in batches of 1024


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR", "VCM"])
@pytest.mark.parametrize("when", list(WHEN))
def test_cancel_stops_within_a_bounce(monkeypatch, method, when):
    scene = two_object_scene(64, 48)                  # 3072 pixels, 3 batches of 1024 per pass
    settings = RenderSettings(method=method, samples=10000, seed=3, threads=2)
    probe = CancelProbe(**WHEN[when])
    probe.install(monkeypatch, renderer_mod, accel_mod)
    out = render(scene, settings, cancel=probe, update=probe.update, batch_pixels=1024)
    t_return = time.perf_counter()
    assert probe.flipped and out.cancelled
    # Esc came where the case's name says (the counters at the flipping poll)
    if when == "later_pass":
        assert probe.at_flip["passes"] == 3 and probe.at_flip["batches_done"] >= 3 * PER_PASS
    else:
        check_stage(when, probe.at_flip, PER_PASS)
    assert_clean(out)
    assert out.image.shape == (48, 64, 3)
    workers = settings.worker_count()
    # After the flag: each running worker may finish the bounce it is in (one
    # Embree query started; a BIDIR bounce holds three after its poll: the
    # intersection, NEE or splat visibility, connection visibility), and at
    # most the 2 x workers batches in flight end.
    per_bounce = 3 if method in ("BIDIR", "VCM") else 1
    assert probe.queries_after <= per_bounce * workers, probe.queries_after
    assert probe.batches_after <= 2 * workers, probe.batches_after
    if when == "setup":
        assert probe.batches_started == 0           # nothing was traced at all
    if when == "later_pass":
        # the partial image is kept: its passes, and (BIDIR) the pilot's two
        # passes, left out of the image once a pass after them is complete
        dropped = out.stats.get("bidir_pilot_passes_dropped", 0)
        assert dropped in ((0, 2) if method == "BIDIR" else (0,))
        assert out.passes + dropped == 3 and out.image.mean() > 0.05
    else:
        assert out.passes == 0
    say(f"core cancel {method} {when}: latency {1e3 * (t_return - probe.t_flip):.1f} ms, "
        f"at the flag {probe.at_flip}, Embree queries started after the flag "
        f"{probe.queries_after}, batches ended after {probe.batches_after}, polls after "
        f"{probe.polls_after}, passes {out.passes}")


def test_cancel_stage_probe_tells_setup_from_first_bounce(monkeypatch):
    """The stage check is not vacuous: a cancel in RenderContext.__init__ (the
    old 'first batch' case, Esc at the first poll) fails the first-bounce and
    mid-first-pass checks."""
    probe = CancelProbe(stage="setup")
    probe.install(monkeypatch, renderer_mod, accel_mod)
    render(two_object_scene(64, 48), RenderSettings(samples=100, threads=2), cancel=probe,
           update=probe.update, batch_pixels=1024)
    check_stage("setup", probe.at_flip)
    for stage in ("first_bounce", "mid_first_pass"):
        with pytest.raises(AssertionError):
            check_stage(stage, probe.at_flip, PER_PASS)


def test_cancel_is_polled_before_the_embree_build(monkeypatch):
    from embreex import mesh_construction
    V, F, N = grid(201)                                             # 80k triangles
    cam = scenes.look_at((0, -6, 3), (0, 0, 0), width=32, height=24)
    scene = scenes.assemble([(V, F, N, 0)], cam)
    events = []
    real = mesh_construction.TriangleMesh

    def build(*a, **k):
        events.append("embree build")
        return real(*a, **k)
    monkeypatch.setattr(mesh_construction, "TriangleMesh", build)

    def esc():
        events.append("poll")
        return True
    out = render(scene, RenderSettings(method="LIGHT", samples=4), cancel=esc)
    assert out.cancelled and out.passes == 0
    assert_clean(out)
    assert events and events[0] == "poll", events


# ---------------------------------------------------------------------------
# 4. a 4k x 2k environment map: sampling tables in bounded memory

ENV_H, ENV_W = 2048, 4096
ENV_BOUND = 10.0            # peak traced memory over the float32 RGB image size


@pytest.fixture(scope="module")
def env_4k_peaks():
    """Peak traced memory (tracemalloc, numpy buffers included) while building
    the Environment and its LUMINANCE and PRODUCT samplers, in units of the
    float32 RGB image size (96 MiB).  The input image is not counted."""
    rng = np.random.default_rng(0)
    img = rng.random((ENV_H, ENV_W, 3), dtype=np.float32) * 2.0
    img[100:110, 200:220] = 5e4                                  # a sun
    size = img.nbytes
    region = plane.make_region("HULL", np.array([[-1.0, -1.0, 0.0], [1.0, 1.0, 1.0]]))
    out = {}
    tracemalloc.start()
    try:
        t0 = time.perf_counter()
        env = Environment(EnvironmentData(image=img))
        lum = env.sampler("LUMINANCE")
        t1 = time.perf_counter()
        out["luminance_peak"] = tracemalloc.get_traced_memory()[1] / size
        out["luminance_s"] = t1 - t0
        prod = env.sampler("PRODUCT", area=region.area)
        out["product_s"] = time.perf_counter() - t1
        cur, peak = tracemalloc.get_traced_memory()
        out["product_peak"] = peak / size
        out["retained"] = cur / size
    finally:
        tracemalloc.stop()
    # the tables work: a sample and its pdf agree, and the sun is found
    u = np.random.default_rng(1).random((20000, 3))
    for s in (lum, prod):
        w, pdf = s.sample(u)
        assert np.isfinite(pdf).all() and (pdf > 0).all()
        assert np.allclose(s.pdf(w), pdf, rtol=1e-6)
    out["image_mib"] = size / 2 ** 20
    say(f"4k x 2k environment ({out['image_mib']:.0f} MiB float32 RGB): Environment + "
        f"LUMINANCE peak {out['luminance_peak']:.2f}x in {out['luminance_s']:.2f} s; + PRODUCT "
        f"peak {out['product_peak']:.2f}x in {out['product_s']:.2f} s; retained "
        f"{out['retained']:.2f}x (tracemalloc, image size units)")
    return out


def test_env_4k_luminance_tables_bounded_memory(env_4k_peaks):
    assert env_4k_peaks["luminance_peak"] < ENV_BOUND, env_4k_peaks


def test_env_4k_product_tables_bounded_memory(env_4k_peaks):
    assert env_4k_peaks["product_peak"] < ENV_BOUND, env_4k_peaks


# ---------------------------------------------------------------------------
# 5. bad input

def _bad_texel_env():
    img = np.full((32, 64, 3), 0.5, np.float32)
    img[3, 5] = np.nan
    img[4, 6, 1] = np.inf
    img[5, 7, 2] = -np.inf
    img[20:22, 10:14] = -3.0
    return EnvironmentData(image=img)


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_nan_inf_negative_texels_warn_and_render_finite(method):
    out = render(two_object_scene(32, 24, env=_bad_texel_env()),
                 RenderSettings(method=method, samples=4, seed=1))
    assert_clean(out)
    assert out.image.min() >= 0 and out.image.mean() > 0.05
    text = " | ".join(out.warnings)
    assert "3 NaN/Inf texels" in text, out.warnings
    assert "8 negative texels" in text, out.warnings


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
@pytest.mark.parametrize("black", ["color", "image"])
def test_black_environment_warns_and_renders_black(method, black):
    env = (EnvironmentData(color=np.zeros(3)) if black == "color"
           else EnvironmentData(image=np.zeros((16, 32, 3), np.float32)))
    out = render(two_object_scene(32, 24, env=env), RenderSettings(method=method, samples=2))
    assert_clean(out)
    assert not out.image.any()
    assert any("environment is black" in w for w in out.warnings), out.warnings
    assert not any(w.startswith(NONE_REACHED) for w in out.warnings), out.warnings


def test_millions_of_degenerate_triangles(monkeypatch):
    """2M zero-area triangles (repeated and collinear vertices) next to a box."""
    n = 1_000_000
    Vd = np.stack([np.linspace(-1, 1, n + 2), np.zeros(n + 2), np.full(n + 2, 0.5)], 1)
    i = np.arange(n)
    F_rep = np.stack([i, i, i], 1)                                   # a point
    F_col = np.stack([i, i + 1, i + 2], 1)                           # collinear
    Fd = np.concatenate([F_rep, F_col]).astype(np.int32)
    Nd = np.broadcast_to(np.float32([0, 0, 1]), (len(Fd), 3, 3))
    cam = scenes.look_at((0, -4, 2.5), (0, 0, 0.3), fov_deg=40, width=32, height=24)
    mats = scenes.materials((DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.8, 0.3, 0.2)))
    parts = [(Vd.astype(np.float32), Fd, Nd, 0),
             (*scenes.box((-0.5, -0.5, 0), (0.5, 0.5, 1)), 1)]
    scene = scenes.assemble(parts, cam, EnvironmentData(), mats)
    t0 = time.perf_counter()
    out = render(scene, RenderSettings(method="LIGHT", samples=2, seed=1))
    took = time.perf_counter() - t0
    assert_clean(out)
    assert any("2000000 degenerate" in w for w in out.warnings), out.warnings
    # the box is there: its pixels are redder than the background (white sky)
    centre = out.image[10:14, 14:18].mean((0, 1))
    assert centre[0] > 1.5 * centre[2], centre
    say(f"2M degenerate + 12 good triangles, LIGHT 32x24 2 spp: {took:.2f} s "
        f"(setup {out.stats['setup_seconds']:.2f} s)")


def _camera_in_box(method, samples=2):
    mats = scenes.materials((DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.2, 0.8, 0.2)))
    cam = scenes.look_at((0, 0, 0.5), (0, 3, 0.5), fov_deg=60, width=32, height=24)
    parts = [(*scenes.box((-1, -1, -0.5), (1, 1, 1.5)), 0),          # the camera is in here
             (*scenes.box((-0.3, 2.7, 0.2), (0.3, 3.3, 0.8)), 1)]     # what it would look at
    return render(scenes.assemble(parts, cam, EnvironmentData(), mats),
                  RenderSettings(method=method, samples=samples, seed=2))


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_camera_inside_object_renders_finite(method):
    out = _camera_in_box(method)
    # a closed box: no light gets in, and nothing breaks
    assert_clean(out)
    assert out.image.max() == 0.0


def test_camera_inside_object_warns():
    out = _camera_in_box("PATH")
    assert any("inside" in w or "black" in w for w in out.warnings), out.warnings


def _huge_ground(half, method, samples, seed=1, width=32, height=24, domain="HULL",
                 box=True, prepare=None):
    """A ground quad of half-size ``half`` with a unit box on it (or none); the
    camera sees only a few units around the box, and only the ground and box."""
    V = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]],
                 np.float32)
    F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    N = np.broadcast_to(np.float32([0, 0, 1]), (2, 3, 3))
    cam = scenes.look_at((0, -4, 2.5), (0, 0, 0.3), fov_deg=40, width=width, height=height)
    mats = scenes.materials((DIFFUSE, (0.8, 0.8, 0.8)), (DIFFUSE, (0.8, 0.3, 0.2)))
    parts = [(V, F, N, 0)] + ([(*scenes.box((-0.5, -0.5, 0), (0.5, 0.5, 1)), 1)] if box else [])
    scene = scenes.assemble(parts, cam, EnvironmentData(), mats)
    return render(scene, RenderSettings(method=method, samples=samples, seed=seed,
                                        plane_domain=domain), prepare=prepare)


# K seeds of 32x24 at 4 spp: 3072 light paths per render, fewer than
# LOW_SHARE_MIN_PATHS, so the share-based warning alone would stay silent.
HUGE_K, HUGE_SPP, HUGE_GRID = 8, 4, (2, 2)
NONE_REACHED = "None of the"          # light_tracer.LightTracer.warnings


def _ground_runs(half, method, domain="HULL", box=True, prepare=None):
    """(results, region means (K, 4)) of HUGE_K seeds."""
    outs = [_huge_ground(half, method, HUGE_SPP, seed=100 + k, domain=domain, box=box,
                         prepare=prepare) for k in range(HUGE_K)]
    for o in outs:
        assert_clean(o)
    return outs, region_means(np.stack([o.image.astype(np.float64) for o in outs]), HUGE_GRID)


_path_on_huge_ground = functools.lru_cache(maxsize=None)(
    lambda half: _ground_runs(half, "PATH")[1])


def _albedo_scaled(factor):
    def prepare(ctx, tracer):            # this render's context only
        ctx.mat_color = ctx.mat_color * factor
    return prepare


def test_huge_ground_path_gives_the_known_answer():
    """No box: every pixel sees the unoccluded diffuse ground (albedo 0.8)
    under a uniform sky of radiance 1, so PATH must give 0.8 (DESIGN.md sec. 8);
    a PATH with the albedo 3% low must fail the same check."""
    _, path = _ground_runs(5e5, "PATH", box=False)
    z = z_scores(path, 0.8)
    _, low = _ground_runs(5e5, "PATH", box=False, prepare=_albedo_scaled(0.97))
    z_low = z_scores(low, 0.8)
    say(f"1e6-wide ground, no box, PATH region means {np.round(path.mean(0), 4)} vs 0.8: "
        f"max z {z.max():.2f}; albedo 3% low: z {np.round(z_low, 1)}")
    assert (z < 4).all(), z
    assert not (z_low < 4).all(), z_low


@pytest.mark.parametrize("domain", ["HULL", "BOXES"])
def test_huge_ground_light_is_black_and_says_so(domain):
    """LIGHT cannot render a 1e6-wide ground seen over a few units: no light path
    reaches the camera, the image is black where PATH is right.  The test
    asserts the disagreement and that the user is told (BIDIR will fix it)."""
    outs, light = _ground_runs(5e5, "LIGHT", domain=domain)
    path = _path_on_huge_ground(5e5)
    z = z_scores(light, path)
    say(f"1e6-wide ground, LIGHT {domain} 32x24 {HUGE_SPP} spp x {HUGE_K}: region means "
        f"{np.round(light.mean(0), 3)} vs PATH {np.round(path.mean(0), 3)} (min z "
        f"{z.min():.0f}); photons reaching the camera "
        f"{max(o.stats['photon_camera_share'] for o in outs):.1e}; warning {outs[0].warnings}")
    assert (z > 4).all(), z                           # wrong in every region ...
    for o in outs:
        assert o.stats["photon_hit_share"] > 0.9      # the ground catches nearly every path
        assert o.stats["light_paths"] < LOW_SHARE_MIN_PATHS
        assert any(w.startswith(NONE_REACHED) and "black" in w for w in o.warnings), o.warnings


def test_small_ground_light_agrees_with_path_and_does_not_warn():
    """The same check on a 10-wide ground: LIGHT agrees with PATH, no warning."""
    outs, light = _ground_runs(5.0, "LIGHT")
    path = _path_on_huge_ground(5.0)
    z = z_scores(light, path)
    say(f"10-wide ground, LIGHT vs PATH region means: max z {z.max():.2f}; photons reaching "
        f"the camera {np.mean([o.stats['photon_camera_share'] for o in outs]):.2e}")
    assert (z < 4).all(), z
    assert not any(w.startswith(NONE_REACHED) for o in outs for w in o.warnings)


def test_huge_bounds_keep_contact_shadows():
    """PATH on the ground next to the box: a 1e6-wide ground must give the same
    image in view as a 100-wide one (the extra ground is out of sight)."""
    def shadow_band(half):
        vals = [_huge_ground(half, "PATH", samples=16, seed=s).image[3:6, 9:23].mean()
                for s in range(4)]
        return np.mean(vals), np.std(vals, ddof=1) / np.sqrt(len(vals))
    a, sa = shadow_band(50.0)
    b, sb = shadow_band(5e5)
    say(f"ground by the box, PATH: 100-wide ground {a:.4f} +- {sa:.4f}, "
        f"1e6-wide {b:.4f} +- {sb:.4f}")
    assert abs(a - b) < 4 * np.hypot(sa, sb) + 1e-3, (a, sa, b, sb)


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_radiance_beyond_float32_range_stays_finite(method):
    """Finite but extreme texels (3e38, float32's top) times a strength of 100."""
    env = EnvironmentData(image=np.full((8, 16, 3), 3e38, np.float32), strength=100.0)
    with np.errstate(over="ignore"):
        out = render(two_object_scene(16, 12, env=env), RenderSettings(method=method, samples=1))
    assert_clean(out)
