"""Render passes on worker processes (engine/core/workers.py, DESIGN.md sec. 13).

Bit-exact checks (no statistics): a seed gives the same image on 1 or 2
worker processes and on the thread fallback; resource checks: shared memory
unlinked and no zombie processes after 20 renders and after a cancelled one;
the fallback to threads when workers cannot start, said once.
"""
import os
import sys

import numpy as np
import pytest

from engine.core import workers as W
from engine.core.renderer import render
from engine.core.settings import RenderSettings
from scenes import box, furnace_scene, look_at, materials, quad, assemble, scene_mirror
from engine.core.scene_data import DIFFUSE, MIRROR, EnvironmentData


def _scene(width=16, height=12):
    cam = look_at((3.0, -4.0, 2.5), (0, 0, 0.4), width=width, height=height)
    parts = [(*quad((0, 0, 0), 6.0), 0), (*box((-0.6, -0.6, 0.0), (0.6, 0.6, 1.0)), 1)]
    env = EnvironmentData(color=np.array([0.9, 0.8, 1.0]), strength=1.5)
    return assemble(parts, cam, env, materials((DIFFUSE, (0.7, 0.7, 0.7)),
                                               (MIRROR, (0.9, 0.8, 0.7))))


def _shm_blocks(since=0):
    """The blocks this process created (after the first ``since``) that still exist."""
    mine = set(W.CREATED[since:])
    try:
        return {n for n in os.listdir("/dev/shm") if n in mine}
    except FileNotFoundError:          # not Linux: nothing to inspect
        return set()


def _zombies():
    me, out = os.getpid(), []
    for d in os.listdir("/proc") if os.path.isdir("/proc") else []:
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] == "Z" and int(fields[1]) == me:
                out.append(int(d))
    return out


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR", "VCM"])
def test_same_image_for_any_worker_count_and_threads(method):
    sc = _scene()
    imgs = {}
    for workers, processes in ((1, True), (2, True), (2, False)):
        s = RenderSettings(method=method, samples=2, threads=workers, seed=7, max_bounces=4)
        r = render(sc, s, processes=processes)
        assert r.stats["worker_mode"] == ("processes" if processes else "threads")
        assert r.stats["workers"] == workers
        imgs[(workers, processes)] = r.image
    ref = imgs[(2, False)]
    assert ref.mean() > 0.05
    for k, img in imgs.items():
        assert np.array_equal(img, ref), f"{method}: {k} differs from the thread render"
    # and the check can fail: another seed gives another image
    other = render(sc, RenderSettings(method=method, samples=2, threads=2, seed=8,
                                      max_bounces=4), processes=True).image
    assert not np.array_equal(other, ref)


def test_workers_are_bpy_free_and_report_setup():
    sc = _scene()
    r = render(sc, RenderSettings(samples=1, threads=2), processes=True)
    assert r.stats["worker_mode"] == "processes"
    ws = r.stats["worker_setup"]
    assert len(ws) == 2 and len({w["pid"] for w in ws}) == 2
    assert all(w["bpy_loaded"] is False and w["bvh"] >= 0 and w["rss"] > 0 for w in ws)
    assert W._POOL is not None and W._POOL.info["bpy_loaded"] is False
    assert r.stats["rays"] > 0 and 0 < r.stats["embree_share"] < 1
    assert r.stats["worker_cpu_seconds"] > 0


@pytest.mark.skipif(sys.platform != "linux", reason="numpy advises huge pages on Linux only")
def test_workers_start_without_numpy_huge_pages_unless_the_user_asks(monkeypatch):
    # workers.py starts the workers with NUMPY_MADVISE_HUGEPAGE=0 (huge-page
    # faults on fresh memory cost up to 2.5x of a big scene's setup:
    # bench/bench_hugepage.py); a value in the user's environment is kept
    s = RenderSettings(samples=1, threads=1)
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    W.shutdown()
    render(_scene(), s, processes=True)
    assert W._POOL.info["numpy_hugepage"] is False
    assert "NUMPY_MADVISE_HUGEPAGE" not in os.environ       # the parent's is left as it was
    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    W.shutdown()
    render(_scene(), s, processes=True)
    assert W._POOL.info["numpy_hugepage"] is True
    assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "1"
    W.shutdown()


@pytest.mark.skipif(sys.platform != "linux", reason="a glibc setting")
def test_workers_keep_a_heap_top_pad_unless_the_user_sets_malloc(monkeypatch):
    # workers.py starts the workers with MALLOC_TOP_PAD_ (glibc then keeps
    # freed heap memory for the next batch instead of trimming it and
    # faulting it in again: bench/bench_malloc.py); a malloc setting in the
    # user's environment is kept, and the parent's environment is left alone
    s = RenderSettings(samples=1, threads=1)
    for k in [k for k in os.environ if k.startswith("MALLOC_") or k == "GLIBC_TUNABLES"]:
        monkeypatch.delenv(k)
    W.shutdown()
    render(_scene(), s, processes=True)
    assert W._POOL.info["malloc_top_pad"] == str(W.WORKER_TOP_PAD)
    assert "MALLOC_TOP_PAD_" not in os.environ
    monkeypatch.setenv("MALLOC_ARENA_MAX", "2")
    W.shutdown()
    render(_scene(), s, processes=True)
    assert W._POOL.info["malloc_top_pad"] is None
    W.shutdown()


def test_workers_persist_and_reload_geometry():
    s = RenderSettings(samples=1, threads=2)
    render(_scene(), s, processes=True)
    pids = [p.pid for p in W._POOL.procs]
    a = render(furnace_scene(width=16, height=12), s, processes=True)
    assert [p.pid for p in W._POOL.procs] == pids           # same processes, new geometry
    b = render(furnace_scene(width=16, height=12), s, processes=False)
    assert np.array_equal(a.image, b.image)


def test_no_leaks_after_20_renders_and_a_cancelled_one():
    W.shutdown()                        # start from no pool, so every block is counted
    before = len(W.CREATED)
    scenes = [_scene(), scene_mirror(width=16, height=12)]
    for i in range(20):
        r = render(scenes[i % 2], RenderSettings(method=("PATH", "LIGHT")[i % 2], samples=1,
                                                 threads=2, seed=i), processes=True)
        assert r.stats["worker_mode"] == "processes"
    assert _shm_blocks(before) == set(W._POOL.blocks_held())
    calls = [0]

    def cancel():
        calls[0] += 1
        return calls[0] > 2

    # (small image: 8 passes a job, pass_group)
    r = render(_scene(), RenderSettings(samples=400, threads=2), cancel=cancel, processes=True)
    assert r.cancelled and r.passes < 400
    assert _shm_blocks(before) == set(W._POOL.blocks_held())
    assert not _zombies()
    # the pool still works after the cancel
    s = RenderSettings(samples=1, threads=2, seed=3)
    assert np.array_equal(render(_scene(), s, processes=True).image,
                          render(_scene(), s, processes=False).image)
    procs = list(W._POOL.procs)
    W.shutdown()
    assert W._POOL is None
    assert all(p._closed for p in procs)
    assert len(W.CREATED) - before > 40 and _shm_blocks(before) == set()
    assert not _zombies()


def test_fallback_to_threads_when_workers_cannot_start(monkeypatch):
    sc = _scene()
    s = RenderSettings(samples=1, threads=2, seed=5)
    ref = render(sc, s, processes=False).image
    # a one-off pool with a missing interpreter
    r = render(sc, s, processes=True, executable="/nonexistent/python3")
    assert r.stats["worker_mode"] == "threads"
    assert any("could not start" in w for w in r.warnings)
    assert np.array_equal(r.image, ref)
    # the shared pool: the failure is remembered and said once
    W.shutdown()
    monkeypatch.setenv("PLANELIGHT_PYTHON", "/nonexistent/python3")
    W.forget_failure()
    try:
        r1 = render(sc, s, processes=True)
        r2 = render(sc, s, processes=True)
        assert r1.stats["worker_mode"] == r2.stats["worker_mode"] == "threads"
        assert sum("could not start" in w for w in r1.warnings) == 1
        assert not any("could not start" in w for w in r2.warnings)
        assert np.array_equal(r1.image, ref) and np.array_equal(r2.image, ref)
    finally:
        monkeypatch.delenv("PLANELIGHT_PYTHON")
        W.forget_failure()
    assert render(sc, s, processes=True).stats["worker_mode"] == "processes"


def test_leak_check_sees_a_block_left_behind():
    """The check above can fail: a block that is not unlinked is found."""
    before = len(W.CREATED)
    b = W._shm().SharedMemory(create=True, size=64)
    try:
        assert _shm_blocks(before) == {b.name.lstrip("/")}
    finally:
        b.close()
        b.unlink()
    assert _shm_blocks(before) == set()


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR", "VCM"])
def test_workers_receive_textures_uvs_and_suns(method):
    """Everything of a SceneData beyond the geometry reaches the workers: a
    textured, sun-lit scene gives the threads' image bit for bit, and a sun
    dropped in the hand-over (the scene without it) gives another image."""
    import dataclasses
    import test_texture
    from engine.core.lights import SunData
    sc = test_texture._scene()
    sc.suns = [SunData(direction=np.array([0.3, -0.4, 0.866]), color=np.ones(3), strength=3.0,
                       angle=np.radians(5.0))]
    s = RenderSettings(method=method, samples=2, threads=2, seed=4)
    a = render(sc, s, processes=True)
    assert a.stats["worker_mode"] == "processes"
    b = render(sc, s, processes=False)
    assert np.array_equal(a.image, b.image)
    no_sun = render(dataclasses.replace(sc, suns=[]), s, processes=False)
    assert not np.array_equal(a.image, no_sun.image)


def test_the_render_message_keeps_its_large_arrays_apart():
    """``scene_rest`` leaves the world's image and the textures' texels out
    of the pickled message (they go through one shared-memory block), takes
    them without copies, and ``attach_arrays`` puts each back in its place
    (two textures: their order counts)."""
    import pickle
    import test_texture
    from engine.core.texture import TextureData
    sc = test_texture._scene()
    t0 = sc.textures[0]
    t1 = TextureData(texels=np.full((2, 3, 4), 0.25, np.float32), name="second")
    sc.textures = [t0, t1]
    rest, arrays = W.scene_rest(sc)
    assert rest["environment"]["image"] is None
    assert all(t["texels"] is None for t in rest["textures"])
    assert arrays[0] is sc.environment.image and arrays[1] is t0.texels and arrays[2] is t1.texels
    assert rest["camera"]["projection"] is sc.camera.projection            # no deep copies
    back = W.attach_arrays(pickle.loads(pickle.dumps(rest)), [a.copy() for a in arrays])
    np.testing.assert_array_equal(back["environment"]["image"], sc.environment.image)
    assert [t["name"] for t in back["textures"]] == [t0.name, "second"]
    np.testing.assert_array_equal(back["textures"][0]["texels"], t0.texels)
    np.testing.assert_array_equal(back["textures"][1]["texels"], t1.texels)
    # no image: None again (not the empty placeholder)
    import dataclasses
    plain = dataclasses.replace(sc, environment=EnvironmentData(color=np.ones(3)), textures=[])
    rest, arrays = W.scene_rest(plain)
    assert len(arrays) == 1 and arrays[0].size == 0
    assert W.attach_arrays(rest, arrays)["environment"]["image"] is None


def _track_accels(monkeypatch):
    """The Accel instances built in this process (the parent's BVHs) from now
    on, as a list of weak references that a wrapped ``Accel.__init__`` appends
    to (appending is safe while another thread reads the list).  (Not
    ``gc.get_objects()``: called while the thread render's workers run, it can
    catch a tuple still being built from a generator and make CPython raise
    SystemError in that worker.)"""
    import weakref
    from engine.core.accel import Accel
    refs = []
    init = Accel.__init__

    def tracked(self, *args, **kwargs):
        init(self, *args, **kwargs)
        refs.append(weakref.ref(self))
    monkeypatch.setattr(Accel, "__init__", tracked)
    return refs


# Stats that differ between the two modes by nature (clock, mode, per-worker setup).
_MODE_STATS = {"wall_seconds", "setup_seconds", "samples_per_second", "rays_per_second",
               "embree_share", "worker_cpu_seconds", "worker_mode", "worker_setup",
               "worker_start_seconds", "worker_bvh_seconds", "worker_memory_mb",
               "worker_job_cpu_seconds", "worker_setup_cpu_seconds", "batch_seconds_max",
               "worker_tail_seconds", "worker_guessed_jobs"}


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR", "VCM"])
def test_parent_builds_no_bvh_on_processes(method, monkeypatch):
    """On processes the parent builds no Accel (no Embree scene, no second setup):
    the Accel instances alive in the parent are counted from the render's own
    progress callback, while the passes run.  The image, the statistics (the
    tracer's, from worker 0) and the warnings (the context's: a degenerate
    triangle here, also from worker 0) are the threads' exactly.  The count
    can fail: the thread render, which traces in the parent, shows its BVH."""
    cam = look_at((3.0, -4.0, 2.5), (0, 0, 0.4), width=16, height=12)
    parts = [(*quad((0, 0, 0), 6.0), 0), (*box((-0.6, -0.6, 0.0), (0.6, 0.6, 1.0)), 1),
             (*quad((2, 2, 0), 0.0), 0)]                     # two degenerate triangles
    env = EnvironmentData(color=np.array([0.9, 0.8, 1.0]), strength=1.5)
    sc = assemble(parts, cam, env, materials((DIFFUSE, (0.7, 0.7, 0.7)),
                                             (MIRROR, (0.9, 0.8, 0.7))))
    s = RenderSettings(method=method, samples=2, threads=2, seed=11, max_bounces=4)
    out = {}
    refs = _track_accels(monkeypatch)
    for processes in (True, False):
        before = len(refs)
        seen = []

        def progress(frac, line):
            if not seen:                # built since this render began, still alive
                seen.append(sum(r() is not None for r in refs[before:]))

        r = render(sc, s, processes=processes, progress=progress)
        assert r.stats["worker_mode"] == ("processes" if processes else "threads")
        out[processes] = (r, seen[0])
    (rp, built_p), (rt, built_t) = out[True], out[False]
    assert built_p == 0, "a processes render built an Accel in the parent"
    assert built_t >= 1                     # the check sees a parent BVH when there is one
    assert np.array_equal(rp.image, rt.image)
    assert any("degenerate" in w for w in rp.warnings)
    assert rp.warnings == rt.warnings
    sp = {k: v for k, v in rp.stats.items() if k not in _MODE_STATS}
    stt = {k: v for k, v in rt.stats.items() if k not in _MODE_STATS}
    assert sp == stt
    if method != "PATH":
        assert sp["light_paths"] == 2 * 16 * 12
    if method == "VCM":                 # the last pass's radius, from worker 0's records
        assert sp["vcm_radius_last"] < sp["vcm_radius0"]


def test_cancel_while_workers_set_up():
    """Esc before the first pass (the workers building the BVH or the render's
    context) returns a cancelled, empty result at once; nothing leaks, and the
    next render on processes works and is the threads' image."""
    before = len(W.CREATED)
    sc = _scene()
    s = RenderSettings(samples=4, threads=2, seed=2)
    W.shutdown()
    r = render(sc, s, cancel=lambda: True, processes=True)      # while the workers start
    assert r.cancelled and r.passes == 0
    assert W._POOL is None and _shm_blocks(before) == set()    # closed: rebuilt next time
    render(sc, s, processes=True)
    r = render(sc, s, cancel=lambda: True, processes=True)      # on a live pool
    assert r.cancelled and r.passes == 0
    assert _shm_blocks(before) == set(W._POOL.blocks_held())
    assert not _zombies()
    a = render(sc, s, processes=True)
    assert a.stats["worker_mode"] == "processes" and not a.cancelled
    assert np.array_equal(a.image, render(sc, s, processes=False).image)


def test_worker_setup_cpu_is_counted_once():
    """The workers' CPU in starting and building their BVH is in
    worker_cpu_seconds (the chart's CPU axis) of the render that paid it, and
    only of that one: the next render on the same geometry pays none, a new
    geometry pays its load again."""
    W.shutdown()
    s = RenderSettings(samples=1, threads=2, seed=1)
    first = render(_scene(), s, processes=True).stats
    again = render(_scene(), s, processes=True).stats
    other = render(furnace_scene(width=16, height=12), s, processes=True).stats
    assert first["worker_setup_cpu_seconds"] > 0
    assert first["worker_cpu_seconds"] >= first["worker_setup_cpu_seconds"] + \
        first["worker_job_cpu_seconds"]
    assert again["worker_setup_cpu_seconds"] == 0.0 and again["worker_cpu_seconds"] > 0
    assert 0 < other["worker_setup_cpu_seconds"] < first["worker_setup_cpu_seconds"]


# --- VCM: a worker job is a whole pass ------------------------------------------------
def test_vcm_whole_passes_equal_the_threads_batches():
    """VCM on processes runs a pass per job (its photons, then its camera
    batches in the renderer's split, here 3 batches a pass, the photons in
    2 chunks); the image and the per-strategy images (merges included) are
    the threads' bit for bit on 1 and 2 workers."""
    sc = _scene(48, 32)
    out = {}
    for workers, processes in ((1, True), (2, True), (2, False)):
        s = RenderSettings(method="VCM", samples=3, threads=workers, seed=9, max_bounces=4,
                           bidir_strategy_images=True)
        r = render(sc, s, processes=processes, batch_pixels=512)
        assert r.stats["worker_mode"] == ("processes" if processes else "threads")
        assert r.stats["batch_pixels"] == 512 and r.passes == 3 and not r.cancelled
        out[(workers, processes)] = r
    ref = out[(2, False)]
    assert sum(img.mean() for k, img in ref.strategies.items() if k[0] == "merge") > 0
    for k, r in out.items():
        assert np.array_equal(r.image, ref.image), k
        assert r.strategies.keys() == ref.strategies.keys()
        for name, img in ref.strategies.items():
            assert np.array_equal(r.strategies[name], img), (k, name)
        assert r.stats["light_paths"] == 3 * 48 * 32
        assert r.stats["vcm_radius_last"] == ref.stats["vcm_radius_last"]
    # the check can fail: another seed gives another image
    seed8 = render(sc, RenderSettings(method="VCM", samples=3, threads=2, seed=8, max_bounces=4),
                   processes=True, batch_pixels=512)
    assert not np.array_equal(seed8.image, ref.image)


def test_vcm_pass_runs_its_camera_batches_in_bounded_memory():
    """``VcmTracer.trace_pass`` traces a pass's camera subpaths in batches of
    the renderer's size (a whole pass at 1920x1080 never holds every camera
    vertex at once) and returns what the batches of ``trace`` give, summed:
    the camera radiance row for row, the pass's splats once.  Counted on this
    tracer instance's own ``_trace_camera`` (its class swapped for a counting
    subclass: the pass's shallow copies keep it)."""
    from engine.core.context import RenderContext
    from engine.core.renderer import make_tracer
    from engine.core.sampler import make_sampler
    from engine.core.vcm import light_chunk
    sc = _scene()
    s = RenderSettings(method="VCM", samples=1, seed=3, max_bounces=4)
    ctx = RenderContext(sc, s, None)
    ctx.sampler = make_sampler(s.sampler, s.seed)
    tracer = make_tracer(ctx)
    lanes = []

    class Counting(type(tracer)):
        def _trace_camera(self, pixels, rng, verts, acc):
            lanes.append(len(pixels))
            return super()._trace_camera(pixels, rng, verts, acc)

    tracer.__class__ = Counting
    whole = tracer.trace_pass(1, 50)
    assert lanes == [50, 50, 50, 42]            # 192 pixels in batches of 50
    npix = 16 * 12
    assert whole.paths == npix and whole.pass_index == 1
    rad = np.zeros((npix, 3))
    splats = np.zeros((npix, 3))
    for a in range(0, npix, 50):
        pix = np.arange(a, min(a + 50, npix))
        b = tracer.trace(pix, ctx.sampler.stream(pix, 1), None, 1, chunk=light_chunk(50))
        rad[pix] = b.radiance
        splats += b.image
    assert np.array_equal(whole.radiance, rad) and np.array_equal(whole.image, splats)
    assert whole.radiance.mean() > 0.05 and whole.image.sum() > 0


def test_vcm_cancel_on_processes():
    """Esc during a VCM render on processes (whole-pass jobs): a cancelled
    result with the passes summed so far, nothing leaked, and the pool then
    renders VCM as the threads do."""
    before = len(W.CREATED)
    sc = _scene()
    # the pool started for this scene first: otherwise (in some test orders)
    # the Esc below lands while the workers start, and the render returns
    # cancelled before any pass (test_cancel_while_workers_set_up)
    render(sc, RenderSettings(method="VCM", samples=1, threads=2, seed=1), processes=True)
    calls = [0]

    def cancel():
        calls[0] += 1
        return calls[0] > 3

    r = render(sc, RenderSettings(method="VCM", samples=200, threads=2, seed=1), cancel=cancel,
               processes=True)
    assert r.stats["worker_mode"] == "processes"
    assert r.cancelled and r.passes < 200
    assert _shm_blocks(before) <= set(W._POOL.blocks_held())     # the pool's own, if new
    assert not _zombies()
    s = RenderSettings(method="VCM", samples=2, threads=2, seed=4)
    assert np.array_equal(render(sc, s, processes=True).image,
                          render(sc, s, processes=False).image)


def test_the_last_jobs_go_to_idle_workers():
    """workers.pick_slot: while more jobs are left than workers, the first
    free slot; for the last ones only a worker with nothing in flight, so no
    job waits behind a running one while another worker idles.  The check
    fails with the first free slot always (the policy before)."""
    # worker 0 runs a job and has its second slot free; worker 1 has nothing
    free = [(0, 1), (1, 0), (1, 1)]
    inflight = [[(7, 0)], []]
    assert W.pick_slot(free, inflight, 5) == 0             # many left: first free slot
    assert W.pick_slot(free, inflight, 2) == 1             # the last two: worker 1's slot
    assert free[W.pick_slot(free, inflight, 1)][0] == 1
    busy = [[(7, 0)], [(8, 0)]]
    assert W.pick_slot([(0, 1), (1, 1)], busy, 2) is None  # held until a worker is idle
    assert W.pick_slot([(0, 1), (1, 1)], busy, 3) == 0


def test_a_render_reports_the_workers_idle_tail():
    s = RenderSettings(method="PATH", samples=8, threads=2, seed=1, max_bounces=2)
    r = render(_scene(), s, processes=True)
    tail = r.stats["worker_tail_seconds"]
    assert r.stats["worker_mode"] == "processes" and 0.0 <= tail <= 2 * r.stats["wall_seconds"]
    assert render(_scene(), s, processes=False).stats["worker_tail_seconds"] == 0.0
