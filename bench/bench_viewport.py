"""Rendered viewport timing on Blender's default scene, headless (issue 14).

    .venv/bin/python bench/bench_viewport.py [--size 1280x720] [--samples 16] [--runs 3]
        [--methods BIDIR,PATH]

Blender's factory startup (cube, camera, light, gray world) with Planelight,
the camera view of a ``--size`` viewport (the camera's own projection for the
region, as Blender's camera view with the frame filling it), driven through
``engine.viewport.ViewportMixin`` exactly as ``view_update``/``view_draw``
are, with a stand-in engine that records ``tag_redraw`` calls instead of
drawing.  Per run it reports:
- the time from ``view_update`` (switching to Rendered) to the first image
  and to ``--samples`` samples per pixel at full size;
- the time between redraw requests while rendering;
- main-thread responsiveness: the main thread sleeps 10 ms in a loop while
  the worker renders (what Blender's event loop does between events) and
  the actual gaps show how long the worker keeps it from running (GIL).
Prints medians over the runs; ``--json`` writes every number.  With several
``--methods`` the runs alternate between them (run k of every method, then
run k + 1), so each sees the same load.
"""
import argparse
import json
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def import_extension():
    pkg_dir = tempfile.mkdtemp(prefix="planelight_vpbench_")
    os.symlink(REPO, os.path.join(pkg_dir, "planelight"))
    sys.path.insert(0, pkg_dir)
    import planelight
    return planelight


class Region:
    def __init__(self, w, h):
        self.width, self.height = w, h


class RegionData:
    def __init__(self, window, view):
        self.window_matrix, self.view_matrix = window, view
        self.view_perspective, self.is_perspective = "CAMERA", True


class Space:
    use_render_border = False


class Context:
    def __init__(self, region, rv3d):
        self.region, self.region_data, self.space_data = region, rv3d, Space()


def one_run(vp, scene, W, H, samples, seed, method):
    import bpy
    scene.planelight.method = method
    scene.planelight.preview_samples = samples
    scene.planelight.seed = seed
    dg = bpy.context.evaluated_depsgraph_get()
    cam = scene.camera.evaluated_get(dg)
    ctx = Context(Region(W, H), RegionData(cam.calc_matrix_camera(dg, x=W, y=H),
                                           cam.matrix_world.inverted()))
    redraws = []

    class Engine(vp.ViewportMixin):
        def tag_redraw(self):
            redraws.append(time.monotonic())

        def update_stats(self, *a):
            pass

    eng = Engine()
    t0 = time.monotonic()
    eng.view_update(ctx, dg)
    s = eng._vp_session()
    gaps, first = [], None
    last = time.monotonic()
    while not (s.jobs_finished >= 1 and not s.busy):
        time.sleep(0.01)
        now = time.monotonic()
        gaps.append(now - last - 0.01)
        last = now
        if first is None and s.frame() is not None:
            first = now - t0
    done = time.monotonic() - t0
    f = s.frame()
    stages = [e for _, e in s.events if " done: " in e]
    eng._vp_free()
    iv = [b - a for a, b in zip(redraws, redraws[1:])]
    return {"first_image_s": first, "final_s": done, "samples": f.samples, "size": [W, H],
            "stages": stages, "redraws": len(redraws),
            "redraw_interval_median_s": statistics.median(iv) if iv else None,
            "redraw_interval_max_s": max(iv) if iv else None,
            "main_gap_median_s": statistics.median(gaps),
            "main_gap_p95_s": sorted(gaps)[int(0.95 * (len(gaps) - 1))],
            "main_gap_max_s": max(gaps)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--methods", default="BIDIR",
                    help="comma list; the first is the default method")
    ap.add_argument("--json")
    a = ap.parse_args()
    W, H = (int(v) for v in a.size.split("x"))
    methods = a.methods.split(",")
    pl = import_extension()
    import bpy
    pl.register()
    bpy.ops.wm.read_factory_settings()          # the default cube scene
    scene = bpy.context.scene
    scene.render.engine = "PLANELIGHT"
    vp = pl.engine.viewport
    runs = {m: [] for m in methods}
    for k in range(a.runs):
        for m in methods:
            r = one_run(vp, scene, W, H, a.samples, k, m)
            runs[m].append(r)
            print(f"{m} run {k}: first image {r['first_image_s']:.2f} s, {r['samples']} spp at "
                  f"{W}x{H} {r['final_s']:.1f} s; redraw every "
                  f"{r['redraw_interval_median_s']:.2f} s "
                  f"(max {r['redraw_interval_max_s']:.2f}); main-thread extra delay median "
                  f"{1000 * r['main_gap_median_s']:.1f} ms, p95 {1000 * r['main_gap_p95_s']:.0f} ms, "
                  f"max {1000 * r['main_gap_max_s']:.0f} ms", flush=True)
    med = {}
    for m in methods:
        med[m] = {k: statistics.median(r[k] for r in runs[m]) for k in
                  ("first_image_s", "final_s", "redraw_interval_median_s", "main_gap_median_s",
                   "main_gap_p95_s", "main_gap_max_s")}
        print(f"{m} median over runs: " + ", ".join(f"{k} {v:.3f}" for k, v in med[m].items()))
        print(f"{m} stages of the last run: " + "; ".join(runs[m][-1]["stages"]))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"runs": runs, "median": med, "load": os.getloadavg()}, f, indent=1)
    pl.unregister()


if __name__ == "__main__":
    main()
