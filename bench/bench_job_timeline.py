"""When each job went to which worker and came back (issue 11): one render's
timeline on worker processes, from the parent's side of the pipes, and the
workers' idle time (twice the span minus the jobs' own seconds, for two
workers).  BIDIR's pilot jobs are marked; ``guess`` marks a job sent ahead
of the pilot's choice (workers.WorkerPool._loop).

    .venv/bin/python bench/bench_job_timeline.py [--scene grid] [--method BIDIR]
        [--samples 8] [--workers 2] [--cold] [--renders 3]

``grid``: bench_workers' 999,698-triangle grid at 160x120; ``plain``: its
default scene at 320x240.  ``--cold``: a one-worker render before each, so
the workers restart (as bench_workers' cold renders).  The last render's
timeline is printed.
"""
import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)
import bench_lean  # noqa: E402
import bench_workers  # noqa: E402
from engine.core import renderer as R  # noqa: E402
from engine.core import scene_data as sd  # noqa: E402
from engine.core import workers as W  # noqa: E402
from engine.core.settings import RenderSettings  # noqa: E402


class _Logged:
    """A worker's pipe end that notes each job sent and each result received."""

    def __init__(self, conn, w, log):
        self.conn, self.w, self.log = conn, w, log

    def send(self, m):
        t = time.perf_counter()
        self.conn.send(m)
        if m[0] == "job":
            self.log.append(("send", self.w, t, m[1]))

    def recv(self):
        m = self.conn.recv()
        if m[0] == "done":
            self.log.append(("recv", self.w, time.perf_counter(), m[3]))
        return m

    def __getattr__(self, name):
        return getattr(self.conn, name)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="grid")
    ap.add_argument("--method", default="BIDIR")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--renders", type=int, default=3)
    ap.add_argument("--cold", action="store_true")
    args = ap.parse_args()
    if args.scene == "grid":
        data = bench_workers.big_scene(sd, 1000000, 160, 120)
    else:
        data, _ = bench_workers.base_compatible(bench_lean.default_scene(320, 240), sd)
    log = []
    loop = W.WorkerPool._loop

    def logged_loop(self, *a, **k):
        real = self.conns
        self.conns = [_Logged(c, i, log) for i, c in enumerate(real)]
        try:
            return loop(self, *a, **k)
        finally:
            self.conns = real

    W.WorkerPool._loop = logged_loop
    guessed = []            # the guessed job tuples, kept alive (compared by identity)
    guess = getattr(R._Jobs, "guess", None)      # (a tree before the guesses has none)

    def noted_guess(self, j):
        g = guess(self, j)
        if g is not None:
            guessed.append(g)
        return g

    if guess is not None:
        R._Jobs.guess = noted_guess
    for k in range(args.renders):
        if args.cold:
            R.render(data, RenderSettings(method=args.method, samples=1, threads=1, seed=k),
                     processes=True)
        log.clear()
        guessed.clear()
        st = R.render(data, RenderSettings(method=args.method, samples=args.samples,
                                           threads=args.workers, seed=k), processes=True).stats
    t0 = log[0][2]
    busy = [0.0] * args.workers
    for kind, w, t, x in log:
        if kind == "send":
            what = f"pass {x[0]} batch {x[1]}" + (" pilot" if len(x) > 5 and x[5] is True else "")
            what += " guess" if any(x is g for g in guessed) else ""
        else:
            what = f"its job took {x * 1e3:.1f} ms"
            busy[w] += x
        print(f"{(t - t0) * 1e3:8.1f} ms  {kind} worker {w}  {what}")
    span = log[-1][2] - t0
    print(f"span {span * 1e3:.1f} ms; jobs {[round(b * 1e3, 1) for b in busy]} ms per worker; "
          f"idle {(args.workers * span - sum(busy)) * 1e3:.1f} worker-ms; "
          f"samples/s {st['samples_per_second']:.0f}; guessed jobs kept, dropped "
          f"{st.get('worker_guessed_jobs')}; load {os.getloadavg()[0]:.2f}")
    W.shutdown()


if __name__ == "__main__":
    main()
