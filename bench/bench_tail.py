"""The last jobs of a render on two workers: ``workers.pick_slot`` against the
first free slot always (the policy before it), interleaved in one process
(issue 11).

Warm renders (the workers kept) of bench_workers' default scene at 2
workers; per method and policy, the median samples per second, the workers'
idle seconds at the end (``worker_tail_seconds``: each worker's wait from
its last result to the last one) and that idle time as a share of the
workers' wall time (2 x wall).  The image is the same either way (results
are summed in job order); the check below says so.

    .venv/bin/python bench/bench_tail.py [--samples 16] [--repeats 7]
        [--methods PATH,LIGHT,BIDIR,VCM]
"""
import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR,VCM")
    args = ap.parse_args()
    import bench_lean
    import bench_workers
    from engine.core import renderer as R, scene_data, settings as S, workers as W
    data = bench_workers.base_compatible(bench_lean.default_scene(320, 240), scene_data)[0]
    policies = {"pick_slot": W.pick_slot, "first free": lambda free, inflight, left: 0}
    methods = args.methods.split(",")
    rows, images = {}, {}
    for method in methods:                  # workers started, tables cached
        R.render(data, S.RenderSettings(method=method, samples=2, threads=2), processes=True)
    for rep in range(args.repeats):
        for method in methods:
            for name, fn in policies.items():
                W.pick_slot = fn
                try:
                    r = R.render(data, S.RenderSettings(method=method, samples=args.samples,
                                                        threads=2, seed=rep), processes=True)
                finally:
                    W.pick_slot = policies["pick_slot"]
                st = r.stats
                rows.setdefault((method, name), []).append(
                    (st["samples_per_second"], st["worker_tail_seconds"],
                     st["worker_tail_seconds"] / (2 * st["wall_seconds"])))
                images.setdefault((method, rep), []).append(r.image)
    same = all(np.array_equal(a, b) for a, b in images.values())
    print(f"2 workers, 320x240, {args.samples} spp, warm, median of {args.repeats} "
          f"(interleaved); load {os.getloadavg()[0]:.2f}; images the same: {same}")
    print(f"{'method':6s} {'policy':10s} {'samples/s':>10s} {'idle tail s':>11s} {'of 2 x wall':>11s}")
    for (method, name), v in rows.items():
        sps, tail, share = np.median(np.array(v), axis=0)
        print(f"{method:6s} {name:10s} {sps:10.0f} {tail:11.3f} {share:11.1%}")
    for method in methods:
        a = np.array(rows[(method, "pick_slot")])[:, 0]
        b = np.array(rows[(method, "first free")])[:, 0]
        print(f"{method}: pick_slot / first free, per repeat "
              f"{' '.join(f'{x / y:.2f}' for x, y in zip(a, b))}: median {np.median(a / b):.2f}x")


if __name__ == "__main__":
    main()
