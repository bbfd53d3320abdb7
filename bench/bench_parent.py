"""What a render costs the process that starts it, and a cold worker's world
tables, against another checkout (issue 11).

1. ``blas``: the CPU that numpy's OpenBLAS helper threads spend after one
   call, for ``np.linalg.inv`` and the calls around it, and for
   ``smallmat.inverse`` (this tree).  Read from /proc/self/task (Linux): the
   helper threads' user + system time over the call and 0.3 s after it.
2. ``parent``: the parent's own user and system CPU per warm render
   (workers kept), per method, for this tree and ``--start``'s, interleaved
   (one worker; the default scene as bench_workers renders it).
3. ``tables``: in a fresh Python per tree (as a cold worker), the default
   world's LUMINANCE and PRODUCT samplers with their column guides: the
   seconds of each build, median of ``--repeats`` fresh processes.
4. ``threads``: renders on threads (the fallback, in the caller's process):
   the CPU of the threads the process had before them (OpenBLAS's helpers),
   over each render.
5. ``context``: in a fresh Python per tree and method (as a cold worker),
   the render's context and tracer (what a worker builds for each render)
   and then the column guides of its direction samplers (built on their
   first use, inside the first batch): CPU seconds of each, and the
   resident memory they add, median of ``--repeats`` fresh processes.

    .venv/bin/python bench/bench_parent.py --start /tmp/planelight-start \\
        [--skip blas,parent,tables,threads,context] [--repeats 3] [--methods PATH,LIGHT,BIDIR]
"""
import argparse
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, REPO)


def threads_cpu(tids):
    """User + system seconds of the threads ``tids`` of this process (Linux:
    /proc/self/task; a thread that has ended counts 0)."""
    tot = 0
    for t in tids:
        try:
            with open(f"/proc/self/task/{t}/stat") as f:
                parts = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        tot += int(parts[11]) + int(parts[12])
    return tot / os.sysconf("SC_CLK_TCK")


def other_threads():
    """This process's threads but the calling one."""
    me = str(threading.get_native_id())
    return [t for t in os.listdir("/proc/self/task") if t != me]


def helper_cpu():
    """User + system seconds of every thread of this process but the calling one."""
    return threads_cpu(other_threads())


def blas(repeats):
    from engine.core.smallmat import inverse
    A2 = np.array([[1.2, 0.1], [0.0, 1.5]])
    A3 = np.array([[2.0, 0.1, 0.0], [0.3, 1.5, 0.2], [0.0, 0.1, 3.0]])
    R3, v3 = np.random.default_rng(0).random((76800, 3)), np.array([0.3, 0.5, 0.2])
    calls = {"np.linalg.inv 2x2": lambda: np.linalg.inv(A2),
             "np.linalg.inv 3x3": lambda: np.linalg.inv(A3),
             "np.linalg.solve 3x3, identity": lambda: np.linalg.solve(A3, np.eye(3)),
             "np.linalg.solve 3x3, one vector": lambda: np.linalg.solve(A3, np.ones(3)),
             "np.linalg.det 3x3": lambda: np.linalg.det(A3),
             "(76800, 3) @ (3,) float64 (gemv)": lambda: R3 @ v3,
             "(76800, 3) * (3,), row sums": lambda: (R3 * v3).sum(axis=1),
             "smallmat.inverse 2x2": lambda: inverse(A2),
             "smallmat.inverse 3x3": lambda: inverse(A3)}
    print(f"\n== OpenBLAS helper threads' CPU after one call (median of {repeats}; "
          f"{len(os.listdir('/proc/self/task'))} threads in this process)")
    for name, fn in calls.items():
        got = []
        for _ in range(repeats):
            time.sleep(0.4)              # any earlier spin is over
            h0 = helper_cpu()
            fn()
            time.sleep(0.3)
            got.append(helper_cpu() - h0)
        print(f"{name:34s} {np.median(got):6.3f} s")


def parent(start, methods, repeats):
    import bench_lean
    import bench_workers
    trees = {"new": bench_lean.load_tree(REPO, "par_new")}
    if start:
        trees["start"] = bench_lean.load_tree(start, "par_start")
    data = bench_lean.default_scene(320, 240)
    scenes = {k: bench_workers.base_compatible(data, t["scene_data"])[0]
              for k, t in trees.items()}
    rows = {}
    for method in methods:
        for k, t in trees.items():           # workers started, tables cached
            S, R = t["settings"], t["renderer"]
            R.render(scenes[k], S.RenderSettings(method=method, samples=16, threads=1),
                     processes=True)
    for rep in range(repeats):
        for method in methods:
            for k, t in trees.items():
                S, R = t["settings"], t["renderer"]
                r0 = resource.getrusage(resource.RUSAGE_SELF)
                R.render(scenes[k], S.RenderSettings(method=method, samples=16, threads=1,
                                                     seed=rep), processes=True)
                r1 = resource.getrusage(resource.RUSAGE_SELF)
                rows.setdefault((method, k), []).append(
                    (r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime))
    print(f"\n== the parent's CPU per warm render (1 worker, 320x240, 16 spp, median of "
          f"{repeats}; load {os.getloadavg()[0]:.2f})")
    for (method, k), v in rows.items():
        u, s = np.median(np.array(v), axis=0)
        print(f"{method:6s} {k:5s} user {u:.3f} s  system {s:.3f} s  together {u + s:.3f} s")
    # the trees' workers: each tree keeps its own pool
    for t in trees.values():
        sys.modules[t["renderer"].__name__.rsplit(".", 1)[0] + ".workers"].shutdown()


def threads_mode(methods):
    """The CPU of the threads that existed before the renders (OpenBLAS's
    helpers, bpy's) during a render on threads (``processes=False``): the
    render's own pool threads come and go, so they are not counted."""
    import bench_lean
    import bench_workers
    from engine.core import renderer as R, scene_data, settings as S
    full = bench_lean.default_scene(320, 240)
    plain = bench_workers.base_compatible(full, scene_data)[0]
    before = other_threads()

    def cpu():
        return threads_cpu(before)

    print(f"\n== on threads (2, 320x240, 4 spp): the CPU of the {len(before)} threads this "
          f"process had before (OpenBLAS's helpers, bpy's), over the render and 0.3 s after")
    for name, sc in (("default scene", full), ("as the base renders it", plain)):
        for method in methods:
            time.sleep(0.3)
            c0 = cpu()
            R.render(sc, S.RenderSettings(method=method, samples=4, threads=2, seed=0),
                     processes=False)
            time.sleep(0.3)
            print(f"{name:23s} {method:6s} {cpu() - c0:6.3f} s")


_TABLES = """import importlib, importlib.util, os, sys, time
import numpy as np
root, env_path = sys.argv[1], sys.argv[2]
d = os.path.join(root, "engine", "core")
spec = importlib.util.spec_from_file_location("tcore", os.path.join(d, "__init__.py"),
                                              submodule_search_locations=[d])
m = importlib.util.module_from_spec(spec); sys.modules["tcore"] = m; spec.loader.exec_module(m)
E = importlib.import_module("tcore.environment"); P = importlib.import_module("tcore.plane")
sd = importlib.import_module("tcore.scene_data")
img = np.load(env_path)
env = E.Environment(sd.EnvironmentData(image=img, strength=1.0))
boxes = np.array([[[-1, -1, 0], [1, 1, 1.0]], [[2, -1, 0], [3, 0, 2.0]]])
reg = P.make_region("BOXES", np.array([[-1, -1, 0], [3, 1, 2.0]]), boxes)
out = []
for kind, area in (("LUMINANCE", None), ("PRODUCT", reg.area)):
    t0 = time.perf_counter(); s = env.sampler(kind, area); t1 = time.perf_counter()
    s.dist._guide(); t2 = time.perf_counter()
    out += [t1 - t0, t2 - t1]
if root == sys.argv[3]:     # this tree: where uniform lanes land in the column guide
    D = importlib.import_module("tcore.distribution")
    rng = np.random.default_rng(1)
    for kind, area in (("LUMINANCE", None), ("PRODUCT", reg.area)):
        d = env.sampler(kind, area).dist
        r, _ = d._row(rng.random(200000))
        j = np.minimum((rng.random(200000) * D.GUIDE_CELLS).astype(np.int64), D.GUIDE_CELLS - 1)
        code = d._guide().take(j + r * D.GUIDE_CELLS)
        out += [(code >= 0).mean(), (code < -1).mean(), (code == -1).mean()]
print(" ".join(f"{x:.4f}" for x in out))
"""


def _trees(start):
    """This tree, and ``--start``'s checkout if given, by label."""
    roots = {"new": REPO}
    if start:
        roots["start"] = os.path.abspath(start)
    return roots


def _worker_env():
    """A fresh process's environment as workers.py gives a worker's: one BLAS
    thread, no huge-page advice, the heap's top pad (workers.WORKER_TOP_PAD)."""
    from engine.core.workers import WORKER_TOP_PAD
    env = {k: v for k, v in os.environ.items()
           if not (k.startswith("MALLOC_") or k == "GLIBC_TUNABLES")}
    env.update(OPENBLAS_NUM_THREADS="1", NUMPY_MADVISE_HUGEPAGE="0",
               MALLOC_TOP_PAD_=str(WORKER_TOP_PAD))
    return env


def tables(start, repeats):
    import bench_lean
    data = bench_lean.default_scene(320, 240)
    img = np.asarray(data.environment.image, np.float32)
    roots = _trees(start)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "world.npy")
        np.save(path, img)
        env = _worker_env()
        for _ in range(repeats):
            for k, root in roots.items():
                r = subprocess.run([sys.executable, "-c", _TABLES, root, path, REPO], env=env,
                                   capture_output=True, text=True, check=True)
                rows.setdefault(k, []).append([float(x) for x in r.stdout.split()])
    print(f"\n== a cold worker's world tables ({img.shape[1]}x{img.shape[0]} map, a fresh "
          f"process each, as a worker's environment; median of {repeats})")
    print(f"{'tree':5s} {'LUMINANCE':>10s} {'its guide':>10s} {'PRODUCT':>10s} {'its guide':>10s}")
    for k, v in rows.items():
        a = np.median(np.array(v), axis=0)
        print(f"{k:5s} " + " ".join(f"{x:9.3f}s" for x in a[:4]))
        if len(a) > 4:
            for kind, f in zip(("LUMINANCE", "PRODUCT"), (a[4:7], a[7:10])):
                print(f"      {kind}: of 200k lanes (row by the marginal, a uniform column "
                      f"cell) {f[0]:.1%} in one-column cells, {f[1]:.1%} in cells of one "
                      f"boundary (one comparison), {f[2]:.1%} in wider ones (searched)")


_CONTEXT = """import importlib, importlib.util, os, pickle, sys, time
import numpy as np
root, scene_path, method, bench = sys.argv[1:5]
sys.path.insert(0, bench)
import bench_lean
t = bench_lean.load_tree(root, "ccore")
with open(scene_path, "rb") as f:
    data = bench_lean.convert(pickle.load(f), t["scene_data"])
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
class Stop(Exception):
    pass
out = []
def prepare(ctx, tracer):
    c1, m1 = time.process_time(), rss()
    samplers = [getattr(ctx, "env_sampler", None), getattr(tracer, "directions", None)]
    for sm in samplers:
        dist = getattr(sm, "dist", None)
        if dist is not None:
            dist._guide()
    out.extend([c1 - c0, time.process_time() - c1, (m1 - m0) / 2**20, (rss() - m0) / 2**20])
    raise Stop
S, R = t["settings"], t["renderer"]
s = S.RenderSettings(method=method, samples=1, threads=1, seed=0)
m0, c0 = rss(), time.process_time()
try:
    R.render(data, s, processes=False, prepare=prepare)
except Stop:
    pass
print(" ".join(f"{x:.4f}" for x in out))
"""


def context(start, methods, repeats):
    import pickle

    import bench_lean
    import bench_workers
    from engine.core import scene_data
    data, _ = bench_workers.base_compatible(bench_lean.default_scene(320, 240), scene_data)
    roots = _trees(start)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.pickle")
        with open(path, "wb") as f:
            pickle.dump(data, f)
        env = _worker_env()
        for _ in range(repeats):
            for m in methods:
                for k, root in roots.items():
                    r = subprocess.run([sys.executable, "-c", _CONTEXT, root, path, m, HERE],
                                       env=env, capture_output=True, text=True, check=True)
                    rows.setdefault((m, k), []).append([float(x) for x in r.stdout.split()])
    print(f"\n== a cold worker's render context (the default scene as bench_workers renders "
          f"it, a fresh process each, as a worker's environment; median of {repeats})")
    print(f"{'method':6s} {'tree':5s} {'context s':>10s} {'guides s':>9s} {'sum s':>7s} "
          f"{'context MB':>11s} {'with guides MB':>15s}")
    for (m, k), v in rows.items():
        a = np.median(np.array(v), axis=0)
        print(f"{m:6s} {k:5s} {a[0]:10.3f} {a[1]:9.3f} {a[0] + a[1]:7.3f} {a[2]:11.1f} "
              f"{a[3]:15.1f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", default=None, help="another checkout to compare against")
    ap.add_argument("--skip", default="", help="comma list of: blas,parent,tables,threads,"
                    "context")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR")
    args = ap.parse_args()
    skip = set(args.skip.split(","))
    if "blas" not in skip:
        blas(args.repeats)
    if "parent" not in skip:
        parent(args.start, args.methods.split(","), args.repeats)
    if "tables" not in skip:
        tables(args.start, args.repeats)
    if "threads" not in skip:
        threads_mode(args.methods.split(",") + ["VCM"])
    if "context" not in skip:
        context(args.start, args.methods.split(","), args.repeats)


if __name__ == "__main__":
    main()
