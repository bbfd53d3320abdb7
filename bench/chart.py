"""Speed against accuracy: ``make chart`` / ``make chart-full`` (issue 4).

Renders every method on every suite scene at a ladder of time budgets and
measures each image against the committed reference (bench/references,
made by ``make references``).

Decisions (also written into results.json under "config"):
- Resolution: the chart renders at the reference resolution divided by
  ``--factor`` (2: 80x60 from 160x120) and compares with the reference
  box-averaged by the same factor.  With a one-pixel box filter a coarse
  pixel is exactly the mean of its fine pixels (same camera), and the
  reference's noise variance drops by factor^2.
- Time axis: process CPU seconds (all threads), not wall time.  These
  machines are shared: under a load average of 4-5 on 2 cores a render got
  0.4-0.7 CPU-seconds per wall second, varying from run to run, which made
  wall-time slopes meaningless.  CPU time measures the work a method needs;
  on an idle machine with both cores busy, wall = CPU / 2.  (At 80x60 a
  Planelight pass is a single batch, so it would keep only one core busy;
  CPU time does not charge for that idle core.)  Wall time is kept as "wall".
- Planelight budgets: RenderSettings(time_limit=budget, samples=10^6), a
  wall-clock limit; "time" is the CPU time of the whole ``render()`` call,
  its setup (BVH, direction tables) included.  The renderer always finishes
  its first pass, so a tiny budget can overrun.
- Cycles budgets: Cycles gets a sample count, not a time limit.  Per scene
  its CPU time = overhead + samples x per-sample cost is calibrated
  (``CyclesTimer``); a budget B stands for the median CPU time C_B the
  Planelight methods used at B in that scene (Cycles runs last), gets
  round(C_B / per-sample cost) samples, and
  its "time" is samples x the per-sample cost refitted on all its runs:
  Blender's fixed cost per render (scene sync, world importance map; ~1 s
  at 80x60 here, amortised in a real render) is left out.  The raw wall and
  CPU times are kept as "wall" and "cpu", the fitted overhead as "setup".
- Order: per scene, budget by budget, every Planelight method at a budget
  back to back (then Cycles' whole ladder), so the ratios between methods
  at a budget are measured side by side: a change in the shared machine's
  load between budgets reaches all of them alike.
- Errors: RMSE, relMSE, NaN/Inf pixels, firefly share as defined in
  bench/metrics.py.  Planelight's film turns NaN/Inf into 0 before it hands
  out an image, so the bench counts non-finite pixels in the film's raw
  accumulators (an instrumented ``Film.image``) instead of in the image.
- Samplers: every row uses the default SOBOL sampler (engine/core/sampler.py)
  except those named "... RANDOM" (PATH and LIGHT BOXES+PRODUCT, independent
  uniforms, issue 9), rendered side by side with the same budgets and seeds;
  ``--no-random`` leaves them out.
- Stability: per method x scene, bench.metrics.assess on (time, MSE) with
  the reference's own noise variance as the floor.

Outputs in bench/out/: results.json, results.csv, chart_<scene>.png (log-log
relMSE against time, one line per method), overview.png, strip_<scene>.png
(equal-time images at the largest budget; display tonemap only).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import metrics  # noqa: E402

OUT = os.path.join(REPO, "bench", "out")
DOMAINS = ("DISK", "RECT", "HULL", "BOXES")
DIRECTIONS = ("UNIFORM", "LUMINANCE", "PRODUCT")
QUICK_LIGHT = [("HULL", "PRODUCT"), ("DISK", "LUMINANCE"), ("HULL", "UNIFORM"),
               ("BOXES", "PRODUCT")]
MODES = {
    # name: (light variants, budgets in seconds, downsample factor)
    "quick": (QUICK_LIGHT, [0.25, 0.5, 1.0, 2.0], 2),
    "full": ([(d, s) for d in DOMAINS for s in DIRECTIONS], [0.5, 1.0, 2.0, 4.0, 8.0], 2),
    "tiny": ([("HULL", "PRODUCT"), ("DISK", "UNIFORM"), ("RECT", "LUMINANCE"),
              ("BOXES", "PRODUCT")], [0.05, 0.1], 10),
}


BIDIR_VARIANT = ("BIDIR", "BOXES", "PRODUCT")     # the settings' default region and density
VCM_VARIANT = ("VCM", "BOXES", "PRODUCT")         # automatic radius, alpha 0.75
# RANDOM rows (issue 9): the default sampler is SOBOL (unnamed rows); these
# methods also run with independent random numbers, side by side.
RANDOM_ROWS = [("PATH", None, None), ("LIGHT", "BOXES", "PRODUCT")]


def method_name(method, domain=None, direction=None, sampler="SOBOL"):
    if method == "BIDIR":
        name = "BIDIR" if (domain, direction) == BIDIR_VARIANT[1:] else f"BIDIR {domain}+{direction}"
    elif method == "VCM":
        name = "VCM" if (domain, direction) == VCM_VARIANT[1:] else f"VCM {domain}+{direction}"
    elif method == "LIGHT":
        name = f"LIGHT {domain}+{direction}"
    else:
        name = method
    return name + " RANDOM" if sampler == "RANDOM" else name


# ---------------------------------------------------------------------------
# NaN/Inf detection behind the film's nan_to_num

_NONFINITE = {"last": 0}


def _instrument_film():
    from engine.core import film as film_mod
    if getattr(film_mod.Film, "_bench_instrumented", False):
        return
    original = film_mod.Film.image

    def image(self):
        bad = ~np.isfinite(self.camera_sum).all(axis=1) | ~np.isfinite(self.light_sum).all(axis=1)
        # + the estimates the film and the light tracer dropped (RenderResult.stats
        # has the same counts): any of them > 0 is a NaN/Inf the image hides.
        _NONFINITE["last"] = (int(bad.sum()) + getattr(self, "nonfinite_samples", 0)
                              + getattr(self, "nonfinite_splats", 0))
        return original(self)

    film_mod.Film.image = image
    film_mod.Film._bench_instrumented = True


# ---------------------------------------------------------------------------
# one run

def run_planelight(sd, method, domain, direction, budget, seed, sampler="SOBOL"):
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    s = RenderSettings(method=method, samples=1_000_000, time_limit=budget, seed=seed,
                       plane_domain=domain or "HULL", direction_sampling=direction or "PRODUCT",
                       sampler=sampler)
    _NONFINITE["last"] = 0
    t0, c0 = time.perf_counter(), time.process_time()
    r = render(sd, s)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if r.stats.get("worker_mode") == "processes":
        cpu += float(r.stats.get("worker_cpu_seconds", 0.0))    # the workers' CPU time too
    return r.image.astype(np.float64), dict(wall=wall, cpu=cpu, time=cpu,
                                            samples=float(r.stats["samples_per_pixel"]),
                                            setup=float(r.stats.get("setup_seconds", 0.0)),
                                            raw_nonfinite=_NONFINITE["last"])


class CyclesTimer:
    """Cycles' CPU time per render = overhead + samples x per-sample cost.

    ``calibrate`` renders 1 sample, then 32, 256, ... samples until the
    sampling part is clearly above the overhead's jitter (0.4 s), and takes
    the per-sample cost from the last two points.  Budgets get
    round(budget / per_sample) samples (strictly increasing along the
    ladder).  ``fit`` refits overhead and per-sample cost on all runs by
    least squares, the per-sample cost kept >= half the calibrated one.
    """

    def __init__(self):
        self.n, self.t = [], []
        self.b_cal = None

    def add(self, samples, wall):
        self.n.append(float(samples))
        self.t.append(float(wall))

    def calibrate(self, render_n, max_samples=20000):
        t1 = render_n(1)
        self.add(1, t1)
        n, tn = 32, render_n(32)
        self.add(n, tn)
        while tn - t1 < 0.4 and n < max_samples:
            n *= 8
            tn = render_n(n)
            self.add(n, tn)
        self.b_cal = max((tn - t1) / (n - 1), 1e-6)

    def fit(self):
        n, t = np.array(self.n), np.array(self.t)
        b_cal = self.b_cal or 1e-3
        if len(n) < 2 or np.ptp(n) == 0:
            return float(max(t.min() - b_cal, 0.0)) if len(t) else 0.0, b_cal
        A = np.stack([np.ones_like(n), n], 1)
        (a, b), *_ = np.linalg.lstsq(A, t, rcond=None)
        b = max(float(b), 0.5 * b_cal)
        a = float(np.clip(np.median(t - b * n), 0.0, t.min()))
        return a, b

    def ladder(self, budgets):
        b = self.b_cal or 1e-3
        out, last = [], 0
        for B in budgets:
            last = max(last + 1, int(round(B / b)))
            out.append(last)
        return out


# ---------------------------------------------------------------------------

def _machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "loadavg_at_start": load}


def _fmt_s(s):
    return f"{int(s // 60)}m{int(s % 60):02d}s" if s >= 60 else f"{s:.0f}s"


TARGET_SEEDS = {"quick": 4, "full": 4, "tiny": 2}    # seeds of the target table's runs


def run(mode="quick", scene_names=None, out=OUT, cycles=True, log=print, random_rows=True,
        target_seeds=None):
    from bench import scenes
    from bench.references import cycles_render, load_reference

    _instrument_film()
    light_variants, budgets, factor = MODES[mode]
    names = scene_names or list(scenes.NAMES)
    methods = ([("PATH", None, None, "SOBOL")] + [("LIGHT", d, s, "SOBOL") for d, s in light_variants]
               + [BIDIR_VARIANT + ("SOBOL",), VCM_VARIANT + ("SOBOL",)])
    if random_rows:
        methods += [(m, d, s, "RANDOM") for m, d, s in RANDOM_ROWS
                    if m == "PATH" or (d, s) in light_variants]
    if cycles:
        methods.append(("CYCLES", None, None, None))
    os.makedirs(out, exist_ok=True)

    if target_seeds is None:
        target_seeds = TARGET_SEEDS[mode]
    # issue 10's target table: PATH, every LIGHT row and BIDIR at the largest
    # budget with target_seeds - 1 more seeds (the ladder's top run is the first)
    target_methods = [m for m in methods if m[0] in ("PATH", "LIGHT", "BIDIR")
                      and (m[0] != "PATH" or m[3] == "SOBOL")]
    extra = max(0, target_seeds - 1)
    total_budget = len(names) * (len(methods) * sum(budgets)
                                 + extra * len(target_methods) * budgets[-1])
    spent_budget = 0.0
    t_start = time.perf_counter()
    runs, strips = [], {}
    target_runs = []
    refs = {}
    cells = len(names) * len(methods) * len(budgets)
    k = 0
    for name in names:
        ref_full, rec = load_reference(name)
        ref = metrics.downsample(ref_full, factor)
        H, W = ref.shape[:2]
        floor = float(rec.get("used", {}).get("mean_noise_mse", rec.get("mean_noise_mse", 0.0)))
        floor /= factor ** 2
        refs[name] = dict(ref=ref, floor=floor)
        sd = scenes.export(name, W, H)
        strips[name] = {}

        def record(mname, budget, bi, img, info):
            nonlocal k, spent_budget
            k += 1
            nonfinite = metrics.nonfinite_count(img)
            if info["raw_nonfinite"]:
                nonfinite = max(nonfinite, info["raw_nonfinite"])
            row = dict(scene=name, method=mname, budget=budget, seed=100 + bi,
                       width=W, height=H, **info,
                       mse=metrics.mse(img, ref), rmse=metrics.rmse(img, ref),
                       rel_mse=metrics.rel_mse(img, ref), nonfinite=nonfinite,
                       firefly_share=metrics.firefly_share(img, ref))
            runs.append(row)
            if bi == len(budgets) - 1:
                strips[name][mname] = img
            spent_budget += budget
            el = time.perf_counter() - t_start
            left = max(0.0, el / max(spent_budget, 1e-9) * (total_budget - spent_budget))
            shown_t = f"{info['wall']:.2f}s wall/{info['cpu']:.2f}s cpu"
            log(f"[{k}/{cells}] {name:9s} {mname:22s} budget {budget:5.2f}s -> {shown_t}, "
                f"{row['samples']:.0f} spp, relMSE {row['rel_mse']:.3g}, "
                f"fireflies {row['firefly_share']:.2%} | elapsed {_fmt_s(el)}, "
                f"~{_fmt_s(left)} left")
            return len(runs) - 1

        # Planelight: budget by budget, every method at a budget back to back,
        # so a change in the machine's load between budgets reaches all
        # methods alike (their ratios at a budget are measured side by side).
        for bi, budget in enumerate(budgets):
            for method, dom, dirn, smp in methods:
                if method != "CYCLES":
                    img, info = run_planelight(sd, method, dom, dirn, budget, 100 + bi, smp)
                    record(method_name(method, dom, dirn, smp), budget, bi, img, info)
        # the target table's repeats: seeds 200 + i at the largest budget, back to back
        for i in range(1, extra + 1):
            for method, dom, dirn, smp in target_methods:
                img, info = run_planelight(sd, method, dom, dirn, budgets[-1], 200 + i, smp)
                mname = method_name(method, dom, dirn, smp)
                target_runs.append(dict(scene=name, method=mname, budget=budgets[-1],
                                        seed=200 + i, **info, rel_mse=metrics.rel_mse(img, ref)))
                spent_budget += budgets[-1]
                log(f"[target seed {200 + i}] {name:9s} {mname:22s} -> {info['cpu']:.2f}s cpu, "
                    f"{info['samples']:.0f} spp, relMSE {target_runs[-1]['rel_mse']:.3g}")
        if cycles:
            bscene = scenes.build(name, W, H)
            timer = CyclesTimer()
            if mode == "tiny":
                cyc_samples = list(range(1, len(budgets) + 1))
            else:
                def _cpu(n):
                    tm = {}
                    cycles_render(bscene, n, seed=777, times=tm)
                    return tm["cpu"]
                timer.calibrate(_cpu)
                # equal CPU time: each rung gets the median CPU time the
                # Planelight methods used at that budget in this scene
                cpu_at = [float(np.median([r["cpu"] for r in runs if r["scene"] == name
                                           and r["budget"] == B and r["method"] != "CYCLES"]
                                          or [B])) for B in budgets]
                cyc_samples = timer.ladder(cpu_at)
            cyc_runs = []
            for bi, budget in enumerate(budgets):
                n = cyc_samples[bi]
                tm = {}
                img, wall = cycles_render(bscene, n, seed=100 + bi, times=tm)
                timer.add(n, tm["cpu"])
                info = dict(wall=wall, cpu=tm["cpu"], time=None, samples=float(n), setup=None,
                            raw_nonfinite=None)
                cyc_runs.append(record("CYCLES", budget, bi, img, info))
            a, b = timer.fit()
            for i in cyc_runs:
                runs[i]["time"] = b * runs[i]["samples"]
                runs[i]["setup"] = a

    # stability
    stability = {}
    method_names = [method_name(*m) for m in methods]
    for name in names:
        stability[name] = {}
        for mname in method_names:
            rs = [r for r in runs if r["scene"] == name and r["method"] == mname]
            stability[name][mname] = metrics.assess(
                [r["time"] for r in rs], [r["mse"] for r in rs], [r["nonfinite"] for r in rs],
                [r["firefly_share"] for r in rs], floor=refs[name]["floor"])
            # the charts show relMSE, which weighs bright pixels (caustic focus,
            # glints) less than MSE: its slope (no floor removed) for comparison
            stability[name][mname]["slope_rel_mse"] = metrics.loglog_slope(
                [r["time"] for r in rs], [r["rel_mse"] for r in rs])[0]
    machine = _machine()
    machine["loadavg_at_end"] = os.getloadavg() if hasattr(os, "getloadavg") else None
    la = machine["loadavg_at_start"]
    targets = bidir_targets(runs, names, method_names, target_runs)
    vtargets = vcm_targets(runs, names, method_names)
    table = (stability_table(stability, names, method_names) + "\n\n" + targets["table"]
             + "\n\n" + vtargets["table"]) + (
        f"\n({mode} mode, {W}x{H}, budgets {budgets} s; {machine['cpu']}, {machine['cores']} "
        f"cores, load average {la[0]:.1f} at start; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})" if la else "")
    result = {
        "mode": mode, "made": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "seconds": time.perf_counter() - t_start, "machine": machine,
        "config": {"budgets": budgets, "downsample": factor, "resolution": [W, H],
                   "methods": method_names, "scenes": names,
                   "breaks": {n: scenes.SPECS[n].breaks for n in names},
                   "reference_floor_mse": {n: refs[n]["floor"] for n in names},
                   "time_axis": "process CPU seconds, all threads. Planelight: CPU of render() "
                                "incl. setup; Cycles: samples x fitted per-sample CPU cost (fixed "
                                "per-render overhead left out)",
                   "metrics": metrics.__doc__},
        "runs": runs, "target_runs": target_runs, "stability": stability,
        "stability_table": table,
        "bidir_targets": targets["rows"], "vcm_targets": vtargets["rows"],
    }
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(result, f, indent=1, default=float)
    keys = ["scene", "method", "budget", "seed", "width", "height", "wall", "cpu", "time", "setup",
            "samples", "mse", "rmse", "rel_mse", "nonfinite", "firefly_share"]
    with open(os.path.join(out, "results.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(runs)
    plots(result, refs, strips, out)
    log("")
    log(table)
    log(f"\nchart ({mode}) done in {_fmt_s(result['seconds'])} -> {out}")
    return result


def _log_error_at(rs, T):
    """log relMSE at CPU time T, interpolated in log-log along one method's
    ladder (beyond its ends: slope -1 from the nearest rung)."""
    rs = sorted(rs, key=lambda r: r["time"])
    lt = np.log([max(r["time"], 1e-9) for r in rs])
    le = np.log([max(r["rel_mse"], 1e-300) for r in rs])
    x = np.log(T)
    if x <= lt[0]:
        return le[0] - (x - lt[0])
    if x >= lt[-1]:
        return le[-1] - (x - lt[-1])
    return float(np.interp(x, lt, le))


def bidir_targets(runs, names, method_names, target_runs=()) -> dict:
    """Issue 10's targets at equal CPU time: per scene, BIDIR's relMSE over
    that of the better of PATH and the best LIGHT variant (<= 1.3 wanted), and
    over each of them (caustic: <= 0.5 wanted), at T, the median CPU time of
    all Planelight runs at the largest budget in that scene.

    Each method's relMSE at T is the mean over seeds: the ladder's run at
    the largest budget and the ``target_runs`` of the same budget, each
    moved to T along slope -1 (relMSE x its time / T; their times are
    within a few percent of T).  One run is one draw of an error whose
    spread, on scenes lit through glass by a small sun, covers two orders of
    magnitude; the mean estimates its expected value, and the best LIGHT
    variant is the best by that mean (the best of five single draws is
    biased low).  ``one run``: the same ratio from the ladder alone (log-log
    interpolated), as before the repeats."""
    lights = [m for m in method_names if m.startswith("LIGHT")]
    rows = []
    if "BIDIR" not in method_names:
        return dict(rows=rows, table="")
    seeds = 1
    for n in names:
        rn = [r for r in runs if r["scene"] == n and r["method"] != "CYCLES"]
        B = max(r["budget"] for r in rn)
        T = float(np.median([r["time"] for r in rn if r["budget"] == B]))
        ms = [m for m in ["PATH", "BIDIR"] + lights if any(r["method"] == m for r in rn)]
        one = {m: float(np.exp(_log_error_at([r for r in rn if r["method"] == m], T)))
               for m in ms}
        per_seed = {}
        for m in ms:
            top = [r for r in rn if r["method"] == m and r["budget"] == B]
            top += [r for r in target_runs if r["scene"] == n and r["method"] == m
                    and r["budget"] == B]
            per_seed[m] = [r["rel_mse"] * r["time"] / T for r in top]
        err = {m: float(np.mean(v)) for m, v in per_seed.items()}
        seeds = max(seeds, min(len(v) for v in per_seed.values()))
        best_light = min(lights, key=lambda m: err[m]) if lights else None
        e_l = err[best_light] if best_light else np.inf
        better = min(err["PATH"], e_l)
        one_l = min(one[m] for m in lights) if lights else np.inf
        rows.append(dict(scene=n, time=T, seeds=len(per_seed["BIDIR"]), path=err["PATH"],
                         light=e_l, light_variant=best_light, bidir=err["BIDIR"],
                         ratio_to_better=err["BIDIR"] / better,
                         ratio_to_path=err["BIDIR"] / err["PATH"], ratio_to_light=err["BIDIR"] / e_l,
                         bidir_spread=[float(min(per_seed["BIDIR"])), float(max(per_seed["BIDIR"]))],
                         one_run_ratio_to_better=one["BIDIR"] / min(one["PATH"], one_l)))
    lines = [f"BIDIR targets at equal CPU time T (relMSE, mean of {seeds} seeds at the largest "
             "budget, each scaled to T; target: BIDIR / better <= 1.3 everywhere, caustic: "
             "BIDIR / each <= 0.5; one run: the ladder's log-log interpolation alone)",
             f"{'scene':<14}{'T [s]':>7}{'PATH':>10}{'best LIGHT':>11}{'(variant)':>18}{'BIDIR':>10}"
             f"{'/better':>9}{'/PATH':>8}{'/LIGHT':>8}{'one run':>9}"]
    for r in rows:
        lines.append(f"{r['scene']:<14}{r['time']:>7.2f}{r['path']:>10.3g}{r['light']:>11.3g}"
                     f"{(r['light_variant'] or '')[6:]:>18}{r['bidir']:>10.3g}"
                     f"{r['ratio_to_better']:>9.2f}{r['ratio_to_path']:>8.2f}{r['ratio_to_light']:>8.2f}"
                     f"{r['one_run_ratio_to_better']:>9.2f}")
    return dict(rows=rows, table="\n".join(lines))


def _time_to_reach(rs, log_err):
    """CPU time at which one method's log-log interpolated relMSE falls to
    exp(log_err) (beyond its ends: slope -1 from the nearest rung)."""
    rs = sorted(rs, key=lambda r: r["time"])
    lt = np.log([max(r["time"], 1e-9) for r in rs])
    le = np.log([max(r["rel_mse"], 1e-300) for r in rs])
    if log_err >= le[0]:
        return float(np.exp(lt[0] - (log_err - le[0])))
    if log_err <= le[-1]:
        return float(np.exp(lt[-1] - (log_err - le[-1])))
    for i in range(len(le) - 1):                      # first crossing along the ladder
        if (le[i] - log_err) * (le[i + 1] - log_err) <= 0 and le[i] != le[i + 1]:
            f = (le[i] - log_err) / (le[i] - le[i + 1])
            return float(np.exp(lt[i] + f * (lt[i + 1] - lt[i])))
    return float(np.exp(lt[-1]))


VCM_SCENE = "caustic_glass"


def vcm_targets(runs, names, method_names) -> dict:
    """Issue 13's targets: on the caustic seen through glass, the CPU time
    VCM needs to reach BIDIR's relMSE at T (BIDIR's time at the largest
    budget) over T (<= 0.2 wanted); elsewhere VCM / BIDIR relMSE at equal
    CPU time T (<= 1.5 wanted)."""
    rows = []
    if "VCM" not in method_names or "BIDIR" not in method_names:
        return dict(rows=rows, table="")
    for n in names:
        rn = [r for r in runs if r["scene"] == n and r["method"] != "CYCLES"]
        B = max(r["budget"] for r in rn)
        T = float(np.median([r["time"] for r in rn if r["budget"] == B]))
        rb = [r for r in rn if r["method"] == "BIDIR"]
        rv = [r for r in rn if r["method"] == "VCM"]
        eb, ev = _log_error_at(rb, T), _log_error_at(rv, T)
        Tb = float(np.median([r["time"] for r in rb if r["budget"] == B]))
        t_reach = _time_to_reach(rv, _log_error_at(rb, Tb))
        rows.append(dict(scene=n, time=T, bidir=float(np.exp(eb)), vcm=float(np.exp(ev)),
                         ratio=float(np.exp(ev - eb)), bidir_time=Tb, vcm_time_to_bidir=t_reach,
                         time_ratio=t_reach / Tb))
    lines = ["VCM targets (relMSE, log-log interpolated): VCM / BIDIR at equal CPU time T "
             f"(<= 1.5 wanted, except {VCM_SCENE}); time VCM needs for BIDIR's error at "
             f"BIDIR's largest budget / that time ({VCM_SCENE}: <= 0.2 wanted)",
             f"{'scene':<14}{'T [s]':>7}{'BIDIR':>10}{'VCM':>10}{'VCM/BIDIR':>10}{'time ratio':>11}"]
    for r in rows:
        lines.append(f"{r['scene']:<14}{r['time']:>7.2f}{r['bidir']:>10.3g}{r['vcm']:>10.3g}"
                     f"{r['ratio']:>10.2f}{r['time_ratio']:>11.3f}")
    return dict(rows=rows, table="\n".join(lines))


def stability_table(stability, names, method_names) -> str:
    short = {"stable": "stable", "plateau (bias?)": "PLATEAU", "fireflies": "FIREFLIES",
             "NaN/Inf": "NAN", "slow (slope > -0.6)": "slow", "unsettled (slope < -1.4)": "unsettled",
             "n/a": "n/a"}
    col = max(len(m) for m in method_names) + 1
    cw = 17
    lines = ["stability: verdict and slope of log(MSE) against log(CPU time)",
             "(PLATEAU = plateau (bias?); FIREFLIES = >0.1% pixels above 10x the reference, or "
             "the error jumped up; unsettled = slope < -1.4; slow = slope > -0.6)",
             " " * col + "".join(f"{n[:cw - 1]:>{cw}}" for n in names)]
    for m in method_names:
        cells = []
        for n in names:
            a = stability[n][m]
            s = "nan" if not np.isfinite(a["slope"]) else f"{a['slope']:+.2f}"
            cells.append(f"{short.get(a['verdict'], a['verdict'])} {s}"[:cw - 1].rjust(cw))
        lines.append(f"{m:<{col}}" + "".join(cells))
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# pictures

def plots(result, refs, strips, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker

    runs = result["runs"]
    names = result["config"]["scenes"]
    mnames = result["config"]["methods"]
    cmap = plt.get_cmap("tab20")
    colors = {m: cmap(i % 20) for i, m in enumerate(mnames)}
    style = {m: (":" if m.endswith(" RANDOM") else "-" if m in ("PATH", "CYCLES", "LIGHT HULL+PRODUCT", "BIDIR", "VCM")
                 else "--") for m in mnames}

    def draw(ax, name, legend=False, small=False):
        for m in mnames:
            rs = sorted((r for r in runs if r["scene"] == name and r["method"] == m),
                        key=lambda r: r["time"])
            if not rs:
                continue
            t = [r["time"] for r in rs]
            e = [max(r["rel_mse"], 1e-12) for r in rs]
            v = result["stability"][name][m]["verdict"]
            ax.loglog(t, e, style[m], marker="o", ms=3, color=colors[m], lw=1.5 if style[m] == "-" else 1,
                      label=m if small else f"{m} ({v})")
        tt = np.array([min(r["time"] for r in runs), max(r["time"] for r in runs)])
        e0 = np.median([r["rel_mse"] for r in runs if r["scene"] == name])
        ax.loglog(tt, e0 * (tt / tt.mean()) ** -1, ":", color="gray", lw=1, label="slope -1")
        ax.set_title(name if small else f"{name}: {result['config']['breaks'][name]}",
                     fontsize=8 if small else 9, wrap=True)
        ax.xaxis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        ax.set_xlabel("CPU time [s]", fontsize=8)
        ax.set_ylabel("relMSE", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
        if legend:
            ax.legend(fontsize=7)

    for name in names:
        fig, ax = plt.subplots(figsize=(7, 4.8))
        draw(ax, name, legend=True)
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"chart_{name}.png"), dpi=100)
        plt.close(fig)

    ncol = min(5, len(names))
    nrow = (len(names) + ncol - 1) // ncol
    fig, axs = plt.subplots(nrow, ncol, figsize=(3.3 * ncol, 2.9 * nrow + 0.9), squeeze=False)
    for ax, name in zip(axs.ravel(), names):
        draw(ax, name, small=True)
    for ax in axs.ravel()[len(names):]:
        ax.axis("off")
    h, l = axs.ravel()[0].get_legend_handles_labels()
    m = result["machine"]
    fig.legend(h, l, loc="lower center", ncol=min(len(l), 8), fontsize=8)
    fig.suptitle(f"relMSE against CPU time ({result['mode']}, {result['config']['resolution'][0]}x"
                 f"{result['config']['resolution'][1]}; {m['cpu']}, {m['cores']} cores, "
                 f"{result['made']})", fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 0.97))
    fig.savefig(os.path.join(out, "overview.png"), dpi=100)
    plt.close(fig)

    B = result["config"]["budgets"][-1]
    for name in names:
        ref = refs[name]["ref"]
        ex = metrics.display_exposure(ref)
        items = [("reference", ref, None)] + [(m, strips[name][m], next(
            r for r in runs if r["scene"] == name and r["method"] == m and r["budget"] == B))
            for m in mnames if m in strips[name]]
        fig, axs = plt.subplots(1, len(items), figsize=(2.0 * len(items), 2.0), squeeze=False)
        for ax, (label, img, r) in zip(axs[0], items):
            ax.imshow(metrics.tonemap(img, ex), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            sub = "" if r is None else f"\n{r['time']:.2f} cpu-s, relMSE {r['rel_mse']:.2g}"
            ax.set_title(label + sub, fontsize=6)
        fig.suptitle(f"{name}: equal budget ({B:g} s time limit; Cycles: samples for the same "
                     f"median CPU time)", fontsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"strip_{name}.png"), dpi=110)
        plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description="speed against accuracy chart")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--full", action="store_true", help="all 12 LIGHT variants, longer ladder")
    g.add_argument("--tiny", action="store_true", help="2 scenes, 2 budgets, 16x12 (tests)")
    ap.add_argument("--scenes", default="", help="comma-separated subset")
    ap.add_argument("--out", default=OUT)
    ap.add_argument("--no-cycles", action="store_true")
    ap.add_argument("--target-seeds", type=int, default=None,
                    help="seeds of the BIDIR target table's runs at the largest budget "
                         "(default: 4; tiny: 2)")
    ap.add_argument("--no-random", action="store_true",
                    help="skip the RANDOM-sampler rows (PATH, LIGHT BOXES+PRODUCT)")
    a = ap.parse_args(argv)
    mode = "full" if a.full else "tiny" if a.tiny else "quick"
    names = [n for n in a.scenes.split(",") if n] or None
    if a.tiny and names is None:
        names = ["furnace", "flat"]
    run(mode, names, a.out, cycles=not a.no_cycles, log=lambda s: print(s, flush=True),
        random_rows=not a.no_random, target_seeds=a.target_seeds)


if __name__ == "__main__":
    main()
