"""BIDIR against PATH and LIGHT at equal samples, and power against balance.

    .venv/bin/python bench/bench_bidir.py [--spp 8] [--seeds 4] [scene ...]

For each bench scene (default: caustic sky_sun furnace) at 80x60 against the
committed reference averaged down 2x:
- relMSE of PATH, LIGHT and BIDIR, over all pixels and split into the pixels
  whose centre sees a diffuse surface or the sky first ("direct") and the
  rest (seen through mirrors or glass), and the CPU time per sample
  (``threads=1`` in this process, no worker processes, whose CPU time
  process_time would not see; process time, setup included; one BLAS
  thread, as in a worker: numpy's OpenBLAS pool otherwise adds a second
  core's CPU to every thread render, e.g. 62 against 33 ms per BIDIR sample
  on sky_sun, for 1.0-1.5x less wall time);
- ``--heuristics``: BIDIR's relMSE with the POWER and the BALANCE heuristic
  on the same seeds (the cost is the same).
These are the equal-sample numbers quoted in the README's BIDIR section.
"""
from __future__ import annotations

import os

# As in a render worker (worker_main.py): one BLAS thread, set before numpy loads.
for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import metrics, scenes  # noqa: E402
from bench.references import load_reference  # noqa: E402
from engine.core.context import RenderContext  # noqa: E402
from engine.core.renderer import render  # noqa: E402
from engine.core.scene_data import DIFFUSE  # noqa: E402
from engine.core.settings import RenderSettings  # noqa: E402


def direct_view(sd):
    ctx = RenderContext(sd, RenderSettings())
    cam = ctx.camera
    pix = np.arange(cam.num_pixels)
    o, d = cam.generate_rays(pix % cam.width + 0.5, pix // cam.width + 0.5)
    h = ctx.accel.intersect(o, d)
    kind = ctx.mat_kind[ctx.accel.material[h.prim]]
    return ((~h.hit) | (kind == DIFFUSE)).reshape(cam.height, cam.width)


def rel_err(img, ref):
    return ((img - ref) ** 2 / (ref ** 2 + 0.01)).mean(axis=2)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["caustic", "sky_sun", "furnace"])
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--heuristics", action="store_true")
    a = ap.parse_args(argv)
    for name in a.scenes:
        ref_full, _ = load_reference(name)
        ref = metrics.downsample(ref_full, 2)
        H, W = ref.shape[:2]
        sd = scenes.export(name, W, H)
        mask = direct_view(sd)
        print(f"{name} ({W}x{H}, {a.spp} spp, {a.seeds} seeds)")
        runs = [("PATH", {}), ("LIGHT", {}), ("BIDIR", {})]
        if a.heuristics:
            runs = [("BIDIR", dict(bidir_heuristic="POWER")), ("BIDIR", dict(bidir_heuristic="BALANCE"))]
        for method, kw in runs:
            e_all, e_dir, e_spec, cpu = [], [], [], 0.0
            for seed in range(a.seeds):
                c0 = time.process_time()
                # in this process (no worker processes), so process_time counts the work
                img = render(sd, RenderSettings(method=method, samples=a.spp, seed=seed, threads=1,
                                                **kw), processes=False).image.astype(np.float64)
                cpu += time.process_time() - c0
                e = rel_err(img, ref)
                e_all.append(e.mean())
                e_dir.append(e[mask].mean())
                e_spec.append(e[~mask].mean() if (~mask).any() else 0.0)
            label = method + (f" {kw['bidir_heuristic']}" if kw else "")
            print(f"  {label:14s} relMSE {np.mean(e_all):.3g} (median {np.median(e_all):.3g}; "
                  f"direct {np.mean(e_dir):.3g}, through specular {np.mean(e_spec):.3g}), "
                  f"CPU per spp {cpu / a.seeds / a.spp * 1000:.0f} ms", flush=True)


if __name__ == "__main__":
    main()
