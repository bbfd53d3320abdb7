"""Plane regions x direction densities on the sparse, flat and caustic scenes.

For every variant: photons per second, share of photons that hit the scene,
MSE against a long reference (its own noise subtracted), and the
inefficiency MSE x time relative to DISK + LUMINANCE measured in the same
run.  Lower inefficiency is better.  Usage:

    .venv/bin/python bench/bench_light.py [--samples 32] [--ref-samples 512] [--size 48x36]
"""
import argparse
import itertools
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import scenes  # noqa: E402  (array-built scenes shared with the tests)
from engine.core.renderer import render  # noqa: E402
from engine.core.settings import RenderSettings  # noqa: E402

PLANES = ("DISK", "RECT", "HULL", "BOXES")
DIRS = ("UNIFORM", "LUMINANCE", "PRODUCT")
SCENES = {"sparse": scenes.scene_sparse, "flat": scenes.scene_flat, "caustic": scenes.scene_caustic}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--ref-samples", type=int, default=512)
    ap.add_argument("--size", default="48x36")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (median)")
    args = ap.parse_args()
    W, H = (int(v) for v in args.size.split("x"))
    print(f"{'scene':8s} {'plane':6s} {'direction':10s} {'photons/s':>10s} {'hit':>6s} "
          f"{'MSE':>10s} {'time s':>7s} {'ineff.':>7s}")
    for name, make in SCENES.items():
        sc = make(width=W, height=H)
        refs = [render(sc, RenderSettings(method="LIGHT", samples=args.ref_samples, seed=s,
                                          plane_domain="HULL", direction_sampling="PRODUCT")).image
                for s in (1001, 1002)]
        ref = 0.5 * (refs[0] + refs[1]).astype(np.float64)
        ref_var = float(((refs[0] - refs[1]).astype(np.float64) ** 2).mean() / 4)
        rows = []
        for plane, dirs in itertools.product(PLANES, DIRS):
            times, errs, stats = [], [], None
            for rep in range(args.repeats):
                r = render(sc, RenderSettings(method="LIGHT", samples=args.samples, seed=7 + rep,
                                              plane_domain=plane, direction_sampling=dirs))
                times.append(r.stats["wall_seconds"])
                errs.append(float(((r.image - ref) ** 2).mean()) - ref_var)
                stats = r.stats
            t = float(np.median(times))
            e = float(np.mean(errs))
            rows.append((plane, dirs, stats["light_paths"] / t, stats["photon_hit_share"], e, t))
        base = next(r for r in rows if r[0] == "DISK" and r[1] == "LUMINANCE")
        for plane, dirs, pps, hit, e, t in rows:
            ineff = (e * t) / (base[4] * base[5])
            print(f"{name:8s} {plane:6s} {dirs:10s} {pps:10.0f} {hit:6.3f} {e:10.4g} {t:7.2f} {ineff:7.3f}")
        print(f"# {name}: reference noise variance {ref_var:.3g}, {W}x{H}, {args.samples} spp, "
              f"median of {args.repeats} timings", flush=True)


if __name__ == "__main__":
    main()
