"""Power of the LIGHT = PATH checks (tests/test_light_vs_path.py, issue 8).

For every case of the test: the z of the correct light tracer against PATH,
the z a 5% error in the light-traced part can expect (``stats.power_z``), the
z the 5% twin fails by, and the seconds spent; then the z of every
physically meaningful twin.  Usage:

    .venv/bin/python bench/bench_power.py [--scale 1.0] [--cases sparse,occluder]

``--scale`` multiplies every LIGHT case's samples (to size cases).
"""
import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import test_light_vs_path as t  # noqa: E402
from stats import agree, flux_scaled, power_z, wrong_light_tracer, z_scores  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--cases", default="")
    ap.add_argument("--no-twins", action="store_true")
    args = ap.parse_args()
    only = set(filter(None, args.cases.split(",")))
    for case in t.CASES:
        if only and case[0] not in only:
            continue
        case = case[:4] + (max(1, round(case[4] * args.scale)),)
        t0 = time.perf_counter()
        a = t.path_regions(case[0])
        t1 = time.perf_counter()
        b = t.light_regions(case)
        b5 = t.light_regions(case, flux_scaled(1.05))
        t2 = time.perf_counter()
        print(f"{case[0]:12s} {case[1]:5s} {case[2]:9s} K={case[3]} spp={case[4]:4d}  "
              f"z={z_scores(a, b).max():5.2f}  power={power_z(a, b, b5):5.2f}  "
              f"twin5%={z_scores(a, b5).max():5.2f} ({'fails' if not agree(a, b5) else 'PASSES'})  "
              f"path {t1 - t0:5.1f} s  light {t2 - t1:5.1f} s", flush=True)
    if args.no_twins:
        return
    for case, what, edit in t.TWINS:
        if only and case[0] not in only:
            continue
        t0 = time.perf_counter()
        ok, z = t.rejects(case, wrong_light_tracer(edit))
        print(f"twin {case[0]:12s} {case[1]:5s} {case[2]:9s} spp={case[4]:3d} {what:38s} "
              f"z={z.max():7.2f} ({'PASSES' if ok else 'fails'})  "
              f"{time.perf_counter() - t0:5.1f} s", flush=True)


if __name__ == "__main__":
    main()
