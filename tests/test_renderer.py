"""Determinism, cancellation, time limit and degenerate input in the core."""
import time

import numpy as np
import pytest

import scenes
from engine.core.renderer import render
from engine.core.scene_data import EnvironmentData, SceneError
from engine.core.settings import RenderSettings
from stats import assert_clean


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
    # more workers than cores and than batches in flight at 2 threads: 1200
    # pixels are 5 batches a pass, so 3, 4 and 7 threads interleave them differently
    for threads in (3, 4, 7):
        r = render(sc, RenderSettings(threads=threads, **kw), batch_pixels=256)
        assert r.stats["threads"] == threads and r.passes == 3 and not r.cancelled
        assert np.array_equal(r.image, a), threads


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_cancel_leaves_a_valid_partial_image(method):
    sc = scenes.scene_sun_diffuse(width=64, height=48)
    done = []                      # Esc pressed after a few batches have finished

    r = render(sc, RenderSettings(method=method, samples=1000), cancel=lambda: len(done) >= 3,
               progress=lambda f, s: done.append(f), batch_pixels=512)
    # 3072 pixels in batches of 512: Esc comes inside the first of 1000 passes
    assert r.cancelled and r.passes == 0, (r.passes, len(done))
    assert_clean(r)
    assert r.image.max() > 0


class BatchClock:
    """A fake clock for ``render(clock=...)``: it reads ``t`` and advances by
    ``step`` seconds each time a batch is accumulated (the progress callback),
    so a time limit is reached after a known number of batches."""

    def __init__(self, step):
        self.t, self.step, self.batches = 0.0, step, 0

    def __call__(self):
        return self.t

    def progress(self, fraction, line):
        self.batches += 1
        self.t += self.step


# 32 x 24 = 768 pixels in batches of 256: 3 batches a pass
TL_PER_PASS = 3


def _time_limited(clock, time_limit, samples, threads=2, method="PATH"):
    sc = scenes.scene_sun_diffuse(width=32, height=24)
    return render(sc, RenderSettings(samples=samples, time_limit=time_limit, threads=threads,
                                     method=method),
                  progress=clock.progress, batch_pixels=256, clock=clock)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_time_limit_stops_the_render(threads):
    """1 fake second a batch and a 10.5 s limit: the limit is seen at the check
    after the 12th batch (the clock has counted 11 when it runs); then only
    the batches already sent finish: at most 3 per worker process (its two
    slots, and one more while an earlier job of another worker is awaited:
    workers.WorkerPool._loop), so 3 x threads - 1 others."""
    clock = BatchClock(step=1.0)
    r = _time_limited(clock, time_limit=10.5, samples=100000, threads=threads)
    assert not r.cancelled
    limit_batch = 12
    assert limit_batch <= clock.batches <= limit_batch + 3 * threads - 1, clock.batches
    assert r.passes == clock.batches // TL_PER_PASS, (r.passes, clock.batches)
    assert r.stats["wall_seconds"] == clock.batches * 1.0      # measured on the given clock


@pytest.mark.timeout(120)
@pytest.mark.parametrize("threads", [1, 2])
def test_time_limit_stops_a_vcm_render_on_processes(threads):
    """VCM's worker jobs are whole passes (3 batches each inside the worker):
    1 fake second a pass, the limit seen at the check after the 12th pass;
    then at most the passes already given to the workers finish (this fake
    clock is the parent's alone, so only the parent's flag stops the
    workers, and a worker may have taken its queued pass before it is
    raised: the next test checks the skipping itself).  The frozen clock
    renders every sample."""
    clock = BatchClock(step=1.0)
    r = _time_limited(clock, time_limit=10.5, samples=100000, threads=threads, method="VCM")
    assert r.stats["worker_mode"] == "processes" and not r.cancelled
    assert 12 <= clock.batches <= 12 + 2 * threads - 1, clock.batches
    assert r.passes == clock.batches                   # one progress call a pass
    assert r.stats["wall_seconds"] == clock.batches * 1.0
    assert r.stats["light_paths"] == r.passes * 32 * 24     # only whole passes counted
    assert_clean(r)
    frozen = BatchClock(step=0.0)
    assert _time_limited(frozen, time_limit=10.5, samples=5, threads=threads,
                         method="VCM").passes == 5


@pytest.mark.timeout(120)
def test_vcm_workers_skip_their_queued_passes_once_the_limit_is_over():
    """On the real clock the workers see the time limit themselves: a limit
    that is over before any job starts renders exactly the first pass (it
    always completes).  The control: with a clock the workers cannot see
    (the same clock wrapped), only the parent's flag stops them, and it
    comes too late for the second pass, which the other worker started at
    once (and a lone worker takes from its queue as soon as it has sent the
    first)."""
    sc = scenes.scene_sun_diffuse(width=32, height=24)
    s = RenderSettings(samples=1000, time_limit=1e-9, threads=2, method="VCM")
    r = render(sc, s, batch_pixels=256)
    assert r.stats["worker_mode"] == "processes" and not r.cancelled
    assert r.passes == 1 and r.stats["light_paths"] == 32 * 24
    assert_clean(r)
    late = render(sc, s, batch_pixels=256, clock=lambda: time.perf_counter())
    assert late.passes >= 2


@pytest.mark.timeout(120)
def test_time_limit_never_cuts_the_first_pass():
    clock = BatchClock(step=100.0)                 # the limit is over after one batch
    r = _time_limited(clock, time_limit=1.0, samples=100000)
    assert not r.cancelled and r.passes >= 1
    assert_clean(r)
    assert r.image.min() > 0                       # every pixel has a sample


@pytest.mark.timeout(120)
def test_time_limit_check_needs_the_clock_to_run():
    """The variant that must not stop early: a frozen clock never reaches the
    limit (all samples are rendered), and without a limit the clock is ignored."""
    frozen = BatchClock(step=0.0)
    assert _time_limited(frozen, time_limit=10.5, samples=12).passes == 12
    running = BatchClock(step=1.0)
    assert _time_limited(running, time_limit=0.0, samples=12).passes == 12


@pytest.mark.parametrize("method", ["PATH", "VCM"])
def test_progress_and_updates_are_reported(method):
    """An update after every job: on this small image a job is a group of
    whole passes (PATH: ``pass_group``, 8 here at 160 passes, which leave
    MIN_JOBS jobs), VCM's one pass each on processes."""
    from engine.core.renderer import pass_group
    sc = scenes.scene_flat()
    seen, images = [], []
    r = render(sc, RenderSettings(samples=160, method=method),
               progress=lambda f, s: seen.append((f, s)), update=images.append)
    assert r.stats["worker_mode"] == "processes"
    group = pass_group(24 * 18, method, passes=160)
    assert group == (8 if method == "PATH" else 1)
    assert len(images) == -(-160 // group) and images[-1].shape == (18, 24, 3)
    assert np.array_equal(images[-1], r.image)
    assert seen[-1][0] == pytest.approx(1.0) and "Pass 160/160" in seen[-1][1]
    assert [f for f, _ in seen] == sorted(f for f, _ in seen)
    assert r.stats["samples_per_pixel"] == 160
    assert r.stats["rays"] > 0 and 0 < r.stats["embree_share"] <= 1
    assert r.stats["worker_cpu_seconds"] >= r.stats["worker_job_cpu_seconds"] > 0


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
    assert_clean(r)
    assert r.image.max() > 0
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
        assert_clean(r)


@pytest.mark.parametrize("method,kw", [("PATH", {}), ("LIGHT", {}),
                                       ("BIDIR", dict(bidir_light_fraction=0.25)),
                                       ("BIDIR", dict(bidir_light_fraction=1.0,
                                                      bidir_strategy_images=True))])
@pytest.mark.parametrize("processes", [False, True])
def test_a_job_of_several_passes_renders_what_its_passes_would(method, kw, processes):
    """On a small image a job is a group of whole passes (``pass_group``) on
    one set of lanes, each lane drawing its own pass's numbers: the image
    (and BIDIR's strategy images) is the one of a pass per job, up to the
    order of the sums.  At c = 1/4 a group mixes passes with and without
    light subpaths.  Fails if a group's lanes draw one pass's numbers (the
    passes would repeat one sample) or its sums drop a pass."""
    sc = scenes.scene_caustic()
    npix = sc.camera.width * sc.camera.height
    s = RenderSettings(method=method, samples=11, seed=4, threads=2, **kw)
    one = render(sc, s, batch_pixels=npix, processes=processes)
    grouped = render(sc, s, processes=processes, min_jobs=1)     # groups of 8 at 11 passes
    assert one.stats["pass_group"] == 1 and grouped.stats["pass_group"] == 8
    assert grouped.passes == one.passes == 11
    assert grouped.stats["samples_per_pixel"] == 11
    np.testing.assert_allclose(grouped.image, one.image, rtol=1e-6, atol=1e-7)
    for k in one.strategies:
        np.testing.assert_allclose(grouped.strategies[k], one.strategies[k], rtol=1e-6,
                                   atol=1e-7)
    assert one.image.max() > 0
