"""BIDIR's (and VCM's) per-core cost, this tree against another checkout, in one run.

Loads this tree's core and ``--base``'s (a checkout of another commit, e.g.
``git archive <commit> | tar -x -C /tmp/base``) into this one process
(bench_lean.load_tree) and renders, interleaved so both see the same load:
one thread, no worker processes, ``--samples`` spp, ``--repeats`` times,
medians.  Scenes: ``default`` (today's demo scene, scenekit.recipes.demo:
sun, GGX copper, textured cube) at ``--size`` and ``grid`` (bench_workers'
displaced grid of ``--big`` triangles under a sky) at ``--big-size``.

Per tree, method and scene: camera samples per CPU-second of the rendering
thread inside the batches, the share of batch time inside Embree, the ratio
to the base.  Then, at the same seed, the two trees' images compared (max
absolute and max relative difference; "identical" when bit-identical).
``--profile``: a cProfile of one render of this tree (``--profile-tree
base``: of the other) per scene and method (top functions by internal
time) instead of the timing table; ``--sections``: both trees' thread-CPU
time per step of the tracer (its own methods, the accel's, region's and
camera's queries, wrapped on the render's instances through ``prepare``).

    .venv/bin/python bench/bench_bidir_lean.py --base /tmp/base \\
        [--size 320x240] [--big-size 160x120] [--samples 4] [--repeats 3] \\
        [--methods BIDIR,VCM] [--scenes default,grid] [--profile | --sections]
"""
import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, "demo"))
sys.path.insert(0, HERE)

import bench_lean  # noqa: E402


def build_scenes(wanted, size, big_size, big):
    out = {}
    if "default" in wanted:
        import bpy
        import demo
        from scenekit import primitives, recipes
        demo.import_extension()
        from planelight.engine.export import export_scene
        scene = recipes.demo(primitives.new_scene(*size, linear=False))
        out["default"] = export_scene(bpy.context.evaluated_depsgraph_get(), scene)
    if "grid" in wanted:
        import bench_workers
        from engine.core import scene_data
        out["grid"] = bench_workers.big_scene(scene_data, big, *big_size)
    return out


SECTIONS = ("_trace_light", "_trace_camera", "_splat", "_nee", "_nee_suns", "_connect", "_merge",
            "_sun_emission", "_records", "_scatter_update")
# the accel's and camera's queries, (n, 3) rows and (3, n) lanes (whichever a tree has)
ACCEL_QUERIES = ("intersect", "intersect3", "occluded", "occluded3", "occluded3_tmax", "surface",
                 "surface3", "spawn", "spawn3")


def section_timers(times):
    """A ``prepare`` hook: the tracer's own steps and its queries of the accel,
    region and direction sampler wrapped (on this render's instances) with
    thread-CPU timers summed into ``times`` (inclusive: a step's time holds
    the queries it makes)."""
    def wrap(obj, name, label):
        f = getattr(obj, name, None)
        if f is None:
            return

        def timed(*a, **k):
            c0 = time.thread_time()
            try:
                return f(*a, **k)
            finally:
                times[label] = times.get(label, 0.0) + time.thread_time() - c0
        setattr(obj, name, timed)

    def prepare(ctx, tracer):
        # (VCM traces on per-pass copies of its tracer: its own steps are not timed)
        for name in SECTIONS if not hasattr(tracer, "_for_pass") else ():
            wrap(tracer, name, name)
        for name in ACCEL_QUERIES:
            wrap(ctx.accel, name, "accel." + name)
        wrap(tracer.region, "sample", "region.sample")
        if tracer.pdf_region is not tracer.region:
            wrap(tracer.pdf_region, "pdf", "region.pdf")
        else:
            wrap(tracer.region, "pdf", "region.pdf")
        wrap(ctx.camera, "project", "camera.project")
        wrap(ctx.camera, "project3", "camera.project3")
    return prepare


def render(tree, data, method, samples, seed, prepare=None):
    S, R = tree["settings"], tree["renderer"]
    s = S.RenderSettings(method=method, samples=samples, threads=1, seed=seed)
    tree["cpu"][0] = 0.0
    r = R.render(data, s, processes=False, prepare=prepare)
    n = r.stats["samples_per_pixel"] * data.camera.width * data.camera.height
    return r, dict(rate=n / tree["cpu"][0], share=r.stats["embree_share"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--big-size", default="160x120")
    ap.add_argument("--big", type=int, default=1_000_000)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", default="BIDIR,VCM")
    ap.add_argument("--scenes", default="default,grid")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--profile-tree", default="new", choices=("new", "base"))
    ap.add_argument("--sections", action="store_true",
                    help="per-step thread-CPU times of both trees (median of the repeats)")
    ap.add_argument("--callers", default="", help="--profile: print the callers of these functions")
    a = ap.parse_args()
    size = tuple(int(v) for v in a.size.split("x"))
    big_size = tuple(int(v) for v in a.big_size.split("x"))
    wanted = a.scenes.split(",")
    methods = a.methods.split(",")
    trees = {"base": bench_lean.load_tree(a.base, "bl_base"),
             "new": bench_lean.load_tree(REPO, "bl_new")}
    data = build_scenes(wanted, size, big_size, a.big)
    conv = {(t, sc): bench_lean.convert(data[sc], trees[t]["scene_data"])
            for t in trees for sc in data}
    load0 = os.getloadavg()
    if a.profile:
        for sc in wanted:
            for m in methods:
                tree = trees[a.profile_tree]
                render(tree, conv[(a.profile_tree, sc)], m, 1, 0)       # warm up
                # the batches run on the render's own thread: profile inside them
                R = tree["renderer"]
                timed = R._run_batch
                pr = cProfile.Profile()
                R._run_batch = lambda *x, **k: pr.runcall(timed, *x, **k)
                try:
                    _, res = render(tree, conv[(a.profile_tree, sc)], m, a.samples, 0)
                finally:
                    R._run_batch = timed
                print(f"== {a.profile_tree} {sc} {m}: {res['rate']:.0f} samples/CPU-s (profiled), "
                      f"Embree {res['share']:.1%}")
                st = pstats.Stats(pr)
                st.sort_stats("tottime").print_stats(a.top)
                st.sort_stats("cumulative").print_stats("bidir.py|vcm.py|accel.py|plane.py", a.top)
                if a.callers:
                    st.print_callers(a.callers)
        print(f"load average {load0} (start) {os.getloadavg()} (end)")
        return
    if a.sections:
        acc = {}
        for rep in range(a.repeats):
            for sc in wanted:
                for m in methods:
                    for t in trees:
                        times = {}
                        _, res = render(trees[t], conv[(t, sc)], m, a.samples, 0,
                                        prepare=section_timers(times))
                        times["batches"] = trees[t]["cpu"][0]
                        acc.setdefault((sc, m, t), []).append(times)
        print(f"load average {load0[0]:.2f} (start) {os.getloadavg()[0]:.2f} (end); "
              f"thread-CPU seconds per step (inclusive), median of {a.repeats}")
        for sc in wanted:
            for m in methods:
                keys = sorted({k for t in trees for x in acc[(sc, m, t)] for k in x},
                              key=lambda k: -np.median([x.get(k, 0) for x in acc[(sc, m, "base")]]))
                print(f"{sc} {m}: {'step':22s} {'base':>8s} {'new':>8s}")
                for k in keys:
                    v = [float(np.median([x.get(k, 0.0) for x in acc[(sc, m, t)]])) for t in trees]
                    print(f"   {k:28s} {v[0]:8.3f} {v[1]:8.3f}")
        return
    rows, images = {}, {}
    for rep in range(a.repeats):
        for sc in wanted:
            for m in methods:
                for t in trees:
                    r, res = render(trees[t], conv[(t, sc)], m, a.samples, 0)
                    rows.setdefault((sc, m, t), []).append(res)
                    if rep == 0:
                        images[(sc, m, t)] = np.asarray(r.image, np.float64)
    print(f"{os.cpu_count()} cores; {a.samples} spp, 1 thread, median of {a.repeats}; "
          f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} (start) "
          f"{os.getloadavg()[0]:.2f} (end)")
    print(f"{'scene':8s} {'method':6s} {'tree':5s} {'samples/cpu-s':>13s} {'Embree':>7s} {'vs base':>8s} "
          f"{'best':>9s} {'vs base':>8s} {'paired':>7s}")
    for (sc, m, t), v in rows.items():
        rate = float(np.median([x["rate"] for x in v]))
        share = float(np.median([x["share"] for x in v]))
        bv = rows[(sc, m, "base")]
        b = float(np.median([x["rate"] for x in bv]))
        best, bb = max(x["rate"] for x in v), max(x["rate"] for x in bv)
        # paired: the median over repeats of (this tree / base) in the same repeat
        paired = float(np.median([x["rate"] / y["rate"] for x, y in zip(v, bv)]))
        print(f"{sc:8s} {m:6s} {t:5s} {rate:13.0f} {share:7.1%} {rate / b:7.2f}x "
              f"{best:9.0f} {best / bb:7.2f}x {paired:6.2f}x")
    print("same seed, new against base:")
    for sc in wanted:
        for m in methods:
            x, y = images[(sc, m, "new")], images[(sc, m, "base")]
            d = np.abs(x - y)
            rel = d / np.maximum(np.abs(y), 1e-6)
            same = "identical" if np.array_equal(x, y) else (
                f"max |d| {d.max():.3g}, max rel {rel.max():.3g}, mean {x.mean():.6g} vs {y.mean():.6g}")
            print(f"  {sc:8s} {m:6s} {same}")


if __name__ == "__main__":
    main()
