"""Fresnel splitting (``glass_split``) against drawn glass lobes, at equal samples.

    .venv/bin/python bench/bench_split.py [--spp 16] [--seeds 16] [--methods PATH,BIDIR]
        [scene ...]

Per bench scene (default caustic caustic_glass textured) at 80x60, per method,
``--seeds`` renders with one glass lobe drawn and as many with both split, the
same seeds, on one thread in this process (``processes=False``, one BLAS
thread), so process time counts the work:
- the per-pixel variance over the seeds, split over drawn: its median and
  quartiles over the pixels whose centre sees glass, a mirror or glossy metal
  first ("through glass"; textured's are its metal sphere: no glass, so
  splitting changes nothing there), and the median over the others (1 where
  the camera sees no glass before a diffuse vertex);
- relMSE against the committed reference (averaged down 2x), mean and median
  over the seeds, through glass and in all;
- CPU seconds per render (setup included).
The variance ratio is the robust figure: through glass the relMSE of a few
seeds is set by single rare samples (a sub-pixel glint, a caustic seen
through the ball), which splitting does not make rarer.
"""
from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench.bench_bidir import rel_err  # noqa: E402
from bench.metrics import direct_view  # noqa: E402
from bench.bench_equal_time import reference  # noqa: E402
from engine.core.renderer import render  # noqa: E402
from engine.core.settings import RenderSettings  # noqa: E402


def runs(sd, ref, method, spp, seeds, split):
    imgs, errs, cpu = [], [], 0.0
    for seed in seeds:
        c0 = time.process_time()
        r = render(sd, RenderSettings(method=method, samples=spp, seed=seed, threads=1,
                                      glass_split=split), processes=False)
        cpu += time.process_time() - c0
        img = r.image.astype(np.float64)
        imgs.append(img.mean(axis=2))
        errs.append(rel_err(img, ref))
    return np.array(imgs), np.array(errs), cpu / len(seeds)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["caustic", "caustic_glass", "textured"])
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--seed0", type=int, default=400)
    ap.add_argument("--methods", default="PATH,BIDIR")
    a = ap.parse_args(argv)
    seeds = range(a.seed0, a.seed0 + a.seeds)
    print(f"{a.spp} spp, seeds {a.seed0}-{a.seed0 + a.seeds - 1}, load average "
          f"{os.getloadavg()[0]:.2f}")
    for name in a.scenes:
        ref, sd = reference(name)
        glass = ~direct_view(sd)
        print(f"{name}: {glass.sum()} of {glass.size} pixels through glass")
        for method in a.methods.split(","):
            d_img, d_err, d_cpu = runs(sd, ref, method, a.spp, seeds, False)
            s_img, s_err, s_cpu = runs(sd, ref, method, a.spp, seeds, True)
            v_d, v_s = d_img.var(axis=0, ddof=1), s_img.var(axis=0, ddof=1)
            live = v_d > 0
            rg = v_s[glass & live] / v_d[glass & live]
            ro = v_s[~glass & live] / v_d[~glass & live]
            q = np.percentile(rg, [25, 50, 75]) if len(rg) else [np.nan] * 3

            def errs(e):
                whole = e.mean(axis=(1, 2))
                through = e[:, glass].sum(axis=1) / glass.size
                return (f"relMSE mean {whole.mean():.3g} median {np.median(whole):.3g} "
                        f"(through glass {through.mean():.3g} / {np.median(through):.3g})")
            print(f"  {method:6s} variance split/drawn through glass: median {q[1]:.3f} "
                  f"(quartiles {q[0]:.3f}-{q[2]:.3f}), elsewhere {np.median(ro):.3f}; "
                  f"CPU per render {d_cpu:.2f} / {s_cpu:.2f} s", flush=True)
            print(f"         drawn: {errs(d_err)}")
            print(f"         split: {errs(s_err)}", flush=True)


if __name__ == "__main__":
    main()
