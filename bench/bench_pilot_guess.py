"""BIDIR's jobs run ahead of the pilot's choice (issue 11), against another
checkout, side by side in one process.

At the pilot's end the passes after it wait for its choice, and a worker
whose last pilot job is done idles until the other workers' are.  This
tree's pool gives such a worker the next job as the pilot's two-pass
choice has it (``renderer._Jobs.guess``), kept only if the three-pass choice
makes it the same job, and only where the two-pass choice's runner-up is
``bidir.GUESS_MARGIN`` times off.

1. Per scene and seed (threads, this tree): the two-pass choice (c, K, its
   margin) beside the three-pass one.
2. Warm workers, the worker count the outer loop, the two trees interleaved:
   camera samples per second (wall) at 1 and 2 workers, 2w/1w by the medians
   and per pair, and this tree's guessed jobs kept and dropped.

    .venv/bin/python bench/bench_pilot_guess.py --base /tmp/planelight-prev
        [--scenes grid,plain] [--repeats 15] [--big 1000000]

``grid``: bench_workers' 999,698-triangle grid at 160x120, 8 spp; ``plain``:
bench_workers' default scene at 320x240, 16 spp.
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
import bench_lean  # noqa: E402
import bench_workers  # noqa: E402

SPP = {"grid": 8, "plain": 16}


def scene(tree, name, big):
    if name == "grid":
        return bench_workers.big_scene(tree["scene_data"], big, 160, 120)
    data, _ = bench_workers.base_compatible(bench_lean.default_scene(320, 240),
                                            tree["scene_data"])
    return data


def choices(tree, data, spp, seeds=3):
    bidir = importlib.import_module(tree["renderer"].__name__.rsplit(".", 1)[0] + ".bidir")
    real = bidir.LightFractionPilot.end_pass
    seen = []

    def end_pass(self):
        real(self)
        if self.done == self.passes - 1:
            _, _, rep = self._decide()
            seen.append([rep["choice"], rep["camera_multiplicity"], rep["decision_margin"],
                         self.provisional is not None])
        if self.choice is not None:
            seen[-1] += [self.choice, self.report["camera_multiplicity"]]

    bidir.LightFractionPilot.end_pass = end_pass
    try:
        for seed in range(seeds):
            tree["renderer"].render(data, tree["settings"].RenderSettings(
                method="BIDIR", samples=spp, threads=1, seed=seed), processes=False)
    finally:
        bidir.LightFractionPilot.end_pass = real
    return seen


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="a checkout of the commit to compare with")
    ap.add_argument("--scenes", default="grid,plain")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--big", type=int, default=1000000)
    args = ap.parse_args()
    trees = bench_workers.base_and_new(args.base, "guess")
    for name in args.scenes.split(","):
        spp = SPP[name]
        data = {k: scene(t, name, args.big) for k, t in trees.items()}
        print(f"{name}, {spp} spp; load average {os.getloadavg()[0]:.2f}")
        print(f"  {'seed':>4s} {'2-pass c':>8s} {'K':>2s} {'margin':>7s} {'guess':>5s} "
              f"{'3-pass c':>8s} {'K':>2s}")
        for seed, (c2, k2, m, g, c3, k3) in enumerate(choices(trees["new"], data["new"], spp)):
            print(f"  {seed:4d} {c2:8.4f} {k2:2d} {m:7.2f} {'yes' if g else 'no':>5s} "
                  f"{c3:8.4f} {k3:2d}")
        res = {}
        for workers in (1, 2):
            for k, t in trees.items():        # start the workers, build their BVH (uncounted)
                t["renderer"].render(data[k], t["settings"].RenderSettings(
                    method="BIDIR", samples=spp, threads=workers, seed=99), processes=True)
            for rep in range(args.repeats):
                for k, t in trees.items():
                    st = t["renderer"].render(data[k], t["settings"].RenderSettings(
                        method="BIDIR", samples=spp, threads=workers, seed=rep),
                        processes=True).stats
                    res.setdefault((k, workers), []).append(
                        (st["samples_per_second"], *st.get("worker_guessed_jobs", (0, 0))))
            for t in trees.values():          # this worker count's pools end
                importlib.import_module(t["renderer"].__name__.rsplit(".", 1)[0]
                                        + ".workers").shutdown()
        print(f"  {'tree':5s} {'1w samples/s':>12s} {'2w samples/s':>12s} {'2w/1w':>6s} "
              f"{'pairs':>11s} {'kept':>5s} {'dropped':>7s}")
        for k in trees:
            a1, a2 = np.array(res[(k, 1)]), np.array(res[(k, 2)])
            pairs = a2[:, 0] / a1[:, 0]
            print(f"  {k:5s} {np.median(a1[:, 0]):12.0f} {np.median(a2[:, 0]):12.0f} "
                  f"{np.median(a2[:, 0]) / np.median(a1[:, 0]):6.2f} "
                  f"{pairs.min():5.2f}-{pairs.max():4.2f} {int(a2[:, 1].sum()):5d} "
                  f"{int(a2[:, 2].sum()):7d}")
        new2, base2 = np.median(np.array(res[("new", 2)])[:, 0]), \
            np.median(np.array(res[("base", 2)])[:, 0])
        print(f"  2 workers new/base {new2 / base2:.3f}x; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
