"""Speed of the core on the default (demo) scene, with 1 and with 2 threads.

Prints, per method and thread count, the median over repeats of: camera
samples per second, rays per second (every Embree query counts: camera,
bounce, shadow and connection rays) and the share of worker time spent inside
Embree queries.  Thread counts are measured side by side in one run.

    .venv/bin/python bench/bench_speed.py [--size 320x240] [--samples 4] [--repeats 3]
"""
import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)                           # scenekit
sys.path.insert(0, os.path.join(REPO, "demo"))     # demo.py (before REPO: not the folder)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", default="PATH,LIGHT")
    args = ap.parse_args()
    W, H = (int(v) for v in args.size.split("x"))

    import bpy
    import demo
    from scenekit import primitives, recipes
    demo.import_extension()
    from planelight.engine.export import export_scene
    from planelight.engine.core.renderer import render
    from planelight.engine.core.settings import RenderSettings

    scene = recipes.demo(primitives.new_scene(W, H, linear=False))
    data = export_scene(bpy.context.evaluated_depsgraph_get(), scene)
    print(f"default scene: {len(data.triangles)} triangles, {W}x{H}, {args.samples} spp, "
          f"median of {args.repeats}, {os.cpu_count()} cores")
    print(f"{'method':6s} {'threads':>7s} {'samples/s':>11s} {'rays/s':>11s} {'Embree share':>12s} "
          f"{'wall s':>7s}")
    rows = {}
    for rep in range(args.repeats):
        for method in args.methods.split(","):
            for threads in (1, 2):       # interleaved so both see the same machine load
                r = render(data, RenderSettings(method=method, samples=args.samples,
                                                threads=threads, seed=rep))
                s = r.stats
                rows.setdefault((method, threads), []).append(
                    (s["samples_per_second"], s["rays_per_second"], s["embree_share"], s["wall_seconds"]))
    for (method, threads), vals in rows.items():
        sps, rps, share, wall = np.median(np.array(vals), axis=0)
        print(f"{method:6s} {threads:7d} {sps:11.0f} {rps:11.0f} {share:12.1%} {wall:7.2f}")
    for method in args.methods.split(","):
        one = np.median([v[0] for v in rows[(method, 1)]])
        two = np.median([v[0] for v in rows[(method, 2)]])
        print(f"{method}: 2 threads / 1 thread = {two / one:.2f}x")


if __name__ == "__main__":
    main()
