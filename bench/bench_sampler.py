"""SOBOL against RANDOM (and Cycles) at equal samples and at equal time (issue 9).

For every scene of bench/scenes.py and each method, side by side in one run:
- per-sample variance: R independent seeds at N spp, the unbiased per-pixel
  variance over the seeds, averaged over pixels and channels, times N (for
  independent samples this is the variance of one sample; for QMC it is the
  variance at N spp expressed per sample, so it shows the gain at N);
- inefficiency = variance x seconds per sample (the MSE reached in one
  second of render time; lower is better): the equal-time comparison;
- Cycles (bpy, the settings of bench/references.cycles_setup: BOX 1 px
  filter, no denoising, clamping or adaptive sampling, same bounce limit)
  at the same N for PATH.
``--direct`` adds the direct-light-only renders (max_bounces 0: one surface
vertex; LIGHT's photons are connected once) of the LIGHT target.

    .venv/bin/python bench/bench_sampler.py [--size 96x72] [--samples 64] [--seeds 2]
        [--scenes a,b] [--methods PATH,LIGHT] [--no-cycles] [--direct]

Writes bench/out/sampler.json and prints markdown tables.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

OUT = os.path.join(REPO, "bench", "out")


def per_sample_variance(images, n):
    a = np.stack(images).astype(np.float64)
    return float(a.var(axis=0, ddof=1).mean() * n)


def planelight_runs(sd, method, sampler, n, seeds, max_bounces=8):
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    imgs, secs = [], []
    for seed in seeds:
        r = render(sd, RenderSettings(method=method, samples=n, seed=seed, sampler=sampler,
                                      max_bounces=max_bounces))
        imgs.append(r.image)
        secs.append(r.stats["wall_seconds"])
    return imgs, float(np.median(secs))


def cycles_runs(name, W, H, n, seeds):
    from bench import scenes
    from bench.references import cycles_render
    scene = scenes.build(name, W, H)
    imgs, secs = [], []
    for seed in seeds:
        img, wall = cycles_render(scene, n, seed=seed)
        imgs.append(img)
        secs.append(wall)
    c = scene.cycles
    info = {k: str(getattr(c, k)) for k in ("sampling_pattern", "light_sampling_threshold",
                                            "use_light_tree", "min_light_bounces",
                                            "scrambling_distance", "auto_scrambling_distance")
            if hasattr(c, k)}
    return imgs, float(np.median(secs)), info


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="96x72")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--scenes", default="")
    ap.add_argument("--methods", default="PATH,LIGHT")
    ap.add_argument("--no-cycles", action="store_true")
    ap.add_argument("--direct", action="store_true", help="also direct light (max_bounces 0)")
    ap.add_argument("--direct-scenes", default="flat,sky_sun")
    ap.add_argument("--out", default=os.path.join(OUT, "sampler.json"))
    a = ap.parse_args(argv)
    from bench import scenes
    W, H = (int(v) for v in a.size.split("x"))
    names = [s for s in a.scenes.split(",") if s] or list(scenes.NAMES)
    methods = [m for m in a.methods.split(",") if m]
    seeds = list(range(1, a.seeds + 1))
    n = a.samples
    t_start = time.perf_counter()
    rows = []

    def row(scene, method, sampler, imgs, sec, bounces="all", **extra):
        v = per_sample_variance(imgs, n)
        r = dict(scene=scene, method=method, sampler=sampler, bounces=bounces, variance=v,
                 seconds=sec, sec_per_sample=sec / n, inefficiency=v * sec / n,
                 mean=float(np.mean(imgs)), **extra)
        rows.append(r)
        print(f"{scene:9s} {method:5s} {sampler:6s} {bounces:6s} var/sample {v:10.4g} "
              f"{sec:6.2f} s  ineff {r['inefficiency']:10.4g}  mean {r['mean']:.4g}", flush=True)

    cycles_info = None
    for name in names:
        sd = scenes.export(name, W, H)
        for method in methods:
            for sampler in ("SOBOL", "RANDOM"):          # interleaved, same machine load
                imgs, sec = planelight_runs(sd, method, sampler, n, seeds)
                row(name, method, sampler, imgs, sec)
        if not a.no_cycles and not scenes.SPECS[name].caustics:
            imgs, sec, cycles_info = cycles_runs(name, W, H, n, [11 + s for s in seeds])
            row(name, "CYCLES", "cycles", imgs, sec)
        if a.direct and name in a.direct_scenes.split(","):
            for method in methods:
                for sampler in ("SOBOL", "RANDOM"):
                    imgs, sec = planelight_runs(sd, method, sampler, n, seeds, max_bounces=0)
                    row(name, method, sampler, imgs, sec, bounces="direct")

    def get(scene, method, sampler, bounces="all"):
        for r in rows:
            if (r["scene"], r["method"], r["sampler"], r["bounces"]) == (scene, method, sampler,
                                                                          bounces):
                return r
        return None

    lines = [f"{W}x{H}, {n} spp, {len(seeds)} seeds per row; variance per sample "
             f"(SOBOL/RANDOM ratio, < 1 = SOBOL better) and inefficiency (variance x s/sample)",
             "",
             "| scene | method | var SOBOL | var RANDOM | var ratio | ineff ratio | "
             "PATH SOBOL / Cycles var |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for name in names:
        cy = get(name, "CYCLES", "cycles")
        for method in methods:
            for b in ("all", "direct"):
                s, r = get(name, method, "SOBOL", b), get(name, method, "RANDOM", b)
                if s is None or r is None:
                    continue
                cyc = ""
                if method == "PATH" and b == "all" and cy is not None:
                    cyc = f"{s['variance'] / max(cy['variance'], 1e-300):.2f}"
                label = method if b == "all" else f"{method} direct"
                lines.append(f"| {name} | {label} | {s['variance']:.4g} | {r['variance']:.4g} | "
                             f"{s['variance'] / max(r['variance'], 1e-300):.2f} | "
                             f"{s['inefficiency'] / max(r['inefficiency'], 1e-300):.2f} | {cyc} |")
    table = "\n".join(lines)
    print()
    print(table)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"size": [W, H], "samples": n, "seeds": seeds, "rows": rows, "table": table,
                   "cycles_settings": cycles_info, "seconds": time.perf_counter() - t_start,
                   "command": "python bench/bench_sampler.py " + " ".join(
                       argv if argv is not None else sys.argv[1:]),
                   "made": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, f, indent=1)
    print(f"\ndone in {time.perf_counter() - t_start:.0f} s -> {a.out}")


if __name__ == "__main__":
    main()
