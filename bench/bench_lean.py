"""Per-core speed of the camera side (issue 11, "lean lanes"): samples per CPU-second.

Loads several checkouts of the core in this one process (this tree, ``--base``
the commit before issue 11, optionally ``--start`` another checkout, e.g. the
commit this branch started from, exported with ``git archive``) and renders
with each, interleaved so every tree sees the same machine load: one thread,
no worker processes, ``--samples`` spp, ``--repeats`` times, medians.

Two scenes at ``--size``:
- ``then``: the default scene of the base commit (its own
  ``bench/demo_scene.py``: diffuse objects, mirror and glass balls under
  sunrise.exr), which every tree renders;
- ``now``: today's default scene (``scenekit.recipes.demo``: adds a Sun
  lamp, a GGX copper ball and an image-textured cube), which a tree without
  suns, GGX or textures cannot render; its ratio is against the base's
  ``then`` (what a user of the base got on its default scene);
- ``plain`` (only with ``--scenes``): today's default scene as the base can
  render it (``bench_workers.base_compatible``: no sun, no texture, GGX as
  mirror), the scene of ``bench_workers``' default table.

Reported per tree, method and scene: samples per CPU-second of the batches
(CPU time of the rendering thread inside ``_run_batch``, the per-core
figure), samples per CPU-second of the whole render (process CPU, with
setup), the share of batch time inside Embree, and the ratios to the base.

    .venv/bin/python bench/bench_lean.py --base /work/wt-base [--start DIR] \\
        [--size 320x240] [--samples 4] [--repeats 3] [--methods PATH,LIGHT,BIDIR]
"""
import os

# As in a render worker (worker_main.py): one BLAS thread, so a BLAS call's
# helper threads neither spin on the shared cores nor count as our CPU time.
for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import importlib.util  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, "demo"))


def load_tree(root, name):
    """The core of the checkout ``root`` as package ``name`` (engine/core or, before
    issue 11, engine/)."""
    d = os.path.join(os.path.abspath(root), "engine")
    if os.path.isdir(os.path.join(d, "core")):
        d = os.path.join(d, "core")
    spec = importlib.util.spec_from_file_location(name, os.path.join(d, "__init__.py"),
                                                  submodule_search_locations=[d])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    t = {m: importlib.import_module(f"{name}.{m}") for m in ("renderer", "settings", "scene_data")}
    t["methods"] = t["settings"].METHODS
    # per-batch CPU time of the calling thread (a bench's own instrumentation)
    R = t["renderer"]
    orig = R._run_batch
    t["cpu"] = [0.0]

    def timed(*a, **k):
        c0 = time.thread_time()
        try:
            return orig(*a, **k)
        finally:
            t["cpu"][0] += time.thread_time() - c0
    R._run_batch = timed
    return t


def convert(data, sd):
    """``data`` rebuilt with another tree's classes, keeping the fields it knows."""
    def rebuild(cls, obj):
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in dataclasses.asdict(obj).items() if k in names})
    names = {f.name for f in dataclasses.fields(sd.SceneData)}
    kw = dict(vertices=data.vertices, triangles=data.triangles, normals=data.normals,
              material=data.material, object_id=data.object_id,
              object_names=list(data.object_names),
              materials=rebuild(sd.Materials, data.materials),
              camera=rebuild(sd.CameraData, data.camera),
              environment=rebuild(sd.EnvironmentData, data.environment))
    for k in ("uvs", "textures", "suns"):
        if k in names:
            kw[k] = getattr(data, k)
    return sd.SceneData(**kw)


def default_scene(width, height):
    """Today's default scene (``scenekit.recipes.demo``), exported."""
    import bpy
    import demo
    from scenekit import primitives, recipes
    demo.import_extension()
    from planelight.engine.export import export_scene
    scene = recipes.demo(primitives.new_scene(width, height, linear=False))
    return export_scene(bpy.context.evaluated_depsgraph_get(), scene)


def scenes(base_root, width, height):
    import bpy
    out = {"now": default_scene(width, height)}
    from planelight.engine.export import export_scene
    spec = importlib.util.spec_from_file_location(
        "base_demo_scene", os.path.join(base_root, "bench", "demo_scene.py"))
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    scene = m.new_demo_scene(width, height)
    out["then"] = export_scene(bpy.context.evaluated_depsgraph_get(), scene)
    # bench_workers' default scene: today's, as the base can render it
    import bench_workers
    from engine.core import scene_data
    out["plain"] = bench_workers.base_compatible(out["now"], scene_data)[0]
    return out


def run(tree, data, method, samples, seed):
    S, R = tree["settings"], tree["renderer"]
    s = S.RenderSettings(method=method, samples=samples, threads=1, seed=seed)
    kw = {"processes": False} if "processes" in R.render.__code__.co_varnames else {}
    tree["cpu"][0] = 0.0
    c0 = time.process_time()
    r = R.render(data, s, **kw)
    cpu = time.process_time() - c0
    n = r.stats["samples_per_pixel"] * data.camera.width * data.camera.height
    return dict(batch=n / tree["cpu"][0], total=n / cpu, share=r.stats["embree_share"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="checkout of the commit before issue 11")
    ap.add_argument("--start", default=None, help="another checkout to compare (optional)")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR")
    ap.add_argument("--scenes", default="then,now", help="comma list of then, now, plain")
    args = ap.parse_args()
    W, H = (int(v) for v in args.size.split("x"))
    roots = {"base": args.base}
    if args.start:
        roots["start"] = args.start
    roots["new"] = REPO
    trees = {k: load_tree(v, f"lean_{k}") for k, v in roots.items()}
    data = scenes(os.path.abspath(args.base), W, H)
    conv = {(t, sc): convert(data[sc], trees[t]["scene_data"]) for t in trees for sc in data}
    wanted = args.scenes.split(",")
    rows = {}
    load0 = os.getloadavg()[0]
    for rep in range(args.repeats):
        for sc in wanted:
            for method in args.methods.split(","):
                for t, tree in trees.items():
                    if method not in tree["methods"] or (sc == "now" and t == "base"):
                        continue
                    rows.setdefault((sc, method, t), []).append(
                        run(tree, conv[(t, sc)], method, args.samples, rep))
    print(f"{os.cpu_count()} cores; {W}x{H}, {args.samples} spp, 1 thread, median of "
          f"{args.repeats}; load average {load0:.2f} (start) {os.getloadavg()[0]:.2f} (end)")
    print(f"{'scene':5s} {'method':6s} {'tree':5s} {'samples/cpu-s':>13s} {'(whole)':>9s} "
          f"{'Embree':>7s} {'vs base':>8s} {'best':>9s} {'vs base':>8s}")
    med = {k: {q: float(np.median([r[q] for r in v])) for q in v[0]} for k, v in rows.items()}
    best = {k: max(r["batch"] for r in v) for k, v in rows.items()}
    for (sc, method, t), m in med.items():
        ref = "then" if sc == "now" else sc          # the base's own render of the scene
        b = med.get((ref, method, "base"))
        bb = best.get((ref, method, "base"))
        ratio = f"{m['batch'] / b['batch']:7.2f}x" if b else ""
        ratio_b = f"{best[(sc, method, t)] / bb:7.2f}x" if bb else ""
        print(f"{sc:5s} {method:6s} {t:5s} {m['batch']:13.0f} {m['total']:9.0f} "
              f"{m['share']:7.1%} {ratio:>8s} {best[(sc, method, t)]:9.0f} {ratio_b:>8s}")
    print("samples/cpu-s: camera samples per CPU-second of the rendering thread inside the "
          "batches (median; best: the fastest repeat); (whole): per CPU-second of the "
          "process over the whole render, setup included")


if __name__ == "__main__":
    main()
