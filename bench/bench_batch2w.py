"""Batch size against ONE and TWO worker processes (issue 11): samples per
second (wall) at 1 and 2 workers, their ratio, and each worker's samples per
CPU-second inside its jobs, per batch size, on the default scene as
bench_workers.py renders it side by side with the base (no sun, no texture,
rough metal as a mirror; ``--full`` renders the whole scene).

Every render uses one batch size for all its batches (``min_batches=1, min_jobs=1``);
within a repeat the worker count is the outer loop (a new count restarts the
workers) and the sizes and methods interleave inside it, so every size sees
the same load.  Medians over ``--repeats``; the load average is printed.

    .venv/bin/python bench/bench_batch2w.py [--size 320x240] [--samples 32]
        [--repeats 3] [--batches 4096,8192,16384,32768] [--methods PATH,LIGHT,BIDIR]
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
sys.path.insert(0, os.path.join(REPO, "demo"))


def default_scene(width, height, full):
    import bpy
    import demo
    from scenekit import primitives, recipes
    demo.import_extension()
    from planelight.engine.export import export_scene
    import bench_workers
    from engine.core import scene_data
    scene = recipes.demo(primitives.new_scene(width, height, linear=False))
    data = export_scene(bpy.context.evaluated_depsgraph_get(), scene)
    if full:
        return data
    plain, _ = bench_workers.base_compatible(data, scene_data)
    return plain


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batches", default="4096,8192,16384,32768")
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR")
    ap.add_argument("--full", action="store_true", help="the whole default scene (sun, texture)")
    args = ap.parse_args()
    W_, H_ = (int(v) for v in args.size.split("x"))
    from engine.core import renderer as R, settings as S, workers as W
    data = default_scene(W_, H_, args.full)
    npix = W_ * H_
    sizes = [int(v) for v in args.batches.split(",")]
    methods = args.methods.split(",")
    print(f"{os.cpu_count()} cores; default scene{' (full)' if args.full else ''}, "
          f"{len(data.triangles)} triangles, {W_}x{H_}, {args.samples} spp, median of "
          f"{args.repeats}; load average {os.getloadavg()[0]:.2f} (start)")
    rows = {}
    for rep in range(args.repeats):
        for workers in (1, 2):
            W.shutdown()
            for b in sizes:
                for method in methods:
                    s = S.RenderSettings(method=method, samples=args.samples, threads=workers,
                                         seed=rep)
                    r = R.render(data, s, processes=True, batch_pixels=b, min_batches=1, min_jobs=1)
                    st = r.stats
                    assert st["worker_mode"] == "processes" and st["batch_pixels"] == b
                    n = st["samples_per_pixel"] * npix
                    rows.setdefault((method, b, workers), []).append(dict(
                        sps=st["samples_per_second"],
                        job=n / st["worker_job_cpu_seconds"],   # per CPU-second of a worker
                        share=st["embree_share"], load=os.getloadavg()[0]))
    W.shutdown()
    med = {k: {q: float(np.median([r[q] for r in v])) for q in v[0]} for k, v in rows.items()}
    print(f"{'method':6s} {'batch':>6s} {'1w samples/s':>12s} {'2w samples/s':>12s} "
          f"{'2w/1w':>6s} {'1w /job-cpu-s':>13s} {'2w /job-cpu-s':>13s} {'2w/1w':>6s} "
          f"{'Embree 1w':>9s} {'load':>5s}")
    for method in methods:
        for b in sizes:
            a, c = med[(method, b, 1)], med[(method, b, 2)]
            print(f"{method:6s} {b:6d} {a['sps']:12.0f} {c['sps']:12.0f} "
                  f"{c['sps'] / a['sps']:5.2f}x {a['job']:13.0f} {c['job']:13.0f} "
                  f"{c['job'] / a['job']:5.2f}x {a['share']:9.1%} {c['load']:5.2f}")
    print(f"samples/s: wall, render setup left out; /job-cpu-s: samples per CPU-second of one "
          f"worker inside its jobs; load average {os.getloadavg()[0]:.2f} (end)")


if __name__ == "__main__":
    t0 = time.time()
    main()
    print(f"({time.time() - t0:.0f} s)")
