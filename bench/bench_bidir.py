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

``--fractions``: BIDIR at the fixed light fractions c = 0, 1/4, 1 and the
automatic one (``bidir_light_fraction``), the same numbers per run, with the
pilot's choice.

``--work [SIZES]``: the pilot's cost model (bidir.COST_*): BIDIR at c = 0,
1/4, 1 (4 spp, median of 3 seeds, one thread, process time without setup) on
each scene at each size (default 80x60,160x120,320x240), and a least-squares
fit of the time to the counted work (camera vertices and bounces on PATH's
loop at c = 0; on BIDIR's loop, light vertices, connection pairs and
light-side calls at c > 0; camera samples for both), printed with each render's
model/measured ratio.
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
from engine.core.renderer import render  # noqa: E402
from engine.core.settings import RenderSettings  # noqa: E402


def rel_err(img, ref):
    return ((img - ref) ** 2 / (ref ** 2 + 0.01)).mean(axis=2)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["caustic", "sky_sun", "furnace"])
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--heuristics", action="store_true")
    ap.add_argument("--fractions", action="store_true")
    ap.add_argument("--work", nargs="?", const="80x60,160x120,320x240", default=None)
    a = ap.parse_args(argv)
    if a.work:
        return work_fit(a.scenes, a.work)
    for name in a.scenes:
        ref_full, _ = load_reference(name)
        ref = metrics.downsample(ref_full, 2)
        H, W = ref.shape[:2]
        sd = scenes.export(name, W, H)
        mask = metrics.direct_view(sd)
        print(f"{name} ({W}x{H}, {a.spp} spp, {a.seeds} seeds)")
        runs = [("PATH", {}), ("LIGHT", {}), ("BIDIR", {})]
        if a.heuristics:
            runs = [("BIDIR", dict(bidir_heuristic="POWER")), ("BIDIR", dict(bidir_heuristic="BALANCE"))]
        if a.fractions:
            runs = [("PATH", {})] + [("BIDIR", dict(bidir_light_fraction=c))
                                     for c in (0.0, 0.25, 1.0, -1.0)]
        for method, kw in runs:
            e_all, e_dir, e_spec, cpu, chosen = [], [], [], 0.0, []
            for seed in range(a.seeds):
                c0 = time.process_time()
                # in this process (no worker processes), so process_time counts the work
                r = render(sd, RenderSettings(method=method, samples=a.spp, seed=seed, threads=1,
                                              **kw), processes=False)
                img = r.image.astype(np.float64)
                cpu += time.process_time() - c0
                chosen.append(r.stats.get("bidir_light_fraction"))
                e = rel_err(img, ref)
                e_all.append(e.mean())
                e_dir.append(e[mask].mean())
                e_spec.append(e[~mask].mean() if (~mask).any() else 0.0)
            label = method + "".join(f" {v}" for v in kw.values())
            if "bidir_light_fraction" in kw:
                label += f" (c {sorted(set(chosen))})"
            print(f"  {label:14s} relMSE {np.mean(e_all):.3g} (median {np.median(e_all):.3g}; "
                  f"direct {np.mean(e_dir):.3g}, through specular {np.mean(e_spec):.3g}), "
                  f"CPU per spp {cpu / a.seeds / a.spp * 1000:.0f} ms", flush=True)


def work_fit(names, sizes):
    """Fit bidir.COST_* (microseconds per unit) to measured BIDIR renders."""
    rows = []
    for size in sizes.split(","):
        W, H = (int(x) for x in size.split("x"))
        for name in names:
            sd = scenes.export(name, W, H)
            render(sd, RenderSettings(method="BIDIR", samples=1, threads=1, bidir_light_fraction=1.0),
                   processes=False)                                # warm-up
            full = None
            for c in (1.0, 0.25, 0.0):
                ts = []
                for seed in range(3):
                    t0 = time.process_time()
                    r = render(sd, RenderSettings(method="BIDIR", samples=4, threads=1, seed=seed,
                                                  bidir_light_fraction=c), processes=False)
                    ts.append(time.process_time() - t0 - r.stats["setup_seconds"])
                w = np.array(r.stats.get("work", [0] * 6), np.float64)
                if c == 1.0:
                    full = w
                if c == 0.0:         # PATH's loop counts nothing: c = 1's camera counts
                    w = full * np.array([1, 0, 0, 0, 1, 1])
                rows.append((name, W, H, c, float(np.median(ts)), w))
    groups = [("c = 0 (PATH's loop)", [r for r in rows if r[3] == 0], [5, 0, 4],
               ["COST_PATH_SAMPLE", "COST_PATH_VERTEX", "COST_PATH_CALL"]),
              ("c > 0", [r for r in rows if r[3] > 0], [5, 0, 4, 1, 2, 3],
               ["COST_BIDIR_SAMPLE", "COST_BIDIR_VERTEX", "COST_BIDIR_CALL", "COST_LIGHT_VERTEX",
                "COST_PAIR", "COST_LIGHT_CALL"])]
    for label, sel, cols, names_ in groups:
        # light vertices as counted at that c (the pilot counts them at c = 1 and scales by c)
        A = np.array([[r[5][k] for k in cols] for r in sel])
        b = np.array([r[4] for r in sel])
        x = np.linalg.lstsq(A, b, rcond=None)[0]
        print(f"{label}: " + ", ".join(f"{n} {v * 1e6:.3g} us" for n, v in zip(names_, x)))
        for r, p in zip(sel, A @ x):
            print(f"  {r[0]:14s} {r[1]}x{r[2]:<4d} c {r[3]:.2f}  {r[4]:.3f} s, model {p:.3f} s "
                  f"({p / r[4]:.2f}x)")


if __name__ == "__main__":
    main()
