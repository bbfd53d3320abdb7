"""Rays per camera sample, by the kind of query and the step that asks it
(issue 11: what the Embree share is made of).

Renders bench_workers' default scene (``plain``: the demo scene as the base
can render it) on one thread, no workers, and counts the rays of every
``Accel.intersect3`` / ``occluded3`` / ``occluded3_tmax`` call, keyed by the
calling step (two frames up), then divides by the camera samples.  The
counts come from the calls' own ray arrays, so they do not depend on the
machine's speed.

    .venv/bin/python bench/bench_ray_kinds.py [--methods PATH,LIGHT,BIDIR,VCM] \\
        [--scene plain|now] [--size 320x240] [--samples 8] [--no-split]
"""
import argparse
import collections
import os
import sys
import traceback

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import bench_lean  # noqa: E402
import bench_workers  # noqa: E402

QUERIES = ("intersect3", "occluded3", "occluded3_tmax")


def count_rays(accel_cls, counts):
    """Wrap the lane queries of ``accel_cls`` to add each call's rays to
    ``counts[(query, caller)]``; returns a function that undoes it."""
    saved = {q: getattr(accel_cls, q) for q in QUERIES}

    def wrapped(query, real):
        def call(self, o, d, *a, **k):
            frames = traceback.extract_stack(limit=4)[:-1]
            caller = "/".join(f.name for f in frames[-2:])
            counts[(query, caller)] += d.shape[1]
            return real(self, o, d, *a, **k)
        return call

    for q, real in saved.items():
        setattr(accel_cls, q, wrapped(q, real))
    return lambda: [setattr(accel_cls, q, real) for q, real in saved.items()]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR,VCM")
    ap.add_argument("--scene", default="plain", help="plain (bench_workers' default) or now")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--no-split", action="store_true",
                    help="glass_split off (BIDIR and VCM: one camera lane through glass)")
    args = ap.parse_args()
    W, H = (int(v) for v in args.size.split("x"))
    tree = bench_lean.load_tree(bench_lean.REPO, "rays_tree")
    data = bench_lean.default_scene(W, H)
    if args.scene == "plain":
        data, _ = bench_workers.base_compatible(data, tree["scene_data"])
    accel = sys.modules["rays_tree.accel"]
    S, R = tree["settings"], tree["renderer"]
    counts = collections.Counter()
    undo = count_rays(accel.Accel, counts)
    try:
        for method in args.methods.split(","):
            counts.clear()
            R.render(data, S.RenderSettings(method=method, samples=args.samples, threads=1,
                                            seed=0, glass_split=not args.no_split),
                     processes=False)
            n = W * H * args.samples
            split = ", glass_split off" if args.no_split else ""
            print(f"{method}: {sum(counts.values()) / n:.2f} rays per camera sample "
                  f"({args.scene}, {W}x{H}, {args.samples} spp{split})")
            for (query, caller), rays in counts.most_common():
                print(f"    {query:15s} {caller:36s} {rays / n:6.3f}")
    finally:
        undo()


if __name__ == "__main__":
    main()
