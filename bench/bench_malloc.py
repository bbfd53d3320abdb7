"""A worker's batches with and without glibc's heap top pad (issue 11): in a
fresh Python per run, as a worker runs them (one thread, NUMPY_MADVISE_HUGEPAGE=0),
``--batches`` batches of one pass of the default scene as bench_workers
renders it (after ``--warm`` batches), with MALLOC_TOP_PAD_ unset ("none":
glibc trims the free top of its heap past a dynamic threshold and faults it in
again) or set to ``--pad`` bytes ("pad": workers.WORKER_TOP_PAD, what
workers.py gives its workers).  Per method and setting: the median CPU
seconds of a batch, its minor page faults and system seconds, the
process's resident memory at the end, and the first batch's CPU seconds
and faults (a fresh heap grows, the direction tables' guides are built);
runs interleaved, median of ``--repeats``.  ``--extra "K=V ..."``: a third setting ("extra") with those
malloc variables instead (e.g. ``MALLOC_TRIM_THRESHOLD_=1073741824``).

    .venv/bin/python bench/bench_malloc.py [--methods PATH,LIGHT,BIDIR,VCM]
        [--repeats 3] [--batches 6] [--warm 3] [--pad BYTES] [--extra "K=V ..."]
"""
import argparse
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)

_RUN = """import os, pickle, resource, sys, time
import numpy as np
repo, scene_path, method, warm, batches = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
sys.path.insert(0, repo)
from engine.core import renderer, settings
with open(scene_path, "rb") as f:
    data = pickle.load(f)
class Stop(Exception):
    pass
rows, first = [], []
def prepare(ctx, tracer):
    pix = np.arange(ctx.camera.num_pixels)
    for k in range(1, warm + batches + 1):
        r0, c0 = resource.getrusage(resource.RUSAGE_SELF), time.process_time()
        renderer._run_batch(ctx, tracer, k, 0, pix)
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        row = (time.process_time() - c0, r1.ru_minflt - r0.ru_minflt, r1.ru_stime - r0.ru_stime)
        if k == 1:
            first.extend(row)
        if k > warm:
            rows.append(row)
    raise Stop
try:
    renderer.render(data, settings.RenderSettings(method=method, samples=1, threads=1, seed=0),
                    processes=False, prepare=prepare)
except Stop:
    pass
with open("/proc/self/statm") as f:
    rss = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
a = np.median(np.array(rows), axis=0)
print(a[0], a[1], a[2], rss, first[0], first[1])
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR,VCM")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batches", type=int, default=6)
    ap.add_argument("--warm", type=int, default=3)
    ap.add_argument("--pad", type=int, default=None, help="bytes (default: workers.WORKER_TOP_PAD)")
    ap.add_argument("--extra", default="", help='a third setting: "K=V K2=V2"')
    args = ap.parse_args()
    import pickle
    import tempfile
    sys.path.insert(0, HERE)
    sys.path.insert(0, REPO)
    import bench_lean
    import bench_workers
    from engine.core import scene_data
    from engine.core import workers as W
    pad = args.pad if args.pad is not None else W.WORKER_TOP_PAD
    data, _ = bench_workers.base_compatible(bench_lean.default_scene(320, 240), scene_data)
    base_env = {k: v for k, v in os.environ.items()
                if not (k.startswith("MALLOC_") or k == "GLIBC_TUNABLES")}
    base_env.update(OPENBLAS_NUM_THREADS="1", NUMPY_MADVISE_HUGEPAGE="0")
    settings = {"none": base_env, "pad": dict(base_env, MALLOC_TOP_PAD_=str(pad))}
    if args.extra:
        settings["extra"] = dict(base_env, **dict(kv.split("=", 1) for kv in args.extra.split()))
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.pickle")
        with open(path, "wb") as f:
            pickle.dump(data, f)
        for _ in range(args.repeats):
            for m in args.methods.split(","):
                for name, env in settings.items():
                    r = subprocess.run([sys.executable, "-c", _RUN, REPO, path, m, str(args.warm),
                                        str(args.batches)], env=env, capture_output=True,
                                       text=True, check=True)
                    res.setdefault((m, name), []).append([float(x) for x in r.stdout.split()])
    print(f"== batches of one 320x240 pass, one thread, fresh process each; MALLOC_TOP_PAD_ "
          f"{pad} ({pad >> 20} MiB) or unset; median of {args.repeats} runs of the median of "
          f"{args.batches} batches (after {args.warm}); load {os.getloadavg()[0]:.2f}")
    print(f"{'method':6s} {'malloc':6s} {'CPU s':>7s} {'faults':>8s} {'sys s':>7s} {'RSS MB':>7s}"
          f" {'CPU vs none':>12s} {'first batch: CPU s':>19s} {'faults':>7s}")
    for m in args.methods.split(","):
        none = np.median(np.array(res[(m, "none")]), axis=0)
        for name in settings:
            a = np.median(np.array(res[(m, name)]), axis=0)
            print(f"{m:6s} {name:6s} {a[0]:7.4f} {a[1]:8.0f} {a[2]:7.4f} {a[3]:7.0f} "
                  f"{a[0] / none[0]:11.3f}x {a[4]:19.4f} {a[5]:7.0f}")


if __name__ == "__main__":
    main()
