"""Where QMC stops helping: SOBOL with hashed uniforms past vertex v (issue 9).

Per-sample variance (K seeds at N spp, per-pixel variance over the seeds x N)
of the core test scenes (tests/scenes.py, no bpy) for SobolSampler with
``qmc_dims`` = 8 (only the film and the emission are QMC), the default
``sampler.QMC_DIMS`` (through vertex ``QMC_VERTICES``) and 10^6 (every
dimension QMC).

    .venv/bin/python bench/bench_qmc_depth.py [--size 48x36] [--samples 32] [--seeds 4]
"""
import argparse
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for p in (REPO, os.path.join(REPO, "tests")):
    if p not in sys.path:
        sys.path.insert(0, p)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="48x36")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--seeds", type=int, default=4)
    a = ap.parse_args()
    import scenes
    from engine.core import sampler as S
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    W, H = (int(v) for v in a.size.split("x"))
    n = a.samples
    print(f"{W}x{H}, {n} spp, {a.seeds} seeds; per-sample variance (render seconds)")
    for name in ("scene_sun_diffuse", "scene_glass", "furnace_scene"):
        sc = getattr(scenes, name)(width=W, height=H)
        for method in ("PATH", "LIGHT"):
            cells = []
            for qd in (8, S.QMC_DIMS, 10 ** 6):
                t0 = time.perf_counter()
                imgs = [render(sc, RenderSettings(method=method, samples=n, seed=s),
                               sampler=S.SobolSampler(s, qmc_dims=qd)).image
                        for s in range(a.seeds)]
                v = np.stack(imgs).astype(np.float64).var(axis=0, ddof=1).mean() * n
                cells.append(f"qmc_dims {qd}: {v:.4g} ({time.perf_counter() - t0:.1f} s)")
            print(f"{name:18s} {method:5s} " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
