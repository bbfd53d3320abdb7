"""Instruments shared by the core and the bpy tests: counters for cancellation
tests, and NaN/Inf injected into one render's own instances.

A cancellation case is named after the stage of the render at which Esc is
pressed; ``STAGES`` defines each stage as a condition on these counters, the
probe flips at the first poll where it holds, and ``snapshot`` records the
counters at that poll so the test can assert that the render had really got
there (setup done, a batch running, an Embree query made, a batch finished).
"""
import copy
import threading

import numpy as np

_local = threading.local()          # set while the current thread runs a batch


def in_batch():
    """True when called from inside ``renderer._run_batch`` (a worker thread)."""
    return getattr(_local, "batch", False)


def reset_counters(probe):
    """The counters ``count_work_after_flag`` maintains on ``probe``."""
    probe.lock = threading.Lock()
    probe.t_flip = None
    probe.at_flip = None            # snapshot() at the poll that flipped
    probe.batches_started = 0
    probe.batches_done = 0          # batches that returned (not cancelled)
    probe.batches_after = 0         # batches that finished after the flip
    probe.queries = 0               # all Embree intersect calls (setup included)
    probe.batch_queries = 0         # intersect calls made inside batches
    probe.queries_after = 0         # intersect calls started after the flip


def snapshot(probe):
    return dict(in_batch=in_batch(), batches_started=probe.batches_started,
                batches_done=probe.batches_done, batch_queries=probe.batch_queries,
                queries=probe.queries, passes=probe.passes)


# Stage -> the condition (on the counters, at a poll of the core) that flips.
STAGES = {
    # the first poll of the core: inside RenderContext.__init__, before any batch
    "setup": lambda p: True,
    # a worker's poll after its batch's first Embree query (the first bounce of
    # pass 0 has been traced; the next bounce would start here)
    "first_bounce": lambda p: in_batch() and p.batch_queries >= 1,
    # the first poll after one batch of pass 0 has finished
    "mid_first_pass": lambda p: p.batches_done >= 1,
}


def check_stage(stage, at, per_pass=None):
    """Assert that the snapshot ``at`` (taken at the flip) is in ``stage``."""
    assert at is not None, "the probe never flipped"
    if stage == "setup":
        assert at["batches_started"] == 0 and at["batch_queries"] == 0, at
    elif stage == "first_bounce":
        assert at["in_batch"] and at["batch_queries"] >= 1, at
        assert at["batches_done"] == 0 and at["passes"] == 0, at
    elif stage == "mid_first_pass":
        assert at["batches_done"] >= 1 and at["passes"] == 0, at
        assert per_pass is not None and at["batches_done"] < per_pass, (at, per_pass)
    else:
        raise ValueError(stage)


def count_work_after_flag(monkeypatch, probe, renderer, accel):
    """Count batches and Embree queries of ``renderer``/``accel``, and the work
    done once ``probe.flipped``.

    ``renderer`` and ``accel`` are the modules in use (the core's ``engine.core.*``
    or the extension's ``planelight.engine.core.*``); ``probe`` carries the
    counters of ``reset_counters``, ``passes`` and ``flipped``.
    """
    real_batch = renderer._run_batch
    real_intersect = accel.Accel.intersect

    def run_batch(*a, **k):
        with probe.lock:
            probe.batches_started += 1
        _local.batch = True
        try:
            out = real_batch(*a, **k)
        finally:
            _local.batch = False
        with probe.lock:
            probe.batches_done += 1
            if probe.flipped:
                probe.batches_after += 1
        return out

    def intersect(self_, o, d, *rest):
        with probe.lock:
            probe.queries += 1
            if in_batch():
                probe.batch_queries += 1
            if probe.flipped:
                probe.queries_after += 1
        return real_intersect(self_, o, d, *rest)
    monkeypatch.setattr(renderer, "_run_batch", run_batch)
    monkeypatch.setattr(accel.Accel, "intersect", intersect)


class BadEnvironment:
    """Wraps one render's Environment: ``value`` (NaN or Inf) instead of the
    radiance for directions with z >= ``z_min`` (all of them by default)."""

    def __init__(self, env, value, z_min=-2.0):
        self._env, self._value, self._z_min = env, value, z_min

    def __getattr__(self, name):
        return getattr(self._env, name)

    def eval(self, w):
        L = self._env.eval(w)
        return np.where((w[:, 2] >= self._z_min)[:, None], self._value, L)


def nan_camera_paths(value=np.nan, z_min=-2.0):
    """prepare(): this render's camera paths see ``value`` in the sky."""
    def prepare(ctx, tracer):
        if tracer is not None:              # the light tracer keeps the true sky
            tracer.ctx = copy.copy(ctx)
        ctx.env = BadEnvironment(ctx.env, value, z_min)
    return prepare
