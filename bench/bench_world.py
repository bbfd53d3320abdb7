"""A big world map's cost per render on workers, against another checkout (issue 11).

The default scene with its world map upsampled ``--scale`` times (4: the
1024x512 map as 4096x2048, 96 MiB of float32 RGB), each of ``--methods``
at ``--samples`` spp, on 1 and 2 workers kept alive between renders (the first render of a
pool is not counted).  Every render gets a new copy of the map, as an
export from Blender would give.  Reported per tree and worker count, as
medians over ``--repeats``: the render's setup (the parent's wall time from
the call until every worker has its context), the parent's CPU, and the
render's wall time.  ``--base`` is another checkout (``git worktree add
--detach``); its core is loaded as a package of its own, and both trees
render in turn, each on its own pool (both pools stay alive, one renders at a
time).

    .venv/bin/python bench/bench_world.py --base /tmp/planelight-prev [--scale 4]
        [--samples 4] [--repeats 3] [--methods PATH,LIGHT,BIDIR]
"""
import argparse
import os
import sys
from dataclasses import replace

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import bench_workers as BW  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default=None)
    ap.add_argument("--scale", type=int, default=4)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--methods", default="PATH")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--size", default="320x240")
    a = ap.parse_args()
    import importlib
    import bench_lean
    sys.path.insert(0, os.path.join(BW.REPO, "tests"))
    trees = {"new": {m: importlib.import_module(f"engine.core.{m}")
                     for m in ("renderer", "settings", "scene_data", "workers")}}
    if a.base:
        d = os.path.join(os.path.abspath(a.base), "engine", "core")
        t = BW.load_tree(d, "base_core")
        t["workers"] = importlib.import_module("base_core.workers")
        trees["base"] = t
    w, h = (int(x) for x in a.size.split("x"))
    data, _ = BW.base_compatible(bench_lean.default_scene(w, h), trees["new"]["scene_data"])
    img = data.environment.image
    k = a.scale
    big = np.ascontiguousarray(np.repeat(np.repeat(img, k, axis=0), k, axis=1))
    print(f"world map {big.shape[1]}x{big.shape[0]}, {big.nbytes / 2**20:.0f} MiB; "
          f"load {os.getloadavg()[0]:.2f}")
    scenes = {name: (data if name == "new" else BW.convert(data, t["scene_data"]))
              for name, t in trees.items()}
    rows = {}
    for method in a.methods.split(","):
        one_method(trees, scenes, big, method, a, rows)
    for t in trees.values():
        t["workers"].shutdown()
    report(trees, rows)


def one_method(trees, scenes, big, method, a, rows):
    for workers in (1, 2):
        for name, t in trees.items():
            t["workers"].shutdown()
        for rep in range(a.repeats + 1):
            for name, t in trees.items():
                sc = scenes[name]
                sc = replace(sc, environment=replace(sc.environment, image=big.copy()))
                if rep == 0:
                    BW.run(t, sc, method, workers, a.samples, 99, True)   # starts the pool
                    continue
                r = BW.run(t, sc, method, workers, a.samples, rep, True)
                rows.setdefault((method, name, workers), []).append(r)


def report(trees, rows):
    print(f"{'method':6s} {'tree':5s} {'w':>2s} {'setup s':>8s} {'parent CPU s':>12s} "
          f"{'wall s':>7s}")
    med = {}
    for (method, name, workers), rs in rows.items():
        m = med[(method, name, workers)] = {k: float(np.median([r[k] for r in rs]))
                                            for k in rs[0]}
        print(f"{method:6s} {name:5s} {workers:2d} {m['setup']:8.2f} {m['parent_cpu']:12.2f} "
              f"{m['wall']:7.2f}")
    if "base" in trees:
        for (method, name, workers) in med:
            if name != "new":
                continue
            n, b = med[(method, "new", workers)], med[(method, "base", workers)]
            print(f"{method} {workers} worker(s): setup new/base {n['setup'] / b['setup']:.2f}x, "
                  f"parent CPU {n['parent_cpu'] / b['parent_cpu']:.2f}x")
    print(f"   load {os.getloadavg()[0]:.2f} (end)")


if __name__ == "__main__":
    main()
