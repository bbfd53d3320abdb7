"""Drives a render: passes of batches on worker processes (workers.py) or a
thread pool, progress and cancel.

A pass is one camera sample per pixel (and, in LIGHT mode, as many light
paths as pixels).  A pass is split into fixed batches; every uniform a batch
draws is a function of (seed, pixel or photon, sample, dimension) only
(``sampler``: camera lanes are pixels with sample index = pass, light paths
are photon number pass x pixels + pixel of one sequence), and results are
accumulated in batch order, so a seed gives the same image at any thread
count and batch size (DESIGN.md sec. 7 and 10).  A small image's pass is
one batch, and a job then runs several whole passes on one set of lanes
(``pass_group``), each lane drawing its own pass's numbers.  On worker processes a VCM
job is a whole pass (its photons, then its batches inside the worker, in
the same split), so it sums the same numbers as the threads' batches.
"""
from __future__ import annotations

import copy
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera
from .context import Cancelled, RenderContext
from .film import Film
from .path_tracer import trace_camera_paths
from .sampler import make_sampler
from .scene_data import SceneData
from .settings import RenderSettings

# Batch sizes, chosen by measurement at ONE and TWO workers (bench/bench_batch2w.py,
# issue 11).  Each worker's samples per job-CPU-second rise with the batch: the
# per-call numpy cost is paid per batch.  2026-12-16 (load 1.3-1.6, medians of 3-5):
# the default scene at 320x240, 16 spp, one batch a pass (76.8k) against three
# (25.6k, the rule before): PATH 1.10x at 1 worker and 1.25x at 2, LIGHT 1.04x and
# 1.11x, BIDIR 1.01x and 1.04x; 256x256 and 512x256 sweeps at 1 worker: PATH +12-16 %
# from 32k to 64k and +13 % from 64k to 128k, LIGHT +8-12 % to 64k and flat beyond,
# BIDIR +2-9 % to 64k and flat; 640x480: 64k against 32k +5 % (PATH), +13 % (LIGHT),
# +9 % (BIDIR) at 1 worker and -1 %, +9 %, +5 % at 2.  A 128k batch costs a BIDIR
# worker about 70 MB more than a 32k one (224 against 151 MB peak at 512x256).
BATCH_PIXELS = 1 << 17      # largest batch: the best rate; bounds memory and a batch's time
MIN_BATCHES = 1             # a pass in as few batches as BATCH_PIXELS allows, split evenly ...
MIN_BATCH_PIXELS = 1 << 13  # ... but not below 8k pixels, where per-call overhead costs >10 %
# Small images: whole passes per job up to BATCH_PIXELS lanes (pass_group), at
# most MAX_PASS_GROUP, so a tiny image still shows its progress (and meets a
# time limit) within a few passes.
MAX_PASS_GROUP = 8
# Bigger batches and groups mean fewer jobs: a short render keeps at least this
# many (more batches a pass, smaller groups), or its last job's tail leaves
# workers idle (the 999,698-triangle grid at 160x120, 8 spp, in two jobs of 6
# and 2 passes: 2 workers 1.27-1.28x one worker)
MIN_JOBS = 16
# BIDIR's pilot (bidir.PILOT_PASSES passes, one a job) is a barrier: at least this
# many batches a pass where a pilot runs (320x240: two of 38.4k, not one of 76.8k),
# so its three passes are six jobs and two workers finish them together
PILOT_BATCHES = 2


@dataclass
class RenderResult:
    image: np.ndarray
    passes: int
    cancelled: bool
    stats: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    strategies: dict = field(default_factory=dict)    # BIDIR per-strategy images, if asked


class _Jobs:
    """The render's jobs (pass, batch, first pixel, end pixel, c, moments,
    passes) in order, made on demand: a time-limited render asks for 10^6
    samples and a list of every job cost the parent seconds before the first
    pass.  ``fraction``: BIDIR's light fraction c (None: another method), a
    number, or a ``bidir.LightFractionPilot`` whose pilot passes run at c = 1
    with moments and whose later passes wait (``ready``) for its choice.
    ``group``: passes per job where a pass is one batch (``pass_group``):
    consecutive passes, the pilot's one by one."""

    def __init__(self, samples, per_pass, starts, size, npix, fraction=None, group=1):
        self.samples, self.per_pass, self.starts, self.size, self.npix = (
            samples, per_pass, starts, size, npix)
        self.fraction = fraction
        self.pilot = fraction if hasattr(fraction, "choice") else None
        self.group = group                  # > 1 only where a pass is one batch (pass_group)
        self.single = min(self.pilot.passes, samples) if self.pilot is not None else 0
        rest = samples - self.single
        self.total = (self.single + -(-rest // self.group)) if self.group > 1 \
            else samples * per_pass

    def __len__(self):
        return self.total

    def _first_pass(self, j):
        """(first pass, batch, passes) of job j."""
        if self.group == 1:
            p, b = divmod(j, self.per_pass)
            return p, b, 1
        if j < self.single:
            return j, 0, 1
        p = self.single + (j - self.single) * self.group
        return p, 0, min(self.group, self.samples - p)

    def ready(self, j) -> bool:
        """False while job j needs the pilot's choice and it is not made yet."""
        p = self.pilot
        return p is None or self._first_pass(j)[0] < p.passes or p.choice is not None

    def __getitem__(self, j):
        p = self.pilot
        return self._job(j, *((None, None) if p is None else (p.choice, p.multiplicity)))

    def guess(self, j):
        """Job j as it will be if the pilot's choice is its ``provisional``
        one (c, K, and the multiplicities of the pilot's jobs so far), for a
        worker that would otherwise wait for the choice; None if there is
        none yet or job j is the pilot's.  The pool runs a guessed job ahead
        and keeps its result only if it is the job itself
        (``workers.same_job``), so the image cannot depend on the guess."""
        p = self.pilot
        if (p is None or p.choice is not None or p.provisional is None
                or not 0 <= j < self.total or self._first_pass(j)[0] < p.passes):
            return None
        return self._job(j, p.provisional[0], p.provisional_multiplicity())

    def _job(self, j, choice, mult):
        if not 0 <= j < self.total:
            raise IndexError(j)
        pass_index, b, passes = self._first_pass(j)
        start, stop = self.starts[b], min(self.starts[b] + self.size, self.npix)
        p = self.pilot
        if p is None:
            c = 1.0 if self.fraction is None else float(self.fraction)
            return (pass_index, b, start, stop, c, False, passes, None)
        # The pilot's passes take the render's last sample indices, the passes
        # after it the first ones: the choice depends on samples no later pass
        # uses, and the passes at the chosen c keep Sobol's prefix.
        pilot = pass_index < p.passes
        sample = self.samples - p.passes + pass_index if pilot else pass_index - p.passes
        if pilot:
            return (sample, b, start, stop, 1.0, True, 1, None)
        if mult is not None:
            mult = mult[start:stop]
            mult = mult if (mult > 1).any() else None
        return (sample, b, start, stop, choice, False, passes, mult)


class _PassJobs:
    """VCM on worker processes: one job per pass, (pass, PASS_JOB, 0, pixels,
    batch size); the worker runs the pass's camera batches in the fixed split
    itself (``_run_job``)."""

    def __init__(self, passes, npix, size):
        self.passes, self.npix, self.size = passes, npix, size

    def __len__(self):
        return self.passes

    def __getitem__(self, j):
        if not 0 <= j < self.passes:
            raise IndexError(j)
        return (j, PASS_JOB, 0, self.npix, self.size)


PASS_JOB = -1        # the batch field of a whole-pass job


def pass_jobs(method) -> bool:
    """True if the method's worker jobs are whole passes (VCM: a pass's light
    subpaths and photon grid are shared by all its camera batches, so a
    worker traces them once and then runs the pass's batches itself)."""
    return method == "VCM"


def batch_size(npix: int, batch_pixels: int = BATCH_PIXELS, min_batches: int = MIN_BATCHES,
               passes: int | None = None, min_jobs: int = MIN_JOBS) -> int:
    """Pixels per batch: a function of the image size and the pass count only,
    never of the worker count (determinism).  The pass is split into the
    fewest batches of at most ``batch_pixels`` (at least ``min_batches``), of
    equal size but the last, so no batch is a small remainder that pays the
    per-call cost for few lanes; a render of few ``passes`` is split further,
    so that it still has ``min_jobs`` jobs to share among the workers (down to
    MIN_BATCH_PIXELS)."""
    nb = max(int(min_batches), 1, -(-npix // max(int(batch_pixels), 1)))
    if passes:
        nb = max(nb, -(-int(min_jobs) // max(int(passes), 1)))
    return min(batch_pixels, max(MIN_BATCH_PIXELS, -(-npix // nb)))


def pass_group(npix: int, method: str, batch_pixels: int = BATCH_PIXELS,
               min_batches: int = MIN_BATCHES, passes: int | None = None,
               min_jobs: int = MIN_JOBS) -> int:
    """Passes per job: 1 where a pass is several batches (``batch_size``);
    where it is one batch, as many whole passes as fit in ``batch_pixels``
    lanes, so a small image (a preview, the chart's 80x60) runs its loops on
    lanes as long as a large one's and pays the per-call numpy cost once
    for several passes (``bench/bench_pass_cost.py --group``), but no more
    than leave a render of ``passes`` ``min_jobs`` jobs.  A function of the image
    size, the method and the pass count only (determinism).  VCM: 1 (a pass's
    photons are its own)."""
    if pass_jobs(method) or batch_size(npix, batch_pixels, min_batches, passes,
                                       min_jobs) < npix:
        return 1
    g = min(MAX_PASS_GROUP, int(batch_pixels) // max(int(npix), 1))
    if passes:
        g = min(g, int(passes) // max(int(min_jobs), 1))
    return max(1, g)


def _cancelled_result(scene, setup_seconds):
    cam = scene.camera
    return RenderResult(image=np.zeros((cam.height, cam.width, 3), np.float32), passes=0,
                        cancelled=True, stats={"setup_seconds": setup_seconds,
                                               "nonfinite_pixels": 0, "nonfinite_samples": 0,
                                               "nonfinite_splats": 0})


def _run_job(ctx, tracer, job):
    """One worker job: a batch (pass, batch, start, stop), or a whole pass
    (pass, PASS_JOB, 0, pixels, batch size; VCM)."""
    pass_index, batch, start, stop = job[:4]
    if batch == PASS_JOB:
        t0 = time.perf_counter()
        b = tracer.trace_pass(pass_index, job[4])
        return (b.radiance, b), time.perf_counter() - t0
    return _run_batch(ctx, tracer, pass_index, batch, np.arange(start, stop), None, *job[4:])


def camera_lanes(pixels, sample, mult, samples):
    """BIDIR's camera lanes where pixels take K = ``mult`` camera samples per
    pass (the pilot's choice for the pixels behind a mirror or glass,
    ``bidir.CAMERA_MULTIPLICITIES``): the base lanes (``pixels`` at their
    sample indices ``sample``, each with the pixel's light subpath), then
    K - 1 more lanes per pixel, without light subpaths.  The j-th more lane
    (j = 1 .. K - 1) of sample i draws sample ``samples + i (K_max - 1) + j - 1``
    of the pixel's own sequence: past every pass's index, distinct for every
    (i, j), and the same whatever K is.  Every lane of such a pixel weights
    its camera-only strategies (s = 0, 1) by 1 / K; its connections and
    splats keep weight 1 (they are the base lane's alone), so the pixel's
    pass estimate stays unbiased.  Returns (lane pixels, lane sample
    indices, camera weights, base row of each more lane)."""
    from .bidir import CAMERA_MULTIPLICITIES
    mult = np.asarray(mult, np.int64)
    reps = mult - 1
    owner = np.repeat(np.arange(len(pixels)), reps)
    first = np.cumsum(reps) - reps                   # each pixel's first more lane
    j = np.arange(len(owner)) - np.repeat(first, reps)          # j - 1
    base = np.broadcast_to(np.asarray(sample, np.int64), pixels.shape)
    kmax = max(CAMERA_MULTIPLICITIES)
    more = samples + base.take(owner) * (kmax - 1) + j
    scale = 1.0 / mult
    return (np.concatenate([pixels, pixels.take(owner)]), np.concatenate([base, more]),
            np.concatenate([scale, scale.take(owner)]), owner)


def _fold_lanes(rows, owner, base):
    """The first ``base`` rows of a per-lane array with the more lanes' rows
    (``camera_lanes``) added onto their base rows."""
    out = rows[:base].copy()
    np.add.at(out, owner, rows[base:])
    return out


def _run_batch(ctx, tracer, pass_index, batch, pixels, chunk=None, fraction=1.0, moments=False,
               passes=1, mult=None):
    """``chunk``: VCM's light subpaths per chunk (vcm.light_chunk of the batch
    size: the same as ``trace_pass`` on the same split).  ``fraction``,
    ``moments``: BIDIR's light fraction and pilot flag (the job's fields).
    ``passes``: the job's passes from ``pass_index`` on (``pass_group``), on
    one set of lanes: every pass's pixels, each lane drawing its own pass's
    numbers, so each pass sums what it would alone; the camera radiance is
    returned summed over the passes per pixel (``_sum_passes``).
    ``mult``: BIDIR's camera samples per pass of each pixel (None: 1 each;
    ``camera_lanes``), folded back into one row per pixel and pass."""
    t0 = time.perf_counter()
    k = int(passes)
    m = len(pixels)                              # one pass's lanes
    if k > 1:
        pass_of = np.repeat(np.arange(pass_index, pass_index + k), m)
        pixels = np.tile(pixels, k)
    else:
        pass_of = pass_index
    base = len(pixels)
    owner = scale = None
    if mult is not None:
        lane_pix, lane_sample, scale, owner = camera_lanes(
            pixels, pass_of, np.tile(mult, k), ctx.settings.samples)
        camera = ctx.sampler.stream(lane_pix, lane_sample)
    else:
        lane_pix = pixels
        camera = ctx.sampler.stream(pixels, pass_of)
    if tracer is None or (ctx.settings.method == "BIDIR" and fraction == 0.0
                          and not tracer.keep_strategies):
        # PATH; or BIDIR at c = 0: no light subpaths, so its strategies are
        # PATH's two (s = 0 and s = 1), and the batch runs PATH's camera loop
        # (its MIS weights)
        radiance = trace_camera_paths(ctx, lane_pix, camera)
        if owner is not None:
            radiance = _fold_lanes(radiance * scale[:, None], owner, base)
        out = (radiance, None)
    elif ctx.settings.method == "BIDIR":
        # camera subpaths: the camera stream; light subpaths: photon number
        # k x pixels + pixel of the one light sequence, as in LIGHT, with k
        # the pass's number among the passes with light subpaths (the pass
        # index at c = 1).
        from .bidir import light_pass, light_pass_index
        seed = ctx.settings.seed
        npix = ctx.camera.num_pixels
        if k > 1:
            first = np.array([light_pass_index(seed, pass_index + i, fraction) for i in range(k)])
            photons = np.repeat(first, m) * npix + pixels
            light_paths = np.repeat([light_pass(seed, pass_index + i, fraction)
                                     for i in range(k)], m)
        else:
            photons = light_pass_index(seed, pass_index, fraction) * npix + pixels
            light_paths = light_pass(seed, pass_index, fraction)
        # the pilot's light subpaths: lane 1, a sequence of their own (its
        # photon numbers near the render's last samples would wrap in uint32
        # onto a later pass's)
        lane = np.ones if moments else np.zeros
        if owner is not None:            # the more camera lanes: no light subpaths
            none = np.zeros(len(owner), np.int64)
            photons = np.concatenate([np.broadcast_to(photons, pixels.shape), none])
            light_paths = np.concatenate([np.broadcast_to(light_paths, pixels.shape),
                                          none.astype(bool)])
        light = ctx.sampler.stream(lane(len(lane_pix), np.int64), photons)
        b = sparse_splats(tracer.trace(lane_pix, camera, light, fraction=fraction,
                                       moments=moments, light_paths=light_paths,
                                       camera_scale=scale, rows=True))
        if owner is not None:
            b.radiance = _fold_lanes(b.radiance, owner, base)
            if b.strategy_camera is not None:
                b.strategy_camera = _fold_lanes(b.strategy_camera, owner, base)
            b.paths = base               # light subpaths per pass: one per pixel
        out = (b.radiance, b)
    elif ctx.settings.method == "VCM":
        # the light subpaths of the whole pass (and its photon grid) are
        # traced once by the tracer, from the same photon numbers as BIDIR's
        b = tracer.trace(pixels, camera, None, pass_index, chunk=chunk)
        out = (b.radiance, b)
    else:
        radiance = trace_camera_paths(ctx, pixels, camera, first_diffuse_ends=True)
        photons = pass_of * ctx.camera.num_pixels + pixels         # one sequence (lane 0)
        light = ctx.sampler.stream(np.zeros(len(pixels), np.int64), photons)
        out = (radiance, sparse_splats(tracer.trace(len(pixels), light, rows=True)))
    if k > 1:
        out = _sum_passes(out, k)
    return out, time.perf_counter() - t0


def sparse_splats(b):
    """A LIGHT or BIDIR batch's splat image as rows: the pixels with a nonzero
    sum and their sums (``image_pix``, ``image_rows``; ``image`` None).  A
    batch's light subpaths splat into a few of the image's pixels, but the
    image is the whole frame: at 1280x720 it was 22 MB per job to copy out
    of the worker's slot and add, in the parent, which adds every job in
    turn.  The film adds the rows to the same pixels (the others would add
    0), so the image is the same, bit for bit.  Done in ``_run_batch``, so
    the thread fallback adds the same rows.  A tracer asked for rows
    (``rows=True``) bins small splat sets straight to rows, not to a
    frame-sized image (``light_tracer.splat_rows``); those pass as they are."""
    img = b.image
    if img is None:
        return b
    pix = np.flatnonzero(img.any(axis=1))
    b.image_pix, b.image_rows, b.image = pix, img.take(pix, axis=0), None
    return b


def _sum_passes(out, k):
    """A job of k passes: the camera radiance summed over the passes per
    pixel, (pixels, 4), its fourth column the pixel's dropped samples (each
    pass's non-finite samples are dropped first: ``Film.add_camera``'s rule),
    and BIDIR's per-strategy camera images summed likewise, so the parent
    adds one row per pixel."""
    radiance, b = out
    r = radiance.reshape(k, -1, radiance.shape[1])
    bad = ~np.isfinite(r).all(axis=2)
    if bad.any():
        r = np.where(bad[:, :, None], 0.0, r)
    summed = np.concatenate([r.sum(axis=0), bad.sum(axis=0)[:, None]], axis=1)
    if b is not None and getattr(b, "strategy_camera", None) is not None:
        sc = b.strategy_camera
        sc = sc.reshape((k, -1) + sc.shape[1:])
        b.strategy_camera = np.where(bad[:, :, None, None], 0.0, sc).sum(axis=0)
    if b is not None and hasattr(b, "radiance"):
        b.radiance = summed
    return summed, b


def make_tracer(ctx):
    """The method's tracer (None for PATH), built the same way in the parent and in a worker."""
    if ctx.settings.method == "LIGHT":
        from .light_tracer import LightTracer
        return LightTracer(ctx)
    if ctx.settings.method == "BIDIR":
        from .bidir import BidirTracer
        return BidirTracer(ctx)
    if ctx.settings.method == "VCM":
        from .vcm import VcmTracer
        return VcmTracer(ctx)
    return None


def _decode(encoded, arrays):
    """Rebuild a worker's batch result with this process's classes: ``encoded`` is
    (class name, small fields, [(field, index into arrays)]); arrays[0] is the
    camera radiance (workers.encode_result)."""
    radiance = arrays[0]
    if encoded is None:
        return radiance, None
    kind, small, named = encoded
    d = dict(small)
    for name, i in named:
        d[name] = arrays[i]
    return radiance, _batch_class(kind)(**d)


def _batch_class(kind):
    """This process's class of a batch result named ``kind`` (encode_result)."""
    if kind == "LightBatch":
        from .light_tracer import LightBatch
        return LightBatch
    if kind == "VcmPassBatch":
        from .vcm import VcmPassBatch
        return VcmPassBatch
    from .bidir import BidirBatch
    return BidirBatch


def record_remote(tracer, kind, small):
    """Feed one job's small fields to ``tracer.record``: on processes worker 0's
    tracer keeps the render's totals, fed in job order (the arrays stay out)."""
    from dataclasses import fields
    cls = _batch_class(kind)
    d = {f.name: None for f in fields(cls)}
    d.update(small)
    tracer.record(cls(**d))


def render(scene: SceneData, settings: RenderSettings, cancel=None, progress=None,
           update=None, batch_pixels: int = BATCH_PIXELS, prepare=None,
           clock=time.perf_counter, accel=None, sampler=None, make_context=None,
           make_light_tracer=None, processes=None, executable=None,
           min_batches: int = MIN_BATCHES, min_jobs: int = MIN_JOBS) -> RenderResult:
    """``prepare(ctx, tracer)``, if given, is called once the context (and in
    LIGHT mode the light tracer, else None) is built, before the first pass:
    tests instrument one render's own instances through it (a deliberately
    wrong estimator), never a shared module.  ``clock() -> seconds`` measures
    the time limit and the wall time (tests pass a fake clock so the time
    limit is checked without real time).  ``accel``: optional prebuilt
    ``Accel`` of ``scene`` (reused by the viewport).  ``sampler``: a
    ``sampler`` instance to use instead of the one ``settings.sampler`` and
    ``settings.seed`` name (tests and benchmarks).  ``make_context`` (like
    RenderContext) and ``make_light_tracer`` (ctx -> tracer) build the
    estimators' state; tests pass deliberately wrong ones.

    ``processes``: run the batches on worker processes (workers.py; True),
    on threads (False), or None: processes unless ``prepare``, ``accel``,
    ``sampler``, ``make_context`` or ``make_light_tracer`` is given (those are
    this process's own instances, which a worker cannot see) or the environment
    variable PLANELIGHT_WORKERS is ``threads``.  VCM's worker jobs are whole
    passes (``pass_jobs``: a worker traces the pass's light subpaths and
    photon grid once, then its camera batches in the same fixed split as the
    threads' batches, so the image is the threads' bit for bit); on threads
    the batches of a pass share its photons.  ``executable``: the Python to
    start workers with (tests: a missing one forces the thread fallback).
    On processes this process builds no RenderContext (no BVH, no tracer):
    only the camera, the film and the sampler's kind; worker 0 sends the
    context's warnings and keeps the tracer's statistics.  The context (and
    its BVH) is built here only on threads, the fallback included.

    ``batch_pixels`` and ``min_batches``: the largest batch, and the number of
    batches a pass is split into at least (down to MIN_BATCH_PIXELS); the
    split depends on the image and the settings only, so the image does not
    depend on the worker count (benchmarks pass ``min_batches=1`` to fix the batch size).
    ``min_jobs``: a render of few passes is split into at least this many jobs
    (more batches a pass, smaller pass groups); 1 leaves the split to the
    image alone."""
    t_start = clock()
    s = settings.validated()
    workers = s.worker_count()
    warnings = []
    if processes is None:
        processes = (prepare is None and accel is None and sampler is None
                     and make_context is None and make_light_tracer is None
                     and os.environ.get("PLANELIGHT_WORKERS", "").lower() != "threads")
    ctx = tracer = pool = None
    try:
        if processes:
            # The workers build the BVH, the world's tables and the tracers; this
            # process keeps only what assembling their results needs (camera,
            # film, sampler kind): no second BVH, no second setup.
            cam = Camera(scene.camera)
            kind = make_sampler(s.sampler, s.seed).kind
            from . import workers as W
            try:
                pool = W.get_pool(scene, workers, executable=executable, cancel=cancel)
            except Cancelled:
                raise
            except Exception as err:       # WorkerStartError, or anything unforeseen: threads
                if W.note_fallback(executable):
                    warnings.append(f"Render worker processes could not start ({err}); "
                                    f"rendering on {workers} threads instead (slower).")
        if pool is None:
            ctx = (make_context or RenderContext)(scene, settings, cancel, accel=accel)
            ctx.sampler = sampler if sampler is not None else make_sampler(ctx.settings.sampler,
                                                                           ctx.settings.seed)
            if make_light_tracer is not None and ctx.settings.method == "LIGHT":
                tracer = make_light_tracer(ctx)
            else:
                tracer = make_tracer(ctx)
            ctx.check_cancel()
            if prepare is not None:
                prepare(ctx, tracer)
            s, cam, kind = ctx.settings, ctx.camera, getattr(ctx.sampler, "kind",
                                                              type(ctx.sampler).__name__)
    except Cancelled:
        return _cancelled_result(scene, clock() - t_start)
    film = Film(cam.width, cam.height)
    npix = cam.num_pixels
    strategy_film = None
    if s.method in ("BIDIR", "VCM") and s.bidir_strategy_images:
        from .bidir import StrategyFilm
        strategy_film = StrategyFilm(npix)
    use_pilot = False
    if s.method == "BIDIR":
        from .bidir import PILOT_MIN_SAMPLES, PILOT_PASSES, LightFractionPilot, light_only_light
        fixed_c = s.bidir_light_fraction >= 0
        fixed_k = int(s.bidir_camera_samples)           # 0: automatic
        use_pilot = (s.samples >= PILOT_MIN_SAMPLES and not light_only_light(scene)
                     and (not fixed_c or fixed_k > 1))
    # The split depends on the image and the settings only, never on the worker
    # count (determinism).  The pilot's passes end in a barrier (the later
    # passes wait for its choice): two batches a pass at least, so that two
    # workers share its last pass rather than one waiting for the other.
    mb = max(min_batches, PILOT_BATCHES) if use_pilot else min_batches
    size = batch_size(npix, batch_pixels, mb, s.samples, min_jobs)
    starts = list(range(0, npix, size))
    # VCM on processes: a job is a whole pass (its batches run inside the worker)
    whole_passes = pool is not None and pass_jobs(s.method)
    per_pass = 1 if whole_passes else len(starts)        # jobs per pass
    # small images: several whole passes per job (a pass is then one batch)
    group = pass_group(npix, s.method, batch_pixels, mb, s.samples, min_jobs)
    # BIDIR's light fraction: fixed, or chosen by a pilot (bidir.LightFractionPilot)
    fraction = pilot = None
    if s.method == "BIDIR":
        if use_pilot:
            # the pilot chooses c, or K, or both (a fixed K > 1 needs it to
            # find the pixels behind mirrors and glass)
            fraction = pilot = LightFractionPilot(
                npix, PILOT_PASSES, group, cam.width,
                fraction=s.bidir_light_fraction if fixed_c else None,
                multiplicity=fixed_k or None)
        elif fixed_c:
            fraction = s.bidir_light_fraction
        else:
            # too few passes to choose, or light that only light subpaths can
            # carry (a delta sun seen through a mirror or glass): one light
            # subpath per pixel in every pass
            fraction = 1.0
    st = {"done": 0, "pass_end": 0, "passes": 0, "busy": 0.0, "cancelled": False, "timed_out": False,
          "rays": 0, "embree": 0.0, "cpu": 0.0, "job_cpu": 0.0, "setup_cpu": 0.0, "dt_max": 0.0,
          "t_render": clock()}

    def out_of_time():
        return s.time_limit > 0 and clock() - st["t_render"] >= s.time_limit

    def stats_line():
        el = clock() - st["t_render"]
        line = (f"Pass {st['pass_end']}/{s.samples} | {el:.1f} s | {workers} "
                f"{'workers' if pool is not None else 'threads'}")
        if s.time_limit > 0:
            line += f" of {s.time_limit:.0f} s"
        return line

    def stop_requested():
        return st["cancelled"] or st["timed_out"]

    def consume(pix, radiance, light, dt, passes=1):
        """Accumulate one job's result (called in job order), a batch of one
        pass or ``passes`` whole passes; True: stop submitting."""
        st["busy"] += dt
        st["dt_max"] = max(st["dt_max"], dt)
        film.add_camera(pix, radiance, passes)
        if light is not None:
            if getattr(light, "image", None) is None:          # rows (sparse_splats)
                film.add_light(light.image_rows, light.paths, light.nonfinite, light.image_pix)
            else:
                film.add_light(light.image, light.paths, getattr(light, "nonfinite", 0))
            if tracer is not None:      # on processes, worker 0 keeps the tracer's totals
                tracer.record(light)
        if strategy_film is not None:
            strategy_film.add(pix, light, passes)
        in_pilot = pilot is not None and st["pass_end"] < pilot.passes   # (one pass a job)
        if in_pilot:
            pilot.add(pix, light)
        st["done"] += 1
        done = st["done"]
        if done % per_pass == 0:
            st["pass_end"] += passes
            if in_pilot:
                pilot.end_pass()
        if cancel is not None and not st["cancelled"] and cancel():
            st["cancelled"] = True
            if ctx is not None:
                ctx._cancel = lambda: True
        # The first pass always completes, so every pixel has a sample.
        if not st["cancelled"] and done >= per_pass and out_of_time():
            st["timed_out"] = True
        if progress is not None:
            frac = st["pass_end"] / s.samples if per_pass == 1 else done / len(jobs)
            if s.time_limit > 0:
                frac = max(frac, min(1.0, (clock() - st["t_render"]) / s.time_limit))
            progress(frac, stats_line())
        if done % per_pass == 0 and not st["cancelled"]:
            st["passes"] += passes
            if update is not None:
                update(film.image())
        if in_pilot and pilot.choice is not None:
            # The passes after the pilot start a film of their own: the choice
            # depends on the pilot's samples, so its passes are kept only as
            # the image while no later pass is complete (at c = 0 they would
            # also carry their variance, many times PATH's there).
            st["pilot_films"] = (copy.deepcopy(film), copy.deepcopy(strategy_film))
            st["pilot_passes"] = st["passes"]
            film.__init__(cam.width, cam.height)
            if strategy_film is not None:
                strategy_film.__init__(npix)
        return stop_requested()

    def shown_film():
        """The film of the image: the passes after the pilot, or while none of
        them is complete, the pilot's (``update`` and the result)."""
        if "pilot_films" in st and (film.camera_count == 0).any():
            return st["pilot_films"]
        return film, strategy_film

    if pool is not None:
        from .workers import packed_size
        if whole_passes:        # the pass's camera radiance of every pixel, and its splats
            jobs = _PassJobs(s.samples, npix, size)
            slot = packed_size([np.zeros((npix, 3)), np.zeros((npix, 3))])
        else:
            jobs = _Jobs(s.samples, per_pass, starts, size, npix, fraction, group)
            slot = packed_size([np.zeros((size, 4 if group > 1 else 3)), np.zeros((npix, 3))])

        def consume_remote(job, arrays, encoded, dt, wstats):
            st["rays"] += wstats["rays"]
            st["embree"] += wstats["embree"]
            st["cpu"] += wstats["cpu"]
            st["job_cpu"] += wstats["cpu"]
            radiance, light = _decode(encoded, arrays)
            return consume(np.arange(job[2], job[3]), radiance, light, dt,
                           job[6] if len(job) > 6 else 1)

        def on_cancel():
            st["cancelled"] = True

        def polled_cancel():
            return cancel is not None and cancel()

        try:
            if pool.run(scene, s, kind, jobs, slot, consume_remote,
                        polled_cancel, on_cancel,
                        on_ready=lambda: st.__setitem__("t_render", clock()),
                        skip_queued=whole_passes,
                        # the workers see the limit on the real clock only
                        time_limit=s.time_limit if clock is time.perf_counter else 0.0):
                st["cancelled"] = True
        except Cancelled:               # Esc while the workers set the render up
            return _cancelled_result(scene, clock() - t_start)
        finally:
            st["setup_cpu"] = pool.claim_setup_cpu()
            st["cpu"] = pool.last_cpu + st["setup_cpu"]
            if pool is not W._POOL:
                pool.close()
        if stop_requested() and update is not None:
            update(shown_film()[0].image())
    else:
        # Jobs (pass, batch) in order; up to 2 x workers run ahead, across pass
        # boundaries, so no worker idles while a pass finishes.  Results are
        # accumulated in job order (deterministic sums).
        r0, e0, c0 = ctx.accel.rays, ctx.accel.embree_seconds, time.process_time()
        chunk = None
        if s.method == "VCM":       # the light chunks of trace_pass on processes
            from .vcm import light_chunk
            chunk = light_chunk(size)
        jobs = _Jobs(s.samples, per_pass, starts, size, npix, fraction, group)
        total = len(jobs)
        with ThreadPoolExecutor(max_workers=workers) as tp:
            pending = []
            nxt = 0                                   # next job to submit
            while nxt < total or pending:
                while (nxt < total and len(pending) < 2 * workers and not stop_requested()
                       and jobs.ready(nxt)):
                    job = jobs[nxt]
                    pix = np.arange(job[2], job[3])
                    pending.append((pix, job[6], tp.submit(_run_batch, ctx, tracer, job[0], job[1],
                                                           pix, chunk, *job[4:])))
                    nxt += 1
                if not pending:
                    break
                pix, passes, fut = pending.pop(0)
                try:
                    (radiance, light), dt = fut.result()
                except Cancelled:
                    st["cancelled"] = True
                    continue
                consume(pix, radiance, light, dt, passes)
            if stop_requested() and update is not None:
                update(shown_film()[0].image())
        st["rays"] = ctx.accel.rays - r0
        st["embree"] = ctx.accel.embree_seconds - e0
        st["cpu"] = time.process_time() - c0

    wall = clock() - st["t_render"]
    pilot_passes_dropped = 0
    if "pilot_films" in st:
        if shown_film() is st["pilot_films"]:           # no whole pass after the pilot
            film, strategy_film = st["pilot_films"]
        else:
            pilot_passes_dropped = st["pilot_passes"]
            st["passes"] -= pilot_passes_dropped
    bidir_stats = {}
    if fraction is not None:
        # BIDIR: light subpaths per pixel and pass after the pilot (None: the
        # render ended inside the pilot), and the pilot's estimates
        k = (pilot.report.get("camera_multiplicity", 1) if pilot is not None
             and pilot.choice is not None else 1)
        bidir_stats = {"bidir_light_fraction": pilot.choice if pilot is not None
                       else float(fraction),
                       # camera samples per pass of the pixels behind mirrors and glass
                       "bidir_camera_samples": k,
                       "bidir_pilot": pilot.report if pilot is not None else None,
                       "bidir_pilot_passes_dropped": pilot_passes_dropped}
    image = film.image()
    samples_done = float(film.camera_count.sum())
    busy = st["busy"]
    stats = {
        "method": s.method,
        "sampler": kind,
        "passes": st["passes"],
        "samples_per_pixel": samples_done / npix,
        "wall_seconds": wall,
        "setup_seconds": st["t_render"] - t_start,
        "threads": workers,
        "workers": workers,
        "worker_mode": "processes" if pool is not None else "threads",
        # processes: every worker's CPU in this render, with the start and the
        # geometry load (BVH) when this render paid them (worker_setup_cpu_seconds)
        "worker_cpu_seconds": st["cpu"],
        "worker_setup_cpu_seconds": st["setup_cpu"],
        # processes: the workers' CPU inside the jobs (without each render's setup)
        "worker_job_cpu_seconds": st["job_cpu"] if pool is not None else st["cpu"],
        # processes: the workers' idle seconds at the end (each one's wait from
        # its last result to the last one, summed; workers.pick_slot)
        "worker_tail_seconds": pool.last_tail if pool is not None else 0.0,
        # processes, BIDIR: the jobs run ahead of the pilot's choice on its
        # provisional one (workers.WorkerPool._loop), kept and dropped
        "worker_guessed_jobs": list(pool.last_guessed) if pool is not None else [0, 0],
        "batch_pixels": size,
        "pass_group": group,                  # whole passes per job (small images)
        "batch_seconds_max": st["dt_max"],    # the longest batch (wall, in its worker)
        "samples_per_second": samples_done / wall if wall > 0 else 0.0,
        "rays": st["rays"],
        "rays_per_second": st["rays"] / wall if wall > 0 else 0.0,
        "embree_share": st["embree"] / busy if busy > 0 else 0.0,
        "nonfinite_pixels": film.nonfinite,
        "nonfinite_samples": film.nonfinite_samples,     # dropped camera samples
        "nonfinite_splats": film.nonfinite_splats,       # dropped light splats
        "textures": len(ctx.textures) if ctx is not None else len(getattr(scene, "textures", [])
                                                                   or []),
        "texture_bytes": int(sum(t.nbytes for t in getattr(scene, "textures", []) or [])),
    }
    stats.update(bidir_stats)
    if pool is not None and pool.setup:
        ws = [dict(x) for x in pool.setup]
        stats["worker_setup"] = ws
        stats["worker_start_seconds"] = max(w["start"] for w in ws)
        stats["worker_bvh_seconds"] = max(w["bvh"] for w in ws)
        stats["worker_memory_mb"] = max(w["rss"] for w in ws) / 2**20
    report = pool.last_report if pool is not None else {}
    ctx_warnings = ctx.warnings if ctx is not None else report.get("context_warnings", [])
    warnings = list(ctx_warnings) + warnings + film.warnings()      # processes: worker 0's
    if film.overflowed:
        warnings.append("Some pixels exceed the float32 range and were clipped to 3.4e38; "
                        "check the world strength and the environment image.")
    if tracer is not None:
        stats.update(tracer.summary())
        warnings += tracer.warnings()
    elif report.get("tracer_summary") is not None:     # worker 0's tracer, fed every record
        stats.update(report["tracer_summary"])
        warnings += report["tracer_warnings"]
    strategies = strategy_film.images(cam.width, cam.height) if strategy_film is not None else {}
    return RenderResult(image=image, passes=st["passes"], cancelled=st["cancelled"], stats=stats,
                        warnings=warnings, strategies=strategies)
