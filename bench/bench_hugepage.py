"""Workers with and without numpy's transparent-huge-page advice, side by side (issue 11).

numpy advises the kernel to back every array of 4 MiB or more with
transparent huge pages (``madvise(MADV_HUGEPAGE)``); under the kernel's
default THP defrag setting ("madvise") the page fault on such an array then
compacts memory until it finds a free 2 MiB block.  The workers start with
``NUMPY_MADVISE_HUGEPAGE=0`` (workers.py) unless the user's environment sets
it; this bench sets it to 1 for the "huge" variant, so both variants run the
same code in one run, interleaved.

Three parts:
- fresh memory: a new process allocates and fills eight 64 MiB arrays, one
  after another (each the first touch of its pages), with and without the
  advice: wall seconds per array (on this machine a huge page is slow to
  fault only when the guest hands out memory the host took back, so the
  slow ones come and go between runs);
- cold renders of the default scene as bench_workers renders it (a fresh pool per render: start,
  geometry, BVH, tables and the first touches of every batch buffer are in
  its time), 1 and 2 workers: samples per second (wall) and per CPU-second
  (this process plus the workers), medians of ``--repeats``;
- setup per worker at ``--sizes`` triangles (the grid of bench_workers):
  the BVH step (the Accel's tables and Embree's build) and RSS.

    .venv/bin/python bench/bench_hugepage.py [--samples 16] [--repeats 3]
        [--methods PATH,LIGHT,BIDIR] [--sizes 1000000,2000000] [--skip fresh,render,setup]
        [--warm] [--grid 1000000 --size 160x120 --samples 8]

``--warm``: every pool renders once uncounted before the counted render (a
user's second F12 on the same scene).
"""
import argparse
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import bench_workers as BW  # noqa: E402

VARIANTS = ("huge", "4k")

FRESH = r"""
import time, numpy as np
keep, out = [], []
for i in range(8):
    t = time.perf_counter(); keep.append(np.ones(8 << 20)); out.append(time.perf_counter() - t)
print(" ".join(f"{x:.4f}" for x in out))
"""


def variant(name):
    """Set the environment the next pool (or process) starts with."""
    if name == "huge":
        os.environ["NUMPY_MADVISE_HUGEPAGE"] = "1"
    else:
        os.environ.pop("NUMPY_MADVISE_HUGEPAGE", None)     # workers.py's default: 0


def fresh_memory(repeats):
    print(f"\n== fresh memory: 8 x 64 MiB in a new process, seconds each: load "
          f"{os.getloadavg()[0]:.2f}")
    rows = {v: [] for v in VARIANTS}
    for _ in range(repeats):
        for v in VARIANTS:
            env = dict(os.environ, NUMPY_MADVISE_HUGEPAGE="1" if v == "huge" else "0")
            out = subprocess.run([sys.executable, "-c", FRESH], env=env, check=True,
                                 capture_output=True, text=True).stdout.split()
            rows[v].append([float(x) for x in out])
    for v in VARIANTS:
        a = np.array(rows[v])
        print(f"{v:5s} median {np.median(a):.3f} s, slowest {a.max():.3f} s, "
              f"{int((a > 0.1).sum())} of {a.size} over 0.1 s")


def renders(tree, data, methods, samples, repeats, warm):
    from engine.core import workers as W
    kind = "warm (each pool's second render)" if warm else "cold"
    print(f"\n== {kind} renders, {len(data.triangles)} triangles, {data.camera.width}x{data.camera.height}, "
          f"{samples} spp, median of {repeats}: load {os.getloadavg()[0]:.2f} (start)")
    rows = {}
    for rep in range(repeats):
        for method in methods:
            for workers in (1, 2):
                for v in VARIANTS:
                    variant(v)
                    W.shutdown()            # a fresh pool, started with this variant
                    if warm:
                        BW.run(tree, data, method, workers, samples, 99, True)
                    r = BW.run(tree, data, method, workers, samples, rep, True)
                    rows.setdefault((method, workers, v), []).append(r)
    W.shutdown()
    variant("4k")
    print(f"{'method':6s} {'w':>2s} {'variant':7s} {'samples/s':>10s} {'samples/cpu-s':>13s} "
          f"{'/job-cpu-s':>10s} {'wall s':>7s} {'setup s':>7s}")
    med = {}
    for key, rs in rows.items():
        med[key] = {k: float(np.median([r[k] for r in rs])) for k in rs[0]}
        m = med[key]
        print(f"{key[0]:6s} {key[1]:2d} {key[2]:7s} {m['sps']:10.0f} {m['sps_cpu']:13.0f} "
              f"{m['sps_job']:10.0f} {m['wall']:7.2f} {m['setup']:7.2f}")
    for method in methods:
        a = {w: med[(method, w, "4k")]["sps"] / med[(method, w, "huge")]["sps"] for w in (1, 2)}
        c = {w: med[(method, w, "4k")]["sps_cpu"] / med[(method, w, "huge")]["sps_cpu"]
             for w in (1, 2)}
        s = {v: med[(method, 2, v)]["sps"] / med[(method, 1, v)]["sps"] for v in VARIANTS}
        print(f"{method}: 4k/huge samples/s {a[1]:.2f}x (1w) {a[2]:.2f}x (2w), per CPU-s "
              f"{c[1]:.2f}x (1w) {c[2]:.2f}x (2w); 2w/1w huge {s['huge']:.2f}x, 4k {s['4k']:.2f}x")
    print(f"   load {os.getloadavg()[0]:.2f} (end)")


def setup(tree, sizes, width, height, repeats):
    from engine.core import workers as W
    print(f"\n== setup per worker (PATH, 1 spp, a fresh pool each), median of {repeats}: load "
          f"{os.getloadavg()[0]:.2f}")
    print(f"{'triangles':>10s} {'w':>2s} {'variant':7s} {'start s':>8s} {'copy s':>7s} "
          f"{'BVH s':>6s} {'RSS MB':>7s} {'render setup s':>14s}")
    scenes = [BW.big_scene(tree["scene_data"], n, width, height) for n in sizes]
    rows = {}
    for _ in range(repeats):
        for sc in scenes:
            for workers in (1, 2):
                for v in VARIANTS:
                    variant(v)
                    W.shutdown()
                    r = BW.run(tree, sc, "PATH", workers, 1, 0, True)
                    st = W._POOL.setup
                    rows.setdefault((len(sc.triangles), workers, v), []).append(
                        [max(x["start"] for x in st), max(x["geometry"] for x in st),
                         max(x["bvh"] for x in st), max(x["rss"] for x in st) / 2**20, r["setup"]])
    W.shutdown()
    variant("4k")
    for (n, workers, v), vals in rows.items():
        start, copy, bvh, rss, total = np.median(np.array(vals), axis=0)
        print(f"{n:10d} {workers:2d} {v:7s} {start:8.2f} {copy:7.2f} {bvh:6.2f} {rss:7.0f} "
              f"{total:14.2f}")
    print(f"   load {os.getloadavg()[0]:.2f} (end)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--big-size", default="160x120")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR")
    ap.add_argument("--sizes", default="1000000,2000000")
    ap.add_argument("--grid", type=int, default=0,
                    help="render bench_workers' grid of this many triangles, not the default "
                         "scene (at --size)")
    ap.add_argument("--warm", action="store_true",
                    help="count each pool's second render (the first starts it), not its first")
    ap.add_argument("--skip", default="", help="comma list of: fresh,render,setup")
    a = ap.parse_args()
    skip = set(a.skip.split(",")) - {""}
    if "fresh" not in skip:
        fresh_memory(a.repeats)
    import importlib
    tree = {m: importlib.import_module(f"engine.core.{m}")
            for m in ("renderer", "settings", "scene_data")}
    BW.NEW_SETTINGS = tree["settings"]
    if "render" not in skip:
        w, h = (int(x) for x in a.size.split("x"))
        if a.grid:
            data = BW.big_scene(tree["scene_data"], a.grid, w, h)
        else:
            import bench_lean
            # the scene bench_workers renders side by side with the base
            data, _ = BW.base_compatible(bench_lean.default_scene(w, h), tree["scene_data"])
        renders(tree, data, a.methods.split(","), a.samples, a.repeats, a.warm)
    if "setup" not in skip:
        w, h = (int(x) for x in a.big_size.split("x"))
        setup(tree, [int(x) for x in a.sizes.split(",")], w, h, a.repeats)


if __name__ == "__main__":
    main()
