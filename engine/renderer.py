"""Drives a render: passes of batches on a thread pool, progress and cancel.

A pass is one camera sample per pixel (and, in LIGHT mode, as many light
paths as pixels).  A pass is split into fixed batches; every uniform a batch
draws is a function of (seed, pixel or photon, sample, dimension) only
(``sampler``: camera lanes are pixels with sample index = pass, light paths
are photon number pass x pixels + pixel of one sequence), and results are
accumulated in batch order, so a seed gives the same image at any thread
count and batch size (DESIGN.md sec. 7 and 10).
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .context import Cancelled, RenderContext
from .film import Film
from .path_tracer import trace_camera_paths
from .sampler import make_sampler
from .scene_data import SceneData
from .settings import RenderSettings

BATCH_PIXELS = 1 << 14      # largest batch: bounds memory and the time to notice Esc
MIN_BATCHES = 8             # split small passes too, so small images use every core ...
MIN_BATCH_PIXELS = 1024     # ... but not into batches where numpy overhead dominates


@dataclass
class RenderResult:
    image: np.ndarray
    passes: int
    cancelled: bool
    stats: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    strategies: dict = field(default_factory=dict)    # BIDIR per-strategy images, if asked


def _run_batch(ctx, tracer, pass_index, batch, pixels):
    t0 = time.perf_counter()
    camera = ctx.sampler.stream(pixels, pass_index)
    if tracer is None:
        radiance = trace_camera_paths(ctx, pixels, camera)
        out = (radiance, None)
    elif ctx.settings.method == "BIDIR":
        # camera subpaths: the camera stream; light subpaths: photon number
        # pass x pixels + pixel of the one light sequence, as in LIGHT.
        photons = pass_index * ctx.camera.num_pixels + pixels
        light = ctx.sampler.stream(np.zeros(len(pixels), np.int64), photons)
        b = tracer.trace(pixels, camera, light)
        out = (b.radiance, b)
    elif ctx.settings.method == "VCM":
        # the light subpaths of the whole pass (and its photon grid) are
        # traced once by the tracer, from the same photon numbers as BIDIR's
        b = tracer.trace(pixels, camera, None, pass_index)
        out = (b.radiance, b)
    else:
        radiance = trace_camera_paths(ctx, pixels, camera, first_diffuse_ends=True)
        photons = pass_index * ctx.camera.num_pixels + pixels      # one sequence (lane 0)
        light = ctx.sampler.stream(np.zeros(len(pixels), np.int64), photons)
        out = (radiance, tracer.trace(len(pixels), light))
    return out, time.perf_counter() - t0


def render(scene: SceneData, settings: RenderSettings, cancel=None, progress=None,
           update=None, batch_pixels: int = BATCH_PIXELS, prepare=None,
           clock=time.perf_counter, accel=None, sampler=None, make_context=None,
           make_light_tracer=None) -> RenderResult:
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
    estimators' state; tests pass deliberately wrong ones."""
    t_start = clock()
    try:
        ctx = (make_context or RenderContext)(scene, settings, cancel, accel=accel)
        ctx.sampler = sampler if sampler is not None else make_sampler(ctx.settings.sampler,
                                                                       ctx.settings.seed)
        tracer = None
        if ctx.settings.method == "LIGHT":
            from .light_tracer import LightTracer
            tracer = (make_light_tracer or LightTracer)(ctx)
            ctx.check_cancel()
        elif ctx.settings.method == "BIDIR":
            from .bidir import BidirTracer
            tracer = BidirTracer(ctx)
            ctx.check_cancel()
        elif ctx.settings.method == "VCM":
            from .vcm import VcmTracer
            tracer = VcmTracer(ctx)
            ctx.check_cancel()
        if prepare is not None:
            prepare(ctx, tracer)
    except Cancelled:
        cam = scene.camera
        return RenderResult(image=np.zeros((cam.height, cam.width, 3), np.float32), passes=0,
                            cancelled=True, stats={"setup_seconds": clock() - t_start,
                                                   "nonfinite_pixels": 0, "nonfinite_samples": 0,
                                                   "nonfinite_splats": 0})
    s = ctx.settings
    cam = ctx.camera
    film = Film(cam.width, cam.height)
    npix = cam.num_pixels
    strategy_film = None
    if s.method in ("BIDIR", "VCM") and s.bidir_strategy_images:
        from .bidir import StrategyFilm
        strategy_film = StrategyFilm(npix)
    # The split depends on the image only, never on the thread count (determinism).
    size = min(batch_pixels, max(MIN_BATCH_PIXELS, -(-npix // MIN_BATCHES)))
    starts = list(range(0, npix, size))
    total_batches = s.samples * len(starts)
    done = 0
    passes = 0
    busy = 0.0
    cancelled = False
    timed_out = False
    workers = s.worker_count()
    t_render = clock()

    def out_of_time():
        return s.time_limit > 0 and clock() - t_render >= s.time_limit

    def stats_line():
        el = clock() - t_render
        line = f"Pass {done // len(starts)}/{s.samples} | {el:.1f} s"
        if s.time_limit > 0:
            line += f" of {s.time_limit:.0f} s"
        return line

    # Jobs (pass, batch) in order; up to 2 x workers run ahead, across pass
    # boundaries, so no worker idles while a pass finishes.  Results are
    # accumulated in job order (deterministic sums).
    per_pass = len(starts)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending = []
        nxt = 0                                   # next job to submit
        while nxt < total_batches or pending:
            while (nxt < total_batches and len(pending) < 2 * workers
                   and not (cancelled or timed_out)):
                pass_index, b = divmod(nxt, per_pass)
                pix = np.arange(starts[b], min(starts[b] + size, npix))
                pending.append((pix, pool.submit(_run_batch, ctx, tracer, pass_index, b, pix)))
                nxt += 1
            if not pending:
                break
            pix, fut = pending.pop(0)
            try:
                (radiance, light), dt = fut.result()
            except Cancelled:
                cancelled = True
                continue
            busy += dt
            film.add_camera(pix, radiance)
            if light is not None:
                film.add_light(light.image, light.paths, getattr(light, "nonfinite", 0))
                tracer.record(light)
            if strategy_film is not None:
                strategy_film.add(pix, light)
            done += 1
            if cancel is not None and not cancelled and cancel():
                cancelled = True
                ctx._cancel = lambda: True
            # The first pass always completes, so every pixel has a sample.
            if not cancelled and done >= per_pass and out_of_time():
                timed_out = True
            if progress is not None:
                frac = done / total_batches
                if s.time_limit > 0:
                    frac = max(frac, min(1.0, (clock() - t_render) / s.time_limit))
                progress(frac, stats_line())
            if done % per_pass == 0 and not cancelled:
                passes += 1
                if update is not None:
                    update(film.image())
        if (cancelled or timed_out) and update is not None:
            update(film.image())

    wall = clock() - t_render
    image = film.image()
    samples_done = float(film.camera_count.sum())
    stats = {
        "method": s.method,
        "sampler": getattr(ctx.sampler, "kind", type(ctx.sampler).__name__),
        "passes": passes,
        "samples_per_pixel": samples_done / npix,
        "wall_seconds": wall,
        "setup_seconds": t_render - t_start,
        "threads": workers,
        "samples_per_second": samples_done / wall if wall > 0 else 0.0,
        "rays": ctx.accel.rays,
        "rays_per_second": ctx.accel.rays / wall if wall > 0 else 0.0,
        "embree_share": ctx.accel.embree_seconds / busy if busy > 0 else 0.0,
        "nonfinite_pixels": film.nonfinite,
        "nonfinite_samples": film.nonfinite_samples,     # dropped camera samples
        "nonfinite_splats": film.nonfinite_splats,       # dropped light splats
        "textures": len(ctx.textures),
        "texture_bytes": int(sum(t.nbytes for t in getattr(scene, "textures", []) or [])),
    }
    warnings = list(ctx.warnings) + film.warnings()
    if film.overflowed:
        warnings.append("Some pixels exceed the float32 range and were clipped to 3.4e38; "
                        "check the world strength and the environment image.")
    if tracer is not None:
        stats.update(tracer.summary())
        warnings += tracer.warnings()
    strategies = strategy_film.images(cam.width, cam.height) if strategy_film is not None else {}
    return RenderResult(image=image, passes=passes, cancelled=cancelled, stats=stats,
                        warnings=warnings, strategies=strategies)
