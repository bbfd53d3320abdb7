"""Samples per CPU-second of one thread, this tree against a baseline, in one run (issue 11, "lean lanes").

Both trees are loaded in this process (the baseline's core under the name
``base_core``, as bench_workers.py does); each render runs on one thread in
this process (``processes=False`` where the tree knows it), and its cost is
``time.process_time()`` around ``render``, so other users of the machine do
not count.  The rate is the marginal one: a render of ``--samples`` passes
minus a render of one pass, so setup (BVH, tables, tracer construction)
cancels; the setup is reported beside it.  Renders are interleaved (base, new, base, new, ...) so both trees
see the same load; the table gives medians over the repeats, and the ratios
new / base per method and each method's cost per sample relative to PATH.

    .venv/bin/python bench/bench_lean.py --base /work/wt-base \\
        [--size 320x240] [--samples 4] [--repeats 5] \\
        [--methods PATH,LIGHT,BIDIR,VCM]

The demo scene is built and exported through bpy (scenekit.recipes.demo).
"""
import os

# As in a render worker (worker_main.py): one BLAS thread, so a BLAS call's
# helper threads neither spin on the shared cores nor count as our CPU time.
for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import importlib  # noqa: E402
import inspect  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(REPO, "demo"))

from bench_workers import load_tree      # noqa: E402


def _rebuild(obj, cls):
    """``obj`` (a dataclass) as ``cls``, keeping only the fields ``cls`` has."""
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name in names})


def convert(data, sd):
    """A SceneData rebuilt with another tree's classes (fields it lacks dropped)."""
    kw = {}
    for f in dataclasses.fields(sd.SceneData):
        if not hasattr(data, f.name):
            continue
        v = getattr(data, f.name)
        sub = {"materials": sd.Materials, "camera": sd.CameraData, "environment": sd.EnvironmentData}
        kw[f.name] = _rebuild(v, sub[f.name]) if f.name in sub else v
    return sd.SceneData(**kw)


def demo_scene(size):
    import bpy
    import demo
    from scenekit import primitives, recipes
    demo.import_extension()
    from planelight.engine.export import export_scene
    w, h = size
    scene = recipes.demo(primitives.new_scene(w, h, linear=False))
    return export_scene(bpy.context.evaluated_depsgraph_get(), scene)


def run(tree, data, method, samples, seed, new):
    """CPU seconds of one render on one thread, and the samples it made."""
    R, S = tree["renderer"], tree["settings"]
    s = S.RenderSettings(method=method, samples=samples, threads=1, seed=seed)
    # threads in this process: the tree's own worker processes would run the
    # batches out of this process's CPU clock
    kw = {"processes": False} if "processes" in inspect.signature(R.render).parameters else {}
    c0 = time.process_time()
    r = R.render(data, s, **kw)
    cpu = time.process_time() - c0
    return cpu, r.stats["samples_per_pixel"] * data.camera.width * data.camera.height


def marginal(tree, data, method, samples, seed, new):
    """Samples per CPU-second of the passes after the first (a render of
    ``samples`` minus one of 1 sample: the setup, BVH, tables and tracer
    construction cancel), and the setup's CPU seconds."""
    c1, n1 = run(tree, data, method, 1, seed, new)
    cs, ns = run(tree, data, method, samples, seed, new)
    per = (cs - c1) / max(ns - n1, 1)
    return 1.0 / max(per, 1e-12), max(c1 - per * n1, 0.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR,VCM")
    args = ap.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    methods = args.methods.split(",")

    new = {m: importlib.import_module(f"engine.core.{m}") for m in ("renderer", "settings", "scene_data")}
    base_engine = os.path.join(os.path.abspath(args.base), "engine")
    if os.path.isdir(os.path.join(base_engine, "core")):
        base_engine = os.path.join(base_engine, "core")
    base = load_tree(base_engine, "base_core")
    base_methods = set(getattr(base["settings"], "METHODS", ("PATH", "LIGHT")))

    data = demo_scene(size)
    scenes = {"new": convert(data, new["scene_data"]), "base": convert(data, base["scene_data"])}
    trees = {"new": new, "base": base}
    for name, tree in trees.items():                 # warm up (imports, first BVH build)
        run(tree, scenes[name], "PATH", 1, 0, name == "new")
    if args.samples < 2:
        raise SystemExit("--samples must be at least 2 (the first pass is subtracted)")

    print(f"{len(data.triangles)} triangles, {data.camera.width}x{data.camera.height}, "
          f"{args.samples} spp, {args.repeats} repeats, 1 thread; load average "
          f"{os.getloadavg()[0]:.2f} (start)")
    rows = {}
    for rep in range(args.repeats):
        for method in methods:
            for name in ("base", "new"):
                if name == "base" and method not in base_methods:
                    continue
                rows.setdefault((name, method), []).append(
                    marginal(trees[name], scenes[name], method, args.samples, rep, name == "new"))
    med = {k: float(np.median([r[0] for r in v])) for k, v in rows.items()}
    setup = {k: float(np.median([r[1] for r in v])) for k, v in rows.items()}
    print("samples per CPU-second of the passes after the first (median, min, max over the "
          "repeats); setup: CPU seconds of the first render's setup")
    print(f"{'tree':5s} {'method':6s} {'samples/cpu-s':>13s} {'min':>8s} {'max':>8s} {'cost/PATH':>9s} "
          f"{'setup s':>8s}")
    for (name, method), v in sorted(rows.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        rel = med[(name, "PATH")] / med[(name, method)] if (name, "PATH") in med else float("nan")
        sps = [r[0] for r in v]
        print(f"{name:5s} {method:6s} {med[(name, method)]:13.0f} {min(sps):8.0f} {max(sps):8.0f} "
              f"{rel:9.2f} {setup[(name, method)]:8.2f}")
    for method in methods:
        if ("base", method) in med:
            print(f"{method}: new / base per CPU-s {med[('new', method)] / med[('base', method)]:.2f}x")
    print(f"load average {os.getloadavg()[0]:.2f} (end)")


if __name__ == "__main__":
    main()
