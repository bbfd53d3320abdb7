"""Image check for a restructuring of the camera loop: this tree against
another checkout (``--start``), same scene, same seed, same settings, one
thread (no worker processes).  Prints, per method, whether the two images
are bit-identical, else the max abs and max rel difference; with 3 or more
seeds where they differ, how far apart the two trees' ``--block`` x
``--block`` block means over the seeds are, in standard errors (a change of
the last bits moves single paths; the estimate must stay the same).

    .venv/bin/python bench/check_same.py --base /work/wt-base --start DIR \\
        [--size 320x240] [--samples 4] [--methods PATH,LIGHT] [--seeds 0,1,2] [--block 8]
        [--scene now|plain]
"""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_lean  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="checkout of the commit before issue 11 "
                                                 "(only for bench_lean's scene loader)")
    ap.add_argument("--start", required=True, help="the checkout to compare against")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--methods", default="PATH,LIGHT")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--scene", default="now", choices=("now", "plain"),
                    help="now: today's default scene; plain: bench_workers' (no sun, no "
                         "texture, GLOSSY as MIRROR)")
    ap.add_argument("--block", type=int, default=8,
                    help="with 3 or more seeds and images that differ: the k x k block "
                         "means' difference against its standard error")
    args = ap.parse_args()
    W, H = (int(v) for v in args.size.split("x"))
    trees = {"start": bench_lean.load_tree(args.start, "same_start"),
             "new": bench_lean.load_tree(bench_lean.REPO, "same_new")}
    data = bench_lean.scenes(os.path.abspath(args.base), W, H)[args.scene]
    for method in args.methods.split(","):
        seen = {"start": [], "new": []}
        for seed in (int(s) for s in args.seeds.split(",")):
            img = {}
            for k, t in trees.items():
                S, R = t["settings"], t["renderer"]
                s = S.RenderSettings(method=method, samples=args.samples, threads=1, seed=seed)
                r = R.render(bench_lean.convert(data, t["scene_data"]), s, processes=False)
                img[k] = np.asarray(r.image, np.float64)
                seen[k].append(img[k])
            a, b = img["start"], img["new"]
            if np.array_equal(a, b):
                print(f"{method} seed {seed}: bit-identical ({a.shape}, mean {a.mean():.6g})")
            else:
                d = np.abs(a - b)
                rel = d / np.maximum(np.abs(a), 1e-30)
                print(f"{method} seed {seed}: DIFFERENT: max abs {d.max():.3g}, "
                      f"max rel {rel[a != 0].max() if (a != 0).any() else 0:.3g}, "
                      f"pixels differing {int((d > 0).any(axis=2).sum())}")
        n = len(seen["new"])
        k = args.block
        if n >= 3 and any(not np.array_equal(x, y) for x, y in zip(seen["start"], seen["new"])):
            # the same estimate or not: k x k block means over the seeds,
            # their difference against its standard error
            def blocks(imgs):
                x = np.array(imgs)[:, :H // k * k, :W // k * k]
                return x.reshape(n, H // k, k, W // k, k, 3).mean(axis=(2, 4))
            A, B = blocks(seen["start"]), blocks(seen["new"])
            se = np.sqrt(A.var(0, ddof=1) / n + B.var(0, ddof=1) / n)
            z = (A.mean(0) - B.mean(0)) / np.maximum(se, 1e-12)
            print(f"{method}: {k}x{k}-block means over the {n} seeds differ by at most "
                  f"{np.abs(z).max():.2f} standard errors (rms {np.sqrt((z ** 2).mean()):.2f}); "
                  f"means {np.mean(seen['start']):.6g} / {np.mean(seen['new']):.6g}")


if __name__ == "__main__":
    main()
