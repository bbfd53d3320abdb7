"""The cost of rendering the same scene again (issue 11): the per-render setup
of persistent workers, side by side for two checkouts of the core.

A user renders a scene many times: F12 again after a change of settings, and
the Rendered viewport restarts its render on every view change.  The workers
stay alive and keep the BVH, but each render builds a context (the
environment's tables, the plane regions, the tracer).  This bench renders the
default scene (``scenekit.recipes.demo``) ``--renders`` times per tree and
worker count, the trees interleaved render by render so both see the same
load, and reports the medians over the renders after the first (which starts
the workers): the render's setup seconds (until the first job runs), the
workers' CPU outside their jobs, samples per CPU-second of the whole render
(the parent's and the workers' CPU) and samples per second (wall).

    .venv/bin/python bench/bench_rerender.py --base DIR [--size 320x240]
        [--samples 4] [--renders 7] [--workers 1,2] [--methods PATH,BIDIR]

``--base``: another checkout (``git worktree add --detach DIR <commit>``).
"""
import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import bench_lean  # noqa: E402


def render_once(tree, data, method, workers, samples, seed):
    S, R = tree["settings"], tree["renderer"]
    s = S.RenderSettings(method=method, samples=samples, threads=workers, seed=seed)
    c0 = time.process_time()
    r = R.render(data, s, processes=True)
    st = r.stats
    cpu = time.process_time() - c0 + st.get("worker_cpu_seconds", 0.0)
    n = st["samples_per_pixel"] * data.camera.width * data.camera.height
    return dict(setup=st["setup_seconds"], sps=st["samples_per_second"],
                outside=st.get("worker_cpu_seconds", 0.0) - st.get("worker_job_cpu_seconds", 0.0),
                sps_cpu=n / max(cpu, 1e-9))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the other checkout")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--renders", type=int, default=7)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--methods", default="PATH,BIDIR")
    args = ap.parse_args()
    W, H = (int(v) for v in args.size.split("x"))
    exported = bench_lean.default_scene(W, H)
    trees = {"base": bench_lean.load_tree(args.base, "rerender_base"),
             "new": bench_lean.load_tree(bench_lean.REPO, "rerender_new")}
    data = {k: bench_lean.convert(exported, t["scene_data"]) for k, t in trees.items()}
    env = exported.environment.image
    print(f"default scene {W}x{H}, {len(exported.triangles)} triangles, map "
          f"{'none' if env is None else 'x'.join(map(str, env.shape[:2]))}, {args.samples} spp, "
          f"{args.renders} renders (medians of renders 2..); load average {os.getloadavg()[0]:.2f}")
    print(f"{'method':6s} {'w':>2s} {'tree':5s} {'setup s':>8s} {'outside jobs CPU s':>18s} "
          f"{'samples/cpu-s':>13s} {'samples/s':>10s}")
    for method in args.methods.split(","):
        for workers in (int(w) for w in args.workers.split(",")):
            rows = {k: [] for k in trees}
            for i in range(args.renders):
                for k, t in trees.items():
                    rows[k].append(render_once(t, data[k], method, workers, args.samples, i))
            med = {}
            for k in trees:
                later = rows[k][1:] or rows[k]
                med[k] = {f: float(np.median([r[f] for r in later])) for f in later[0]}
                print(f"{method:6s} {workers:2d} {k:5s} {med[k]['setup']:8.3f} "
                      f"{med[k]['outside']:18.3f} {med[k]['sps_cpu']:13.0f} {med[k]['sps']:10.0f}")
            print(f"{method:6s} {workers:2d} new/base: setup {med['new']['setup'] / med['base']['setup']:.2f}x, "
                  f"samples per CPU-s {med['new']['sps_cpu'] / med['base']['sps_cpu']:.2f}x, "
                  f"per second {med['new']['sps'] / med['base']['sps']:.2f}x")
    for t in trees.values():
        sys.modules[t["renderer"].__name__.rsplit(".", 1)[0] + ".workers"].shutdown()
    print(f"load average {os.getloadavg()[0]:.2f} (end)")


if __name__ == "__main__":
    main()
