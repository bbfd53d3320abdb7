"""This tree against another checkout on worker processes (issue 11), side by
side in one process: per method, samples per second (wall), samples per
job-CPU-second of the workers and Embree's share of their job time, at 1 or
2 warm workers, the trees interleaved within each repeat so both see the
same load; medians and the per-repeat ratios.  Then, at one seed, whether
the two trees' images are identical.

    .venv/bin/python bench/bench_workers_ab.py --base /tmp/planelight-prev
        [--scene plain] [--methods PATH,LIGHT,BIDIR,VCM] [--workers 2]
        [--samples 16] [--repeats 7]

``plain``: bench_workers' default scene at 320x240 (as the issue's base can
render it); ``grid``: its 999,698-triangle grid at 160x120.
"""
import argparse
import importlib
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)
import bench_workers  # noqa: E402
from bench_pilot_guess import scene  # noqa: E402   (plain or grid, for one tree)


def render(tree, data, method, samples, workers, seed):
    return tree["renderer"].render(data, tree["settings"].RenderSettings(
        method=method, samples=samples, threads=workers, seed=seed), processes=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="a checkout of the commit to compare with")
    ap.add_argument("--scene", default="plain", choices=("plain", "grid"))
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR,VCM")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--big", type=int, default=1000000)
    args = ap.parse_args()
    trees = bench_workers.base_and_new(args.base, "ab")
    data = {k: scene(t, args.scene, args.big) for k, t in trees.items()}
    print(f"{args.scene}, {args.samples} spp, {args.workers} warm worker(s), "
          f"{args.repeats} repeats; load average {os.getloadavg()[0]:.2f} (start)")
    print(f"  {'method':6s} {'tree':5s} {'samples/s':>10s} {'/job-cpu-s':>10s} {'Embree':>7s} "
          f"{'new/base':>8s} {'pairs':>11s} {'image':>10s}")
    for method in args.methods.split(","):
        res = {}
        for k, t in trees.items():        # start the workers, build their BVH (uncounted)
            render(t, data[k], method, args.samples, args.workers, 99)
        for rep in range(args.repeats):
            for k, t in trees.items():
                st = render(t, data[k], method, args.samples, args.workers, rep).stats
                n = st["samples_per_pixel"] * data[k].camera.width * data[k].camera.height
                res.setdefault(k, []).append((st["samples_per_second"],
                                              n / max(st["worker_job_cpu_seconds"], 1e-9),
                                              st["embree_share"]))
        img = {k: render(t, data[k], method, args.samples, args.workers, 7).image
               for k, t in trees.items()}
        same = "identical" if np.array_equal(img["base"], img["new"]) else \
            f"max {np.abs(img['base'] - img['new']).max():.2e}"
        a = {k: np.array(v) for k, v in res.items()}
        for k in trees:
            m = np.median(a[k], axis=0)
            ratio = m[0] / np.median(a["base"][:, 0])
            pairs = a[k][:, 0] / a["base"][:, 0]
            print(f"  {method:6s} {k:5s} {m[0]:10.0f} {m[1]:10.0f} {m[2]:7.1%} {ratio:8.3f} "
                  f"{pairs.min():5.2f}-{pairs.max():4.2f} {same if k == 'new' else '':>10s}")
        for t in trees.values():          # this method's pools end (the next starts afresh)
            importlib.import_module(t["renderer"].__name__.rsplit(".", 1)[0]
                                    + ".workers").shutdown()
    print(f"load average {os.getloadavg()[0]:.2f} (end)")


if __name__ == "__main__":
    main()
