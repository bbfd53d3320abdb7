"""Counters for cancellation tests, shared by the core and the bpy tests."""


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
