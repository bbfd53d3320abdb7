"""Jobs run ahead of BIDIR's pilot choice (workers.WorkerPool._loop).

While the passes after the pilot wait for its choice, an idle worker takes
the next job as the pilot's provisional choice has it; the result is kept
only if that is the job itself.  The pool's loop runs here on threads that
stand in for the workers (real pipes, so ``multiprocessing``'s ``wait``
works), with delays that make one worker wait at the pilot's end: the jobs
are consumed once each, in order, as the final choice has them, whether the
guess was right (kept) or wrong (dropped and sent again).  End to end, a
render whose provisional choice is forced wrong gives the same image as the
threads.
"""
import threading
import time
from multiprocessing import Pipe

import numpy as np
import pytest

from engine.core import workers as W
from engine.core.renderer import _Jobs, render
from engine.core.settings import RenderSettings
import scenes


class _Pilot:
    passes = 3
    multiplicity = None

    def __init__(self, provisional, final):
        self.choice = None
        self.provisional = (provisional, 1)
        self.final = final

    def provisional_multiplicity(self):
        return None


class _Proc:
    @staticmethod
    def is_alive():
        return True


def _fake_worker(conn, delay):
    """Echo each job (what this worker ran) back after delay(job) seconds."""
    while True:
        m = conn.recv()
        if m[0] != "job":
            return
        time.sleep(delay(m[1]))
        conn.send(("done", None, ((m[1],), {}), 0.0, {"rays": 0, "embree": 0.0, "cpu": 0.0}))


def _run_loop(provisional, final, monkeypatch=None):
    """(job numbers consumed, jobs consumed, what the workers ran for them,
    kept, dropped) of a pilot of 3 passes x 2 batches and 3 passes after it,
    worker 0 slow on the pilot (0.15 s a job), worker 1 fast (5 ms)."""
    pilot = _Pilot(provisional, final)
    jobs = _Jobs(samples=6, per_pass=2, starts=[0, 4], size=4, npix=8, fraction=pilot)
    pool = W.WorkerPool.__new__(W.WorkerPool)
    pool.count, pool.procs, pool._records = 2, [_Proc(), _Proc()], []
    pool.control = type("C", (), {"buf": bytearray(16)})()
    ends, threads = [], []
    for w in range(2):
        a, b = Pipe()
        ends.append(a)
        slow = w == 0
        t = threading.Thread(target=_fake_worker, daemon=True, args=(
            b, lambda job, slow=slow: 0.15 if (slow and job[5]) else 0.005))
        t.start()
        threads.append(t)
    pool.conns = ends
    got = []
    pilot_jobs = [0]

    def consume(job, arrays, encoded, dt, wstats):
        got.append((job, encoded[0]))
        if job[5]:
            pilot_jobs[0] += 1
            if pilot_jobs[0] == pilot.passes * 2:
                pilot.choice = pilot.final
        return False

    try:
        pool._loop(jobs, [], 2, consume, lambda: False, lambda: None)
    finally:
        for c in ends:
            c.send(("end",))
        for t in threads:
            t.join(5)
    return ([j for j, _ in got], jobs, got, *pool.last_guessed)


def _wrong(jobs, got):
    """The consumed jobs that are not, in order, the render's jobs, or whose
    result is another job's (a guess kept though the choice differs)."""
    return [k for k, (job, ran) in enumerate(got)
            if k >= len(jobs) or not W.same_job(job, jobs[k]) or not W.same_job(ran, jobs[k])]


@pytest.mark.parametrize("provisional", [0.25, 0.5])
def test_guessed_jobs_are_kept_only_when_they_are_the_jobs(provisional):
    final = 0.25
    order, jobs, got, kept, dropped = _run_loop(provisional, final)
    assert len(got) == len(jobs) == 12
    assert _wrong(jobs, got) == []
    assert all(job[4] == final for job, _ in got if not job[5])
    # worker 1 idles at the pilot's end (worker 0 holds two slow pilot jobs):
    # it runs the later jobs on the guess, kept if right, dropped if not
    if provisional == final:
        assert kept > 0 and dropped == 0
    else:
        assert kept == 0 and dropped > 0


def test_the_check_sees_a_wrong_guess_kept(monkeypatch):
    """The deliberately wrong pool: every guess kept, whatever the choice."""
    monkeypatch.setattr(W, "same_job", lambda a, b: True)
    _, jobs, got, kept, dropped = _run_loop(0.5, 0.25)
    monkeypatch.undo()
    assert kept > 0
    assert _wrong(jobs, got) != []


def test_same_job_compares_numbers_and_arrays():
    a = (3, 0, 0, 8, 0.25, False, 1, None)
    assert W.same_job(a, tuple(a))
    assert not W.same_job(a, a[:4] + (0.5,) + a[5:])
    m = np.array([1, 8, 1], np.int8)
    assert W.same_job(a[:-1] + (m,), a[:-1] + (m.copy(),))
    assert not W.same_job(a[:-1] + (m,), a)
    assert not W.same_job(a[:-1] + (m,), a[:-1] + (np.array([1, 1, 1], np.int8),))


def test_a_wrong_provisional_choice_leaves_the_image_as_the_threads_render_it(monkeypatch):
    """The pilot's provisional choice forced to another c: the workers' guessed
    jobs are all dropped, and the image is the thread fallback's bit for bit."""
    from engine.core import bidir
    real_end = bidir.LightFractionPilot.end_pass

    def end_pass(self):
        real_end(self)
        if self.done == self.passes - 1:       # a guess, however close the runner-up
            c, _, report = self._decide()
            self.provisional = (0.5 if c != 0.5 else 0.25, report["camera_multiplicity"])

    sc = scenes.furnace_scene()
    s = RenderSettings(method="BIDIR", samples=8, seed=4, threads=2)
    ref = render(sc, s, processes=False)
    monkeypatch.setattr(bidir.LightFractionPilot, "end_pass", end_pass)
    a = render(sc, s, processes=True)
    assert a.stats["worker_mode"] == "processes"
    print("guessed jobs kept, dropped", a.stats["worker_guessed_jobs"])
    assert a.stats["worker_guessed_jobs"][0] == 0
    assert a.stats["bidir_light_fraction"] == ref.stats["bidir_light_fraction"]
    assert np.array_equal(a.image, ref.image)


def test_esc_while_guessed_jobs_run_leaves_the_pool_clean(monkeypatch):
    """Esc right after the pilot's second pass, while workers may run guessed
    jobs: the render stops, their results are waited for (none is left in a
    pipe), and the next render on the same workers is the threads' image."""
    from engine.core import bidir
    from test_workers import _shm_blocks, _zombies
    real_end = bidir.LightFractionPilot.end_pass
    seen = [False]

    def end_pass(self):
        real_end(self)
        if self.done == self.passes - 1:
            c, _, report = self._decide()
            self.provisional = (c, report["camera_multiplicity"])
            seen[0] = True

    monkeypatch.setattr(bidir.LightFractionPilot, "end_pass", end_pass)
    sc = scenes.furnace_scene()
    render(sc, RenderSettings(method="BIDIR", samples=1, threads=2, seed=1), processes=True)
    before = len(W.CREATED)
    r = render(sc, RenderSettings(method="BIDIR", samples=64, threads=2, seed=2),
               cancel=lambda: seen[0], processes=True)
    assert seen[0] and r.cancelled and r.passes < 64
    assert _shm_blocks(before) == set()
    assert not _zombies()
    monkeypatch.undo()
    s = RenderSettings(method="BIDIR", samples=8, seed=4, threads=2)
    assert np.array_equal(render(sc, s, processes=True).image,
                          render(sc, s, processes=False).image)
