"""The column guide's wide cells (``distribution.Distribution2D._column``):
the lanes whose guide cell spans several columns are searched in the whole
padded cdf table; ``_column_entry`` sorts their queries first.  This times
that search for the wide lanes of ``--lanes`` uniform draws, in the order
given and sorted (the same indices), and the whole ``sample_2d``, on a
``--size`` table: a sky (bright towards the top) with a small hot spot,
dim elsewhere, like the demo's map.

    .venv/bin/python bench/bench_guide_search.py [--size 1024x512] [--lanes 76800]
"""
import argparse
import os
import sys
import timeit

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from engine.core.distribution import GUIDE_CELLS, Distribution2D  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="1024x512")
    ap.add_argument("--lanes", type=int, default=76800)
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    W, H = (int(v) for v in a.size.split("x"))
    y, x = np.mgrid[0:H, 0:W]
    sky = 0.2 + np.clip(1.0 - y / (0.5 * H), 0.0, 1.0)
    spot = 5e4 * np.exp(-(((x - 0.3 * W) / (0.004 * W)) ** 2 + ((y - 0.2 * H) / (0.004 * H)) ** 2))
    d = Distribution2D((sky + spot) * (0.5 + 0.5 * np.random.default_rng(1).random((H, W))))
    rng = np.random.default_rng(0)
    u0, u1 = rng.random(a.lanes), rng.random(a.lanes)
    r, _ = d._row(u0)
    j = np.minimum((u1 * GUIDE_CELLS).astype(np.int64), GUIDE_CELLS - 1) + r * GUIDE_CELLS
    wide = np.flatnonzero(d._guide().take(j) == -1)
    q = r.take(wide).astype(np.float64) + u1.take(wide)
    pad = d._cond_pad

    def given():
        return pad.searchsorted(q, side="right")

    def ordered():
        o = np.argsort(q)
        k = np.empty(len(q), np.int64)
        k[o] = pad.searchsorted(q.take(o), side="right")
        return k

    assert np.array_equal(given(), ordered())

    def med(f):
        return float(np.median(timeit.repeat(f, number=20, repeat=a.repeats))) / 20 * 1e3

    print(f"{W}x{H} table, {a.lanes} lanes, {len(wide)} in wide guide cells")
    print(f"search of the wide lanes: as given {med(given):.3f} ms, sorted first "
          f"{med(ordered):.3f} ms; sample_2d (sorted) {med(lambda: d.sample_2d(u0, u1)):.3f} ms")


if __name__ == "__main__":
    main()
