"""Worker processes vs the commit before them, side by side in one run (issue 11).

The baseline is another checkout of the repository (``git worktree add
--detach /tmp/planelight-base <commit>``); its ``engine`` folder is loaded
under the package name ``base_core`` in this process, and this tree's as
``engine``.  For the default (demo) scene and a generated scene of
``--big`` triangles, per method and worker count (1, 2), interleaved so both
trees see the same load: camera samples per second (wall), samples per
CPU-second (this process plus the workers), rays per second and the share
of worker time inside Embree.  Then setup cost and memory per worker at 1M
and 2M triangles.  Prints the load average with every table.

``c`` is the light fraction BIDIR chose (its median over the repeats; nan
for the other methods).  Methods the base lacks get no base rows; the
``--thread-methods`` (VCM by
default, which rendered on threads only before its whole-pass worker jobs)
also get rows of this tree on threads ("thr", processes=False), so the
processes' 2w/1w stands beside the threads' in the same run.

    .venv/bin/python bench/bench_workers.py --base /tmp/planelight-base \\
        [--size 320x240] [--samples 2] [--repeats 2] [--big 1000000] \\
        [--methods PATH,LIGHT,BIDIR,VCM] [--thread-methods VCM] [--no-split] [--warm] \\
        [--ceiling]

Every render of this tree is a cold one by default (the worker count
alternates, so the workers restart: start, geometry, BVH and the world's tables
are in its CPU time).  ``--warm`` keeps them alive, as between a user's
renders of one scene: the worker count is the outer loop and one uncounted
render per method comes first; the base renders as always (it builds its BVH
and tables every render).

``--ceiling`` (cold only): after each repeat's pair of renders of a method,
one process of a compute-only numpy kernel alone and then two at once, and
the two processes' speed-up (``spin_ceiling``): what the machine gave any two
processes at that moment, printed beside the renders' 2w/1w and their ratio.

``--no-split``: this tree renders with ``glass_split=False`` (Fresnel
splitting off), so that on the default scene's glass sphere both trees do
the same work per sample.  ``--bidir-fraction C``: this tree's BIDIR with
the light fraction fixed at C (no pilot, so no barrier after its passes).
"""
import argparse
import importlib.util
import os
import resource
import sys
import time
from dataclasses import asdict

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, "demo"))


def load_tree(engine_dir, name):
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(engine_dir, "__init__.py"), submodule_search_locations=[engine_dir])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return {m: importlib.import_module(f"{name}.{m}") for m in ("renderer", "settings",
                                                               "scene_data")}


def base_and_new(base_root, prefix):
    """{"base": the core of the checkout ``base_root``, "new": this tree's},
    loaded side by side under names starting with ``prefix``."""
    return {"base": load_tree(os.path.join(os.path.abspath(base_root), "engine", "core"),
                              f"{prefix}_base"),
            "new": load_tree(os.path.join(REPO, "engine", "core"), f"{prefix}_new")}


def _known(cls, d):
    """The fields of ``d`` that ``cls`` has (an older tree lacks newer ones); dropped
    fields must hold nothing (None), or the two trees would render different scenes."""
    from dataclasses import fields
    names = {f.name for f in fields(cls)}
    extra = {k: v for k, v in d.items() if k not in names and v is not None}
    if extra:
        raise ValueError(f"{cls.__name__} of the other tree lacks {sorted(extra)}")
    return {k: v for k, v in d.items() if k in names}


def convert(data, sd):
    """A SceneData rebuilt with another tree's classes."""
    return sd.SceneData(vertices=data.vertices, triangles=data.triangles, normals=data.normals,
                        material=data.material, object_id=data.object_id,
                        object_names=list(data.object_names),
                        materials=sd.Materials(**_known(sd.Materials, asdict(data.materials))),
                        camera=sd.CameraData(**_known(sd.CameraData, asdict(data.camera))),
                        environment=sd.EnvironmentData(**_known(sd.EnvironmentData,
                                                                asdict(data.environment))))


def base_compatible(data, sd):
    """The scene in ``sd``'s classes with only what the base tree renders: no Sun
    lamps, no image textures (their materials keep the socket's colour), rough
    GLOSSY as MIRROR.  Both trees render this same scene side by side."""
    m = data.materials
    kind = np.asarray(m.kind).copy()
    changed = []
    if (kind == 3).any():
        changed.append(f"{int((kind == 3).sum())} GLOSSY as MIRROR")
        kind[kind == 3] = 1
    if getattr(data, "textures", None):
        changed.append(f"{len(data.textures)} texture(s) dropped")
    if getattr(data, "suns", None):
        changed.append(f"{len(data.suns)} sun(s) dropped")
    mats = sd.Materials(kind=kind, color=m.color, ior=m.ior, names=list(m.names))
    out = sd.SceneData(vertices=data.vertices, triangles=data.triangles, normals=data.normals,
                       material=data.material, object_id=data.object_id,
                       object_names=list(data.object_names), materials=mats,
                       camera=sd.CameraData(**_known(sd.CameraData, asdict(data.camera))),
                       environment=sd.EnvironmentData(**_known(sd.EnvironmentData,
                                                               asdict(data.environment))))
    return out, changed


def tests_scenes():
    """tests/scenes.py (the tests' array-built scenes) as the module
    ``tests_scenes``, loaded by its path: bench/ has a scenes.py of its own,
    so ``import scenes`` depends on the order of sys.path."""
    mod = sys.modules.get("tests_scenes")
    if mod is None:
        spec = importlib.util.spec_from_file_location(
            "tests_scenes", os.path.join(REPO, "tests", "scenes.py"))
        mod = importlib.util.module_from_spec(spec)
        sys.modules["tests_scenes"] = mod
        spec.loader.exec_module(mod)
    return mod


def big_scene(sd, n_tris, width, height):
    """A displaced grid of about n_tris triangles under a sky, seen from above at an angle."""
    k = int(np.sqrt(n_tris / 2))
    x, y = np.meshgrid(np.linspace(-5, 5, k + 1), np.linspace(-5, 5, k + 1), indexing="ij")
    z = 0.3 * np.sin(3 * x) * np.cos(2 * y)
    V = np.stack([x, y, z], -1).reshape(-1, 3).astype(np.float32)
    i = np.arange(k)[:, None] * (k + 1) + np.arange(k)[None, :]
    a, b, c, d = i, i + 1, i + k + 1, i + k + 2
    F = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3),
                        np.stack([b, c, d], -1).reshape(-1, 3)]).astype(np.int32)
    p = V[F].astype(np.float64)
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    N = np.repeat(ng[:, None, :], 3, axis=1).astype(np.float32)
    look_at = tests_scenes().look_at
    cam = look_at((6, -8, 6), (0, 0, 0), width=width, height=height)
    return sd.SceneData(vertices=V, triangles=F, normals=N, material=np.zeros(len(F), np.int32),
                        object_id=np.zeros(len(F), np.int32), object_names=["grid"],
                        materials=sd.Materials.default_gray(), camera=cam,
                        environment=sd.EnvironmentData(color=np.array([0.8, 0.9, 1.0])))


def cpu_children():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# The machine's own ceiling for 2w/1w (--ceiling): a compute-only numpy loop
# on an L2-resident array (no memory traffic, no pipes, no Python between
# steps beyond the loop), run by one process alone and then by two at once
# (both start their loop at one agreed instant).  Its 2-process speed-up is
# what any two workers could get from the machine at that moment.
_SPIN = """import sys, time
import numpy as np
a = np.random.default_rng(0).random(65536).astype(np.float32)
b = np.empty_like(a)
t_go = float(sys.argv[1])
while time.time() < t_go:
    time.sleep(0.001)
t0 = time.perf_counter()
for _ in range(int(sys.argv[2])):
    np.multiply(a, 1.0001, out=b)
    b += a
print(time.perf_counter() - t0)
"""
SPIN_STEPS = 50_000     # about 0.7 s of one process here


def spin_ceiling(steps=SPIN_STEPS):
    """(alone s, the pair's slower s, 2 x alone / pair): one kernel process
    alone, then two started together."""
    import subprocess

    def run(k):
        go = time.time() + 0.6           # after both interpreters have imported numpy
        ps = [subprocess.Popen([sys.executable, "-c", _SPIN, repr(go), str(steps)],
                               stdout=subprocess.PIPE, text=True) for _ in range(k)]
        return [float(p.communicate()[0]) for p in ps]

    alone = run(1)[0]
    pair = max(run(2))
    return alone, pair, 2.0 * alone / pair


CEILING = False         # --ceiling: the kernel's pair after every repeat (cold)


WARM = False            # --warm: workers kept alive, a render to warm them up first
EXTRA = None            # --no-split: this tree's settings without Fresnel splitting
NEW_SETTINGS = None     # this tree's settings module (the base has no glass_split)


def run(tree, data, method, workers, samples, seed, processes):
    R, S = tree["renderer"], tree["settings"]
    extra = {} if EXTRA is None or tree["settings"] is not NEW_SETTINGS else EXTRA
    s = S.RenderSettings(method=method, samples=samples, threads=workers, seed=seed, **extra)
    kw = {} if processes is None else {"processes": processes}
    c0 = time.process_time()
    r = R.render(data, s, **kw)
    parent_cpu = time.process_time() - c0
    st = r.stats
    cpu = parent_cpu           # threads: the workers' CPU is this process's (parent_cpu)
    if st.get("worker_mode") == "processes":
        cpu += st.get("worker_cpu_seconds", 0.0)
    spp = st["samples_per_pixel"] * data.camera.width * data.camera.height
    # new: samples per CPU-second of the workers inside their jobs (without any
    # setup): the same per worker at 1 and 2 workers when nothing is lost to
    # contention, whatever else the machine runs (base, threads: n/a)
    job = st.get("worker_job_cpu_seconds") if st.get("worker_mode") == "processes" else None
    return dict(sps=st["samples_per_second"], sps_cpu=spp / max(cpu, 1e-9),
                sps_job=spp / job if job else float("nan"),
                rps=st["rays_per_second"], share=st["embree_share"], wall=st["wall_seconds"],
                parent_cpu=parent_cpu,
                setup=st["setup_seconds"],
                c=float(st.get("bidir_light_fraction", float("nan"))))   # BIDIR's light fraction


def table(label, trees, scenes, methods, samples, repeats, thread_methods=()):
    print(f"\n== {label}: load average {os.getloadavg()[0]:.2f} (start)")
    print(f"{'tree':5s} {'method':6s} {'w':>2s} {'samples/s':>10s} {'samples/cpu-s':>13s} "
          f"{'/job-cpu-s':>10s} {'rays/s':>10s} {'Embree':>7s} {'wall s':>7s} {'setup s':>7s} "
          f"{'c':>5s} {'parent CPU s':>12s}")
    rows = {}

    def one(rep, method, workers):
        for name, tree in trees.items():
            if method not in getattr(tree["settings"], "METHODS", (method,)):
                continue                 # the base predates this method
            r = run(tree, scenes[name], method, workers, samples, rep,
                    True if name == "new" else None)
            rows.setdefault((name, method, workers), []).append(r)
        if method in thread_methods:     # this tree on threads, the same load
            r = run(trees["new"], scenes["new"], method, workers, samples, rep, False)
            rows.setdefault(("thr", method, workers), []).append(r)

    if WARM:
        # workers kept alive between renders (as for a user's next F12): the
        # worker count is the outer loop, and one render per method before the
        # counted ones starts the workers and fills their caches (not counted)
        for workers in (1, 2):
            for method in methods:
                run(trees["new"], scenes["new"], method, workers, samples, 99, True)
            for rep in range(repeats):
                for method in methods:
                    one(rep, method, workers)
    else:
        # a new worker count restarts the workers: every render of this tree on
        # processes is a cold one (start, geometry, BVH, the world's tables)
        for rep in range(repeats):
            for method in methods:
                for workers in (1, 2):
                    one(rep, method, workers)
                if CEILING:
                    rows.setdefault(("ceiling", method), []).append(spin_ceiling())
    # 2w/1w of each repeat's pair of renders (cold: one right after the
    # other), so a drift of the machine's speed between repeats cancels
    pairs = {m: [b["sps"] / a["sps"] for a, b in zip(rows[("new", m, 1)], rows[("new", m, 2)])]
             for m in methods if ("new", m, 1) in rows}
    ceiling = {m: rows.pop(("ceiling", m)) for m in methods if ("ceiling", m) in rows}
    for (name, method, workers), rs in rows.items():
        med = {k: float(np.median([r[k] for r in rs])) for k in rs[0]}
        rows[(name, method, workers)] = med
        print(f"{name:5s} {method:6s} {workers:2d} {med['sps']:10.0f} {med['sps_cpu']:13.0f} "
              f"{med['sps_job']:10.0f} {med['rps']:10.0f} {med['share']:7.1%} {med['wall']:7.2f} {med['setup']:7.2f} "
              f"{med['c']:5.2f} {med['parent_cpu']:12.3f}")
    for method in methods:
        n1, n2 = rows[("new", method, 1)], rows[("new", method, 2)]
        if ("thr", method, 1) in rows:
            t1, t2 = rows[("thr", method, 1)], rows[("thr", method, 2)]
            print(f"{method}: threads 2/1 {t2['sps'] / t1['sps']:.2f}x; 2 workers / 2 threads "
                  f"{n2['sps'] / t2['sps']:.2f}x; 1 worker / 1 thread {n1['sps'] / t1['sps']:.2f}x "
                  f"(wall); per CPU-s processes / threads {n2['sps_cpu'] / t2['sps_cpu']:.2f}x (2), "
                  f"{n1['sps_cpu'] / t1['sps_cpu']:.2f}x (1)")
        if ("base", method, 1) not in rows:
            print(f"{method}: new 2w/1w {n2['sps'] / n1['sps']:.2f}x (not in the base); "
                  f"per worker job-CPU 2w/1w {n2['sps_job'] / n1['sps_job']:.2f}x")
            continue
        b1, b2 = rows[("base", method, 1)], rows[("base", method, 2)]
        print(f"{method}: new 2w/1w {n2['sps'] / n1['sps']:.2f}x (base {b2['sps'] / b1['sps']:.2f}x); "
              f"per CPU-s new/base {n1['sps_cpu'] / b1['sps_cpu']:.2f}x; "
              f"2 workers new/base {n2['sps'] / b2['sps']:.2f}x; "
              f"per worker job-CPU 2w/1w {n2['sps_job'] / n1['sps_job']:.2f}x")
    for method, q in pairs.items():
        print(f"{method}: 2w/1w per repeat {' '.join(f'{x:.2f}' for x in q)}: median "
              f"{np.median(q):.2f}x" + ("" if not WARM else
                                        " (warm: the 1-worker renders all come first)"))
    for method, cs in ceiling.items():
        c = [x[2] for x in cs]
        q = pairs[method]
        print(f"{method}: machine ceiling (a compute-only kernel, 2 processes against 1, right "
              f"after each pair) {' '.join(f'{x:.2f}' for x in c)}: median {np.median(c):.2f}x "
              f"(alone {np.median([x[0] for x in cs]):.2f} s, pair's slower "
              f"{np.median([x[1] for x in cs]):.2f} s); 2w/1w / ceiling per repeat "
              f"{' '.join(f'{a / b:.2f}' for a, b in zip(q, c))}: median "
              f"{np.median([a / b for a, b in zip(q, c)]):.2f}")
    print(f"   load average {os.getloadavg()[0]:.2f} (end)")


def setup_costs(new, sizes, width, height):
    from engine.core import workers as W
    print(f"\n== setup and memory per worker: load average {os.getloadavg()[0]:.2f}")
    print(f"{'triangles':>10s} {'w':>2s} {'start s':>8s} {'handover s':>10s} {'copy s':>7s} "
          f"{'BVH s':>6s} {'RSS MB':>7s} {'render setup s':>14s} {'parent CPU s':>12s}")
    for n in sizes:
        sc = big_scene(new["scene_data"], n, width, height)
        for workers in (1, 2):
            W.shutdown()
            r = run(new, sc, "PATH", workers, 1, 0, True)
            st = W._POOL.setup
            print(f"{len(sc.triangles):10d} {workers:2d} {max(x['start'] for x in st):8.2f} "
                  f"{max(x['handover'] for x in st):10.2f} {max(x['geometry'] for x in st):7.2f} "
                  f"{max(x['bvh'] for x in st):6.2f} {max(x['rss'] for x in st) / 2**20:7.0f} "
                  f"{r['setup']:14.2f} {r['parent_cpu']:12.2f}   (load {os.getloadavg()[0]:.2f})")
    W.shutdown()


def batch_sweep(new, data, methods, sizes, samples, repeats):
    """Samples per CPU-second of ONE worker against the batch size: each render
    uses one size for every batch (min_batches=1, min_jobs=1; the image a multiple of every
    size), and the CPU counted is the worker's inside its jobs (the per-render
    setup left out).  Also the longest batch's wall time (Esc granularity)
    and the peak resident memory of the worker (a fresh one per render)."""
    from engine.core import workers as W
    R, S = new["renderer"], new["settings"]
    npix = data.camera.width * data.camera.height
    print(f"\n== batch sweep, 1 worker, default scene {data.camera.width}x{data.camera.height}, "
          f"{samples} spp, median of {repeats}: load average {os.getloadavg()[0]:.2f} (start)")
    print(f"{'method':6s} {'batch':>6s} {'samples/cpu-s':>13s} {'rays/cpu-s':>11s} "
          f"{'Embree':>7s} {'max batch s':>11s} {'peak RSS MB':>11s}")
    rows = {}
    for rep in range(repeats):
        for method in methods:
            for b in sizes:           # interleaved: every size sees the same load
                s = S.RenderSettings(method=method, samples=samples, threads=1, seed=rep)
                W.shutdown()          # a fresh worker: its peak memory is this render's
                r = R.render(data, s, processes=True, batch_pixels=b, min_batches=1, min_jobs=1)
                st = r.stats
                assert st["worker_mode"] == "processes" and st["batch_pixels"] == b
                cpu = st["worker_job_cpu_seconds"]
                rows.setdefault((method, b), []).append(
                    (st["samples_per_pixel"] * npix / cpu, st["rays"] / cpu, st["embree_share"],
                     st["batch_seconds_max"], worker_peak_rss()))
    for (method, b), vals in rows.items():
        sps, rps, share, dt, rss = np.median(np.array(vals), axis=0)
        print(f"{method:6s} {b:6d} {sps:13.0f} {rps:11.0f} {share:7.1%} {dt:11.2f} {rss:11.0f}")
    print(f"   load average {os.getloadavg()[0]:.2f} (end)")


def worker_peak_rss():
    """Peak resident memory of the shared pool's workers (Linux /proc), in MB."""
    from engine.core import workers as W
    out = []
    for p in (W._POOL.procs if W._POOL is not None else []):
        try:
            with open(f"/proc/{p.pid}/status") as f:
                out += [int(line.split()[1]) / 1024 for line in f if line.startswith("VmHWM")]
        except OSError:
            pass
    return max(out) if out else 0.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--big-size", default="160x120")
    ap.add_argument("--samples", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--big", type=int, default=1_000_000)
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR,VCM")
    ap.add_argument("--no-split", action="store_true",
                    help="this tree with glass_split=False (one glass lobe drawn, as in the "
                         "base): the same work per sample on the default scene's glass sphere")
    ap.add_argument("--bidir-fraction", type=float, default=None,
                    help="this tree's BIDIR light fraction fixed (no pilot and its barrier)")
    ap.add_argument("--warm", action="store_true",
                    help="keep the workers alive between renders (the worker count as the "
                         "outer loop, one uncounted render per method first): a user's next "
                         "render of the same scene, where the default restarts them every render")
    ap.add_argument("--ceiling", action="store_true",
                    help="after every cold pair of renders, the machine's own 2-process "
                         "speed-up on a compute-only kernel (spin_ceiling), beside 2w/1w")
    ap.add_argument("--thread-methods", default="VCM",
                    help="methods also rendered by this tree on threads (comma list, or '')")
    ap.add_argument("--skip", default="", help="comma list of: default,big,setup,sweep")
    ap.add_argument("--sweep-size", default="256x256",
                    help="image of the batch sweep (a multiple of every batch size)")
    ap.add_argument("--sweep-batches", default="1024,2048,4096,8192,16384,32768,65536")
    ap.add_argument("--sweep-samples", type=int, default=2)
    ap.add_argument("--base", default=None, help="checkout of the commit before the workers "
                    "(needed unless only the sweep runs)")
    args = ap.parse_args()
    W_, H_ = (int(v) for v in args.size.split("x"))
    bw, bh = (int(v) for v in args.big_size.split("x"))
    methods = args.methods.split(",")
    skip = set(args.skip.split(","))
    thread_methods = set(filter(None, args.thread_methods.split(",")))

    new = {m: importlib.import_module(f"engine.core.{m}") for m in ("renderer", "settings", "scene_data")}
    global EXTRA, NEW_SETTINGS, WARM, CEILING
    NEW_SETTINGS = new["settings"]
    WARM = args.warm
    CEILING = args.ceiling and not args.warm
    if args.no_split or args.bidir_fraction is not None:
        EXTRA = {}
        if args.no_split:
            EXTRA["glass_split"] = False
        if args.bidir_fraction is not None:
            EXTRA["bidir_light_fraction"] = args.bidir_fraction
    print(f"{os.cpu_count()} cores; base {args.base}")

    if "sweep" not in skip:
        import bpy
        import demo
        from scenekit import primitives, recipes
        demo.import_extension()
        from planelight.engine.export import export_scene
        sw, sh = (int(v) for v in args.sweep_size.split("x"))
        scene = recipes.demo(primitives.new_scene(sw, sh, linear=False))
        data = export_scene(bpy.context.evaluated_depsgraph_get(), scene)   # all of it
        batch_sweep(new, data, methods, [int(v) for v in args.sweep_batches.split(",")],
                    args.sweep_samples, args.repeats)
    if args.base is None:
        return
    base_engine = os.path.join(os.path.abspath(args.base), "engine")
    if os.path.isdir(os.path.join(base_engine, "core")):     # the core's own package (issue 11)
        base_engine = os.path.join(base_engine, "core")
    base = load_tree(base_engine, "base_core")
    if "default" not in skip:
        import bpy
        import demo
        from scenekit import primitives, recipes
        demo.import_extension()
        from planelight.engine.export import export_scene
        scene = recipes.demo(primitives.new_scene(W_, H_, linear=False))
        data = export_scene(bpy.context.evaluated_depsgraph_get(), scene)
        plain, changed = base_compatible(data, new["scene_data"])
        print(f"side by side: the default scene as the base can render it ({', '.join(changed)})")
        scenes = {"new": plain, "base": convert(plain, base["scene_data"])}
        table(f"default scene, {len(data.triangles)} triangles, {W_}x{H_}, {args.samples} spp",
              {"new": new, "base": base}, scenes, methods, args.samples, args.repeats,
              thread_methods)
    if "big" not in skip:
        sc = big_scene(new["scene_data"], args.big, bw, bh)
        scenes = {"new": sc, "base": convert(sc, base["scene_data"])}
        table(f"grid scene, {len(sc.triangles)} triangles, {bw}x{bh}, {args.samples} spp",
              {"new": new, "base": base}, scenes, methods, args.samples, args.repeats,
              thread_methods)
    if "setup" not in skip:
        setup_costs(new, [1_000_000, 2_000_000], bw, bh)


if __name__ == "__main__":
    main()
