"""Instruments shared by the core and the bpy tests: counters for cancellation
tests, and NaN/Inf injected into one render's own instances."""
import copy

import numpy as np


def count_work_after_flag(monkeypatch, probe, renderer, accel):
    """Count batches finished and Embree queries started once ``probe.flipped``.

    ``renderer`` and ``accel`` are the modules in use (the core's ``engine.*``
    or the extension's ``planelight.engine.*``); ``probe`` carries ``lock``,
    ``flipped``, ``queries``, ``queries_after`` and ``batches_after``.
    """
    real_batch = renderer._run_batch
    real_intersect = accel.Accel.intersect

    def run_batch(*a, **k):
        out = real_batch(*a, **k)
        if probe.flipped:
            with probe.lock:
                probe.batches_after += 1
        return out

    def intersect(self_, o, d, *rest):
        with probe.lock:
            probe.queries += 1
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
