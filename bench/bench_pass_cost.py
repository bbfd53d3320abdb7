"""Time per pass at the chart's size: ``_run_batch`` on one core, in process.

    .venv/bin/python bench/bench_pass_cost.py [--start DIR] [--passes 30] [--repeats 5]
        [--runs PATH,LIGHT,BIDIR:1,BIDIR:0.5] [--sections] [--group] [scene ...]

Per ``bench/scenes.py`` scene (default sparse) at the chart's 80x60, each
run (a method, BIDIR with a fixed light fraction ``BIDIR:c``) renders
``--passes`` whole passes through the renderer's own ``_run_batch`` on this
thread (no workers, no setup), ``--repeats`` times, and prints the median
milliseconds per pass.  ``--start DIR``: another checkout's core too
(bench_lean.load_tree), interleaved with this tree's, and the ratio.
``--sections``: this tree's wall time per pass inside the BIDIR and LIGHT
tracers' steps and the accel's queries (wrapped on the render's instances).
``--group``: each run also as the renderer runs it on a small image, whole
passes per job (``renderer.pass_group``: a job of 6 passes at 80x60),
interleaved with the one-pass jobs, and the ratio (this tree only).
"""
import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
for p in (REPO, HERE):
    if p not in sys.path:
        sys.path.insert(0, p)

import bench_lean  # noqa: E402
from bench_equal_time import reference  # noqa: E402

SECTIONS = {"BIDIR": ("_trace_light", "_trace_camera", "_nee", "_connect", "_splat",
                      "_scatter_update"),
            "LIGHT": ("trace", "_emit", "_connect", "_sample")}
ACCEL = ("intersect3", "occluded3", "occluded3_tmax", "surface3", "spawn3")


def prepared(tree, sd, method, c):
    R, S = tree["renderer"], tree["settings"]
    got = {}
    s = S.RenderSettings(method=method, samples=1, seed=1, bidir_light_fraction=c, threads=1)
    R.render(sd, s, processes=False, prepare=lambda ctx, tr: got.update(ctx=ctx, tracer=tr))
    return R, got["ctx"], got["tracer"]


def passes(R, ctx, tracer, c, n, group=1):
    """Milliseconds of one core per pass over n passes, ``group`` passes a job."""
    pix = np.arange(ctx.camera.num_pixels)
    t0 = time.thread_time()
    for p in range(0, n, group):
        k = min(group, n - p)
        if k > 1:
            R._run_batch(ctx, tracer, p, 0, pix, None, c, False, k)
        else:               # (a --start tree's _run_batch may have no ``passes``)
            R._run_batch(ctx, tracer, p, 0, pix, None, c, False)
    return (time.thread_time() - t0) / n * 1e3


def sections(R, ctx, tracer, method, c, n):
    acc = {}

    def wrap(obj, attr, label):
        f = getattr(obj, attr)

        def timed(*a, **k):
            t = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                acc[label] = acc.get(label, 0.0) + time.perf_counter() - t
        setattr(obj, attr, timed)
    for a in SECTIONS.get(method, ()):
        wrap(tracer, a, a)
    for a in ACCEL:
        wrap(ctx.accel, a, "accel." + a)
    total = passes(R, ctx, tracer, c, n)
    return total, {k: v / n * 1e3 for k, v in acc.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["sparse"])
    ap.add_argument("--start", default=None, help="another checkout to compare (optional)")
    ap.add_argument("--passes", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--runs", default="PATH,LIGHT,BIDIR:1,BIDIR:0.5")
    ap.add_argument("--sections", action="store_true")
    ap.add_argument("--group", action="store_true",
                    help="also whole passes per job, as the renderer groups them")
    a = ap.parse_args(argv)
    trees = {"new": bench_lean.load_tree(REPO, "cost_new")}
    if a.start:
        trees["start"] = bench_lean.load_tree(a.start, "cost_start")
    runs = [(r.split(":")[0], float(r.split(":")[1]) if ":" in r else 1.0)
            for r in a.runs.split(",")]
    print(f"load average {os.getloadavg()[0]:.2f}; ms per pass, median of {a.repeats} x "
          f"{a.passes} passes, one thread")
    for name in a.scenes:
        _, sd = reference(name)
        for method, c in runs:
            label = f"{method}" + (f" c={c:g}" if method == "BIDIR" else "")
            if a.sections:
                R, ctx, tr = prepared(trees["new"], bench_lean.convert(sd, trees["new"]["scene_data"]),
                                      method, c)
                total, parts = sections(R, ctx, tr, method, c, a.passes)
                print(f"{name:14s} {label:12s} {total:7.2f} ms (wall per step below)")
                for k, v in sorted(parts.items(), key=lambda kv: -kv[1]):
                    print(f"    {k:22s} {v:7.2f} ms")
                continue
            ready = {t: prepared(tree, bench_lean.convert(sd, tree["scene_data"]), method, c)
                     for t, tree in trees.items()}
            ms = {t: [] for t in trees}
            if a.group:
                R, ctx, tr = ready["new"]
                g = R.pass_group(ctx.camera.num_pixels, method)
                ready[f"group {g}"] = ready["new"] + (g,)
                ms[f"group {g}"] = []
            for _ in range(a.repeats):
                for t, (R, ctx, tr, *g) in ready.items():
                    ms[t].append(passes(R, ctx, tr, c, a.passes, *g))
            med = {t: float(np.median(v)) for t, v in ms.items()}
            line = "  ".join(f"{t} {v:7.2f}" for t, v in med.items())
            ratio = f"  new/start {med['new'] / med['start']:.3f}" if "start" in med else ""
            ratio += "".join(f"  new/{t} {med['new'] / v:.2f}" for t, v in med.items()
                             if t.startswith("group"))
            print(f"{name:14s} {label:12s} {line}{ratio}", flush=True)


if __name__ == "__main__":
    main()
