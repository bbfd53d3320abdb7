"""VCM's automatic merge radius, measured: relMSE against the bench
reference at a fixed time budget for r0 = k x the automatic radius
(engine/core/vcm.py, ``automatic_radius``), beside BIDIR, per scene.

    .venv/bin/python bench/bench_vcm_radius.py [--budget 1.0] [--seeds 3]
        [--scenes sparse,furnace,caustic_glass,sky_sun] [--factors 1,0.5,0.25,0.125]

80x60, BOXES + PRODUCT, time limit per render (wall clock, so run it on a
quiet machine), median relMSE over the seeds and the ratio to BIDIR's.
"""
import argparse
import os
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budget", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--scenes", default="sparse,furnace,caustic_glass,sky_sun")
    ap.add_argument("--factors", default="1,0.5,0.25,0.125")
    a = ap.parse_args()
    from bench import metrics, scenes
    from bench.references import load_reference
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    factors = [float(f) for f in a.factors.split(",")]
    print(f"budget {a.budget} s per render, {a.seeds} seeds, load average "
          f"{os.getloadavg()[0]:.2f}")
    for name in a.scenes.split(","):
        sd = scenes.export(name, 80, 60)
        ref = metrics.downsample(load_reference(name)[0], 2)
        r0 = render(sd, RenderSettings(method="VCM", samples=1, seed=99)).stats["vcm_radius0"]
        rows = []
        for label, method, k in [("BIDIR", "BIDIR", 0.0)] + [(f"VCM r0 x {f:g}", "VCM", f)
                                                            for f in factors]:
            errs, spp = [], []
            for seed in range(a.seeds):
                s = RenderSettings(method=method, samples=1_000_000, time_limit=a.budget,
                                   seed=seed + 1, plane_domain="BOXES",
                                   direction_sampling="PRODUCT", vcm_radius=r0 * k)
                r = render(sd, s)
                errs.append(metrics.rel_mse(r.image.astype(np.float64), ref))
                spp.append(r.stats["samples_per_pixel"])
            rows.append((label, float(np.median(errs)), float(np.mean(spp))))
        print(f"{name}: automatic r0 {r0:.4g}")
        for label, e, n in rows:
            print(f"   {label:14s} relMSE {e:.4g}  ({n:.0f} spp)  / BIDIR {e / rows[0][1]:.2f}")


if __name__ == "__main__":
    main()
