"""Is a second worker's slowdown a cache effect?  (issue 11, target 2)

Runs one fixed numpy workload (lane-style: ``--arrays`` live (3, n) float32
arrays, elementwise products, sums and a gather per step) in ONE process and
in TWO processes at once, for several lane counts n, and reports each
process's CPU time per lane-step: if two processes slow each other only when
the working set leaves the per-core L2 (2 MiB here), the second worker's
loss is the caches'; if they slow each other at every n, it is the cores
themselves (shared by the host: SMT siblings, frequency).

    .venv/bin/python bench/bench_pair.py [--sizes 1024,4096,16384,65536] [--seconds 3]
"""
import argparse
import multiprocessing as mp
import os
import time

import numpy as np


def workload(n, arrays, seconds, out):
    rng = np.random.default_rng(n)
    a = [rng.random((3, n), dtype=np.float32) for _ in range(arrays)]
    idx = rng.permutation(n)
    steps = 0
    c0 = time.process_time()
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        for k in range(arrays):
            x = a[k]
            y = a[(k + 1) % arrays]
            z = x * y
            z += a[(k + 3) % arrays]
            s = np.einsum("ij,ij->j", z, x)
            a[(k + 2) % arrays] = z.take(idx, axis=1) * np.float32(0.5) + s * np.float32(1e-3)
        steps += 1
    out.put((time.process_time() - c0) / (steps * arrays * n) * 1e9)   # CPU ns per lane-step


def run(n, arrays, seconds, procs):
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    ps = [ctx.Process(target=workload, args=(n, arrays, seconds, q)) for _ in range(procs)]
    for p in ps:
        p.start()
    res = [q.get() for _ in ps]
    for p in ps:
        p.join()
    return float(np.mean(res))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1024,4096,16384,65536")
    ap.add_argument("--arrays", type=int, default=24)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sizes = [int(v) for v in args.sizes.split(",")]
    print(f"{os.cpu_count()} cores; {args.arrays} live (3, n) float32 arrays; load average "
          f"{os.getloadavg()[0]:.2f} (start)")
    rows = {}
    for _ in range(args.repeats):
        for n in sizes:
            for procs in (1, 2):
                rows.setdefault((n, procs), []).append(run(n, args.arrays, args.seconds, procs))
    print(f"{'lanes n':>8s} {'working set':>11s} {'1 proc ns/lane':>14s} {'2 procs':>8s} {'2/1':>6s}")
    for n in sizes:
        a, b = np.median(rows[(n, 1)]), np.median(rows[(n, 2)])
        print(f"{n:8d} {args.arrays * 12 * n / 2**20:9.2f} MB {a:14.2f} {b:8.2f} {b / a:5.2f}x")
    print(f"CPU ns per lane-step (lower is better); load average {os.getloadavg()[0]:.2f} (end)")


if __name__ == "__main__":
    main()
