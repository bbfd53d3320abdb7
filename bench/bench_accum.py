"""BIDIR's camera-side radiance per lane (issue 11): adding m values at
distinct lanes of n to an (n, 3) array by fancy indexing (``_Accum`` before
03d9f5e) against a (3, n) array, a take and a put along each channel's row
(``_Accum.camera3``).  Best of 5 repeats, ms per add; both give the same
sums, bit for bit.

    .venv/bin/python bench/bench_accum.py [--lanes 153600] [--values 5000,40000,120000]
"""
import argparse
import timeit

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, default=153600)
    ap.add_argument("--values", default="5000,40000,120000")
    args = ap.parse_args()
    n = args.lanes
    rng = np.random.default_rng(0)
    print(f"{'values':>8s} {'(n, 3) add':>11s} {'(3, n) rows':>12s} {'ratio':>6s}")
    for m in (int(v) for v in args.values.split(",")):
        lane = np.sort(rng.choice(n, m, replace=False))
        val = rng.random((m, 3))
        rows = np.ascontiguousarray(val.T)
        old = np.zeros((n, 3))
        new = np.zeros((3, n))

        def add_old():
            old[lane] += val

        def add_new():
            for c in range(3):
                r = new[c]
                r[lane] = r.take(lane) + rows[c]

        t_old = min(timeit.repeat(add_old, number=20, repeat=5)) / 20 * 1e3
        t_new = min(timeit.repeat(add_new, number=20, repeat=5)) / 20 * 1e3
        assert np.array_equal(old, new.T)
        print(f"{m:8d} {t_old:9.3f} ms {t_new:10.3f} ms {t_old / t_new:5.2f}x")


if __name__ == "__main__":
    main()
