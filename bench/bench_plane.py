"""Micro benchmark of the plane regions (engine/core/plane.py): millions of
samples (``sample``) and pdf evaluations (``pdf``) per second for each
region, BOXES at several box counts.  Medians of repeated runs measured side
by side in one process; the ratio column is relative to HULL's ``sample``.

    .venv/bin/python bench/bench_plane.py [--n 262144] [--repeats 7]
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from engine.core import plane  # noqa: E402


def random_boxes(K, rng):
    lo = rng.uniform(-10.0, 9.0, size=(K, 3))
    return np.stack([lo, lo + rng.uniform(0.05, 1.0, size=(K, 3))], axis=1)


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1 << 18, help="directions per call")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.n
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    u = rng.random((n, 3))
    scene = np.array([[-10.0, -10.0, -10.0], [10.0, 10.0, 10.0]])
    cases = [(k, None) for k in ("DISK", "RECT", "HULL")]
    cases += [("BOXES", K) for K in (4, 32, 300)]
    rows = []
    for kind, K in cases:
        objs = None if K is None else random_boxes(K, rng)
        region = plane.make_region(kind, scene, objs)
        y, _ = region.sample(w, u)
        ts = median_time(lambda: region.sample(w, u), args.repeats)
        tp = median_time(lambda: region.pdf(w, y), args.repeats)
        ta = median_time(lambda: region.area(w), args.repeats)
        rows.append((kind if K is None else f"BOXES K={K}", n / ts, n / tp, n / ta))
    base = next(r[1] for r in rows if r[0] == "HULL")
    print(f"n = {n} directions per call, median of {args.repeats}, "
          f"{os.cpu_count()} cpus, numpy {np.__version__}")
    print(f"{'region':<14}{'sample M/s':>12}{'pdf M/s':>10}{'area M/s':>10}{'sample/HULL':>13}")
    for name, s, p, a in rows:
        print(f"{name:<14}{s / 1e6:>12.2f}{p / 1e6:>10.2f}{a / 1e6:>10.1f}{s / base:>13.2f}")


if __name__ == "__main__":
    main()
