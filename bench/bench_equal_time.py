"""Equal-time renders over several seeds, and where one render's error sits.

    .venv/bin/python bench/bench_equal_time.py [--time 2] [--seeds 6] [--seed0 300]
        [--methods PATH,LIGHT,BIDIR,VCM] [--fractions] [--split] [scene ...]
    .venv/bin/python bench/bench_equal_time.py --where --samples 142 --seed0 103 caustic

Default: per scene (default caustic caustic_glass) and method, renders at a
wall-clock limit (``time_limit``, default settings, worker processes) at
80x60 against the committed reference averaged down 2x; prints the relMSE's
mean, median, min and max over the seeds and the mean worker CPU seconds.
The chart measures one seed per budget; this shows how far one run is from
the mean on scenes whose error is a rare firefly.
``--fractions``: BIDIR at the fixed light fractions 0, 1/16, 1/4, 1/2, 1
(and PATH, LIGHT) instead of the methods.
``--pilot``: the automatic BIDIR's pilot on ``--seeds`` seeds from
``--seed0`` (8 samples, 80x60): its choice, and per light fraction the
median of its predicted relMSE x cost over c = 0's.
``--split``: every method twice, with one glass lobe drawn (``glass_split``
off, as before Fresnel splitting) and with both lobes split.
``--where``: one BIDIR render of ``--samples`` passes (seed ``--seed0``)
with strategy images; prints the pixels holding the most relMSE, each with
its three largest strategies (s, t).
"""
import argparse
import os
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import metrics, scenes  # noqa: E402
from bench.references import load_reference  # noqa: E402
from engine.core.renderer import render  # noqa: E402
from engine.core.settings import RenderSettings  # noqa: E402


def reference(name):
    ref = metrics.downsample(load_reference(name)[0], 2)
    H, W = ref.shape[:2]
    return ref, scenes.export(name, W, H)


def where(name, samples, seed, top=6):
    ref, sd = reference(name)
    r = render(sd, RenderSettings(method="BIDIR", samples=samples, seed=seed,
                                  bidir_strategy_images=True))
    img = r.image.astype(np.float64)
    e = ((img - ref) ** 2 / (ref ** 2 + metrics.REL_EPS)).mean(axis=2)
    print(f"{name}: BIDIR {samples} samples, seed {seed}, c {r.stats['bidir_light_fraction']}, "
          f"relMSE {e.mean():.4g}")
    W = ref.shape[1]
    for i in np.argsort(e.ravel())[::-1][:top]:
        y, x = divmod(int(i), W)
        per = sorted(((k, float(v[y, x].mean())) for k, v in r.strategies.items()),
                     key=lambda kv: -abs(kv[1]))[:3]
        print(f"  pixel ({x}, {y}): {e[y, x] / e.sum():.1%} of the relMSE, image "
              f"{img[y, x].mean():.3g}, reference {ref[y, x].mean():.3g}, strategies {per}")


def pilot(name, seeds, seed0):
    _, sd = reference(name)
    chosen, ratios = [], []
    for seed in range(seed0, seed0 + seeds):
        r = render(sd, RenderSettings(method="BIDIR", samples=8, seed=seed))
        rep = r.stats["bidir_pilot"]
        eff = np.array(rep["relmse_per_pass"]) * np.array(rep["cost_per_pass"])
        chosen.append(r.stats["bidir_light_fraction"])
        ratios.append(eff / eff[0])
    fr = ", ".join(f"{c:g}: {v:.3g}" for c, v in zip(rep["fractions"],
                                                       np.median(ratios, axis=0)))
    print(f"{name:14s} chosen {chosen}; predicted error x cost / c = 0's (median): {fr}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["caustic", "caustic_glass"])
    ap.add_argument("--time", type=float, default=2.0)
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--seed0", type=int, default=300)
    ap.add_argument("--methods", default="PATH,LIGHT,BIDIR,VCM")
    ap.add_argument("--fractions", action="store_true")
    ap.add_argument("--where", action="store_true")
    ap.add_argument("--pilot", action="store_true")
    ap.add_argument("--samples", type=int, default=142)
    ap.add_argument("--split", action="store_true",
                    help="each method with Fresnel splitting off (glass_split=False) and on")
    a = ap.parse_args(argv)
    if a.where:
        for name in a.scenes:
            where(name, a.samples, a.seed0)
        return
    if a.pilot:
        for name in a.scenes:
            pilot(name, a.seeds, a.seed0)
        return
    runs = [(m, {"method": m}) for m in a.methods.split(",")]
    if a.fractions:
        runs = [("PATH", {"method": "PATH"}), ("LIGHT", {"method": "LIGHT"})] + [
            (f"BIDIR c={c:g}", {"method": "BIDIR", "bidir_light_fraction": c})
            for c in (0.0, 1 / 16, 0.25, 0.5, 1.0)]
    if a.split:
        runs = [(f"{label} {tag}", dict(kw, glass_split=on)) for label, kw in runs
                for tag, on in (("drawn", False), ("split", True))]
    for name in a.scenes:
        ref, sd = reference(name)
        for label, kw in runs:
            es, cpu = [], []
            for seed in range(a.seed0, a.seed0 + a.seeds):
                r = render(sd, RenderSettings(samples=10 ** 6, time_limit=a.time, seed=seed, **kw))
                es.append(metrics.rel_mse(r.image, ref))
                cpu.append(r.stats["worker_cpu_seconds"])
            es = np.array(es)
            print(f"{name:14s} {label:18s} relMSE mean {es.mean():.3g} median {np.median(es):.3g} "
                  f"min {es.min():.3g} max {es.max():.3g}  worker CPU {np.mean(cpu):.2f} s",
                  flush=True)


if __name__ == "__main__":
    main()
