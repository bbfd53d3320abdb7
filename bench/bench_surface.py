"""The hit records' gathers in both table layouts (issue 11): ``Accel.surface3``
on 76.8k hits with the tables a row per lane row ((9, T) positions, (12, T)
normals) and a triangle per row ((T, 9), (T, 12): ``accel.AOS_PRIMS``), on
bench_workers' displaced grid at several sizes.  The hits are those of rays
from its camera to random points of the grid, in the order drawn (light
paths', scattered) and sorted by pixel row (camera rays', coherent).  Prints
the median milliseconds of each layout and checks that both give the same
records bit for bit.

    .venv/bin/python bench/bench_surface.py [--sizes 20000,260000,1000000]
        [--repeats 15]
"""
import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)
import bench_workers  # noqa: E402
from engine.core import accel as A  # noqa: E402
from engine.core import scene_data as sd  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="20000,260000,1000000")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--lanes", type=int, default=76800)
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    print(f"{'triangles':>9s} {'hits':6s} {'rows ms':>8s} {'triangle ms':>11s} {'ratio':>6s}  "
          f"(load {os.getloadavg()[0]:.2f})")
    saved = A.AOS_PRIMS
    for size in (int(x) for x in args.sizes.split(",")):
        sc = bench_workers.big_scene(sd, size, 160, 120)
        try:
            A.AOS_PRIMS = 1 << 62
            rows = A.Accel(sc)
            A.AOS_PRIMS = 0
            tri = A.Accel(sc)
        finally:
            A.AOS_PRIMS = saved
        n = args.lanes
        target = np.c_[rng.uniform(-5, 5, (n, 2)), np.zeros(n)]
        o = np.broadcast_to(np.array([6.0, -8.0, 6.0]), (n, 3))
        d = target - o
        d /= np.linalg.norm(d, axis=1)[:, None]
        h = rows.intersect(np.ascontiguousarray(o), d)
        for name, order in (("scattered", np.arange(n)), ("coherent", np.argsort(target[:, 1]))):
            sel = order[h.hit[order]]
            prim = h.prim[sel]
            u, v = h.u[sel].astype(np.float32), h.v[sel].astype(np.float32)
            a, b = rows.surface3(prim, u, v), tri.surface3(prim, u, v)
            if not all(np.array_equal(x, y) for x, y in zip(a, b)):
                raise SystemExit("the two layouts' records differ")
            med = []
            for acc in (rows, tri):
                ts = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    acc.surface3(prim, u, v)
                    ts.append(time.perf_counter() - t0)
                med.append(np.median(ts) * 1e3)
            print(f"{rows.num_prims:9d} {name:9s} {med[0]:8.2f} {med[1]:11.2f} "
                  f"{med[1] / med[0]:6.2f}")
    print(f"AOS_PRIMS = {saved}; load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
