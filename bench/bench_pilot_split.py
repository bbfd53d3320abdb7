"""BIDIR's pilot barrier against the batches a pass (issue 11): samples per
second (wall) at 1 and 2 workers with ``renderer.PILOT_BATCHES`` 1 and 2,
interleaved in one process on warm workers (one uncounted render per worker
count first), the default scene as bench_workers.py renders it.

The pilot's passes (bidir.PILOT_PASSES) run first and the later passes wait
for its choice: with one batch a pass the pilot is three jobs, and of two
workers one waits while the other ends the third.

    .venv/bin/python bench/bench_pilot_split.py [--size 320x240] [--samples 16]
        [--repeats 6]
"""
import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(REPO, "demo"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=6)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    import bench_batch2w
    from engine.core import renderer as R
    from engine.core.settings import RenderSettings
    data = bench_batch2w.default_scene(w, h, False)
    saved = R.PILOT_BATCHES
    res = {}
    print(f"BIDIR, {w}x{h}, {args.samples} spp, medians of {args.repeats}; "
          f"load average {os.getloadavg()[0]:.2f} (start)")
    try:
        for workers in (1, 2):
            R.render(data, RenderSettings(method="BIDIR", samples=args.samples, threads=workers,
                                          seed=99), processes=True)        # start, warm up
            for rep in range(args.repeats):
                for pb in (1, 2):
                    R.PILOT_BATCHES = pb
                    st = R.render(data, RenderSettings(method="BIDIR", samples=args.samples,
                                                       threads=workers, seed=rep),
                                  processes=True).stats
                    res.setdefault((workers, pb), []).append(
                        (st["samples_per_second"], st["wall_seconds"], st["batch_pixels"]))
    finally:
        R.PILOT_BATCHES = saved
    print(f"{'pilot batches':>13s} {'w':>2s} {'samples/s':>10s} {'wall s':>7s} {'batch':>6s}")
    med = {}
    for (workers, pb), v in sorted(res.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        a = np.array(v)
        med[(workers, pb)] = np.median(a[:, 0])
        print(f"{pb:13d} {workers:2d} {med[(workers, pb)]:10.0f} {np.median(a[:, 1]):7.2f} "
              f"{int(a[0, 2]):6d}")
    for pb in (1, 2):
        print(f"pilot batches {pb}: 2 workers / 1 worker {med[(2, pb)] / med[(1, pb)]:.2f}x")
    print(f"load average {os.getloadavg()[0]:.2f} (end)")


if __name__ == "__main__":
    main()
