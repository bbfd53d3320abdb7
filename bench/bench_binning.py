"""Adding per-lane RGB values into a batch's (n, 3) lanes (BIDIR's and VCM's
camera strategies, ``light_tracer.add_rgb``): a bincount as long as the
lanes (``bin_rgb``) against binning through the distinct lanes
(``np.unique``), for a few counts of values, median of ``--repeats``.

    .venv/bin/python bench/bench_binning.py [--lanes 76800] [--values 500,2000,5000,10000,20000]
"""
import argparse
import os
import sys
import timeit

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from engine.core.light_tracer import ADD_UNIQUE_BELOW, bin_rgb  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, default=76800)
    ap.add_argument("--values", default="500,2000,5000,10000,20000")
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    n = a.lanes
    out = np.zeros((n, 3))

    def unique_way(idx, val):
        u, inv = np.unique(idx, return_inverse=True)
        out[u] += bin_rgb(inv.reshape(-1), val, len(u))

    def bincount_way(idx, val):
        out.__iadd__(bin_rgb(idx, val, n))

    print(f"{n} lanes; add_rgb takes the distinct lanes below {n // ADD_UNIQUE_BELOW} values")
    print(f"{'values':>7s} {'bincount ms':>12s} {'unique ms':>10s}")
    for m in (int(v) for v in a.values.split(",")):
        idx = np.sort(rng.integers(0, n, m))
        val = rng.random((m, 3))
        t = [float(np.median(timeit.repeat(lambda: f(idx, val), number=20, repeat=a.repeats))) / 20
             for f in (bincount_way, unique_way)]
        print(f"{m:7d} {t[0] * 1e3:12.3f} {t[1] * 1e3:10.3f}")


if __name__ == "__main__":
    main()
