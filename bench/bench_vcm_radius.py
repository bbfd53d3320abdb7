"""VCM's automatic merge radius, measured the way ``make chart`` measures
issue 13's targets: per scene, BIDIR and VCM at r0 = k x the automatic
radius of ``RADIUS_PIXELS`` = ``--base`` pixel footprints, on the chart's
ladder of time budgets (80x60 against the 160x120 reference averaged down
2x, BOXES + PRODUCT, SOBOL), process CPU seconds including the worker
processes' (as bench/chart.py), relMSE log-log interpolated to the same CPU
time T (BIDIR's median time at the largest budget); with several seeds the
relMSE at each rung is the mean over the seeds.

    .venv/bin/python bench/bench_vcm_radius.py [--budgets 0.25,0.5,1,2] [--seeds 1]
        [--scenes all|a,b] [--factors p1,1,0.5,0.25] [--base 2]

A factor written ``p<k>`` (e.g. ``p1``) runs VCM with merges at the primary
camera vertex too (``merge_at_primary``, SmallVCM's rule, the VCM before
issue 13's fix); plain factors run the default (no merges at x1).

Prints, per scene and factor, VCM / BIDIR relMSE at equal CPU time (issue
13 wants <= 1.5) and, for caustic_glass, the CPU time VCM needs to reach
BIDIR's error at T over T (<= 0.2 wanted).  The budgets are wall-clock
limits: the load average is printed at the start and the end.
"""
import argparse
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)


def run(sd, method, budget, seed, radius=0.0, primary=False):
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    s = RenderSettings(method=method, samples=1_000_000, time_limit=budget, seed=seed,
                       plane_domain="BOXES", direction_sampling="PRODUCT", vcm_radius=radius)
    prepare = None
    if primary:
        def prepare(ctx, tracer):
            tracer.merge_at_primary = True
    c0 = time.process_time()
    r = render(sd, s, prepare=prepare if method == "VCM" else None)
    cpu = time.process_time() - c0
    if r.stats.get("worker_mode") == "processes":
        cpu += float(r.stats.get("worker_cpu_seconds", 0.0))
    return r.image.astype(np.float64), cpu, float(r.stats["samples_per_pixel"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budgets", default="0.25,0.5,1,2")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--scenes", default="all")
    ap.add_argument("--factors", default="p1,1,0.5,0.25")
    ap.add_argument("--base", type=float, default=None,
                    help="RADIUS_PIXELS the factors refer to (default: vcm.RADIUS_PIXELS)")
    a = ap.parse_args()
    from bench import metrics, scenes
    from bench.chart import _log_error_at, _time_to_reach
    from bench.references import load_reference
    from engine.core import vcm
    from engine.core.camera import Camera
    from engine.core.accel import Accel
    budgets = [float(b) for b in a.budgets.split(",")]
    factors = a.factors.split(",")
    base = vcm.RADIUS_PIXELS if a.base is None else a.base
    names = scenes.NAMES if a.scenes == "all" else a.scenes.split(",")
    print(f"budgets {budgets} s, {a.seeds} seed(s), r0 = k x {base:g} pixel footprints, "
          f"(p: merges at the primary vertex too); load average {os.getloadavg()[0]:.2f} at "
          f"{time.strftime('%H:%M UTC', time.gmtime())}", flush=True)
    table = []
    for name in names:
        sd = scenes.export(name, 80, 60)
        ref = metrics.downsample(load_reference(name)[0], 2)
        r_auto = vcm.automatic_radius(Camera(sd.camera), Accel(sd).box) * base / vcm.RADIUS_PIXELS
        rows = {}
        for label, method, k in [("BIDIR", "BIDIR", 0.0)] + [(f, "VCM", f) for f in factors]:
            rungs = []
            for b in budgets:
                errs, cpus, spp = [], [], []
                for seed in range(a.seeds):
                    img, cpu, n = run(sd, method, b, seed + 1, r_auto * float(k.lstrip("p")) if k else 0.0,
                                      str(k).startswith("p"))
                    errs.append(metrics.rel_mse(img, ref))
                    cpus.append(cpu)
                    spp.append(n)
                rungs.append(dict(budget=b, time=float(np.median(cpus)),
                                  rel_mse=float(np.mean(errs)), spp=float(np.mean(spp))))
            rows[label] = rungs
        T = rows["BIDIR"][-1]["time"]
        eb = _log_error_at(rows["BIDIR"], T)
        line = [f"{name:<14} T {T:5.2f} s  BIDIR {np.exp(eb):.3g} ({rows['BIDIR'][-1]['spp']:.0f} spp)"]
        for f in factors:
            ev = _log_error_at(rows[f], T)
            ratio = float(np.exp(ev - eb))
            t_reach = _time_to_reach(rows[f], eb) / T
            line.append(f"k={f}: {ratio:.2f}x ({rows[f][-1]['spp']:.0f} spp, time to "
                        f"BIDIR's error {t_reach:.2f})")
            table.append((name, f, ratio, t_reach))
        print("  ".join(line), flush=True)
    print(f"r0 = {base:g} x k pixel footprints; geometric mean of VCM / BIDIR over the scenes "
          f"except caustic_glass, worst scene:")
    for f in factors:
        rs = [(n, r) for n, ff, r, _ in table if ff == f and n != "caustic_glass"]
        if rs:
            g = float(np.exp(np.mean(np.log([r for _, r in rs]))))
            worst = max(rs, key=lambda x: x[1])
            print(f"  k={f} ({base * float(f.lstrip('p')):g} footprints): geomean {g:.2f}, worst {worst[0]} "
                  f"{worst[1]:.2f}")
    print(f"load average {os.getloadavg()[0]:.2f} at {time.strftime('%H:%M UTC', time.gmtime())}")


if __name__ == "__main__":
    main()
