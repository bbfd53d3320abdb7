"""Equal-time ratios from a chart's results.json (the README's summary figures).

    .venv/bin/python bench/chart_ratios.py [bench/out/results.json]

Per scene, at the median CPU time T of the Planelight runs at the largest
budget (as the chart's BIDIR table), relMSE log-log interpolated along each
ladder (``chart._log_error_at``): PATH / best LIGHT variant, PATH SOBOL /
PATH RANDOM, and PATH, BIDIR and VCM over Cycles.
"""
import json
import math
import os
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench.chart import _log_error_at  # noqa: E402


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    path = argv[0] if argv else os.path.join(REPO, "bench", "out", "results.json")
    runs = json.load(open(path))["runs"]
    names = list(dict.fromkeys(r["scene"] for r in runs))
    print(f"{'scene':14s} {'T':>5s} {'PATH/LIGHT':>10s} {'SOBOL/RND':>9s} {'PATH/CYC':>8s} "
          f"{'BIDIR/CYC':>9s} {'VCM/CYC':>8s}  best LIGHT")
    for n in names:
        rn = [r for r in runs if r["scene"] == n]
        own = [r for r in rn if r["method"] != "CYCLES"]
        B = max(r["budget"] for r in own)
        T = float(np.median([r["time"] for r in own if r["budget"] == B]))

        def err(m):
            rs = [r for r in rn if r["method"] == m]
            return math.exp(_log_error_at(rs, T)) if rs else float("nan")
        lights = sorted({r["method"] for r in own if r["method"].startswith("LIGHT")})
        best = min(lights, key=err)
        e = {m: err(m) for m in ("PATH", "PATH RANDOM", "BIDIR", "VCM", "CYCLES")}
        print(f"{n:14s} {T:5.2f} {e['PATH'] / err(best):10.3g} {e['PATH'] / e['PATH RANDOM']:9.2f} "
              f"{e['PATH'] / e['CYCLES']:8.2f} {e['BIDIR'] / e['CYCLES']:9.2f} "
              f"{e['VCM'] / e['CYCLES']:8.2f}  {best}")


if __name__ == "__main__":
    main()
