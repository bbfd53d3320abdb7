"""Drives a render: passes of batches on a thread pool, progress and cancel.

A pass is one camera sample per pixel (and, in LIGHT mode, as many light
paths as pixels).  A pass is split into fixed batches; batch (pass, b) draws
its random numbers from ``SeedSequence(seed, spawn_key=(pass, b))`` and
results are accumulated in batch order, so a seed gives the same image at
any thread count (DESIGN.md sec. 7).
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .context import Cancelled, RenderContext
from .film import Film
from .path_tracer import trace_camera_paths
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


def _batch_rng(seed: int, pass_index: int, batch: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed) & 0xFFFFFFFF,
                                                        spawn_key=(pass_index, batch)))


def _run_batch(ctx, tracer, pass_index, batch, pixels):
    t0 = time.perf_counter()
    rng = _batch_rng(ctx.settings.seed, pass_index, batch)
    if tracer is None:
        radiance = trace_camera_paths(ctx, pixels, rng)
        out = (radiance, None)
    else:
        radiance = trace_camera_paths(ctx, pixels, rng, first_diffuse_ends=True)
        out = (radiance, tracer.trace(len(pixels), rng))
    return out, time.perf_counter() - t0


def render(scene: SceneData, settings: RenderSettings, cancel=None, progress=None,
           update=None, batch_pixels: int = BATCH_PIXELS, make_context=None,
           make_light_tracer=None) -> RenderResult:
    """``make_context`` (like RenderContext) and ``make_light_tracer`` (ctx ->
    tracer) build the estimators' state; tests pass deliberately wrong ones."""
    t_start = time.perf_counter()
    try:
        ctx = (make_context or RenderContext)(scene, settings, cancel)
        tracer = None
        if ctx.settings.method == "LIGHT":
            from .light_tracer import LightTracer
            tracer = (make_light_tracer or LightTracer)(ctx)
            ctx.check_cancel()
    except Cancelled:
        cam = scene.camera
        return RenderResult(image=np.zeros((cam.height, cam.width, 3), np.float32), passes=0,
                            cancelled=True, stats={"setup_seconds": time.perf_counter() - t_start})
    s = ctx.settings
    cam = ctx.camera
    film = Film(cam.width, cam.height)
    npix = cam.num_pixels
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
    t_render = time.perf_counter()

    def out_of_time():
        return s.time_limit > 0 and time.perf_counter() - t_render >= s.time_limit

    def stats_line():
        el = time.perf_counter() - t_render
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
                film.add_light(light.image, light.paths)
                tracer.record(light)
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
                    frac = max(frac, min(1.0, (time.perf_counter() - t_render) / s.time_limit))
                progress(frac, stats_line())
            if done % per_pass == 0 and not cancelled:
                passes += 1
                if update is not None:
                    update(film.image())
        if (cancelled or timed_out) and update is not None:
            update(film.image())

    wall = time.perf_counter() - t_render
    image = film.image()
    samples_done = float(film.camera_count.sum())
    stats = {
        "method": s.method,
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
    }
    warnings = list(ctx.warnings)
    if film.overflowed:
        warnings.append("Some pixels exceed the float32 range and were clipped to 3.4e38; "
                        "check the world strength and the environment image.")
    if tracer is not None:
        stats.update(tracer.summary())
        warnings += tracer.warnings()
    return RenderResult(image=image, passes=passes, cancelled=cancelled, stats=stats,
                        warnings=warnings)
