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
``--seed0`` (8 samples or the pilot's passes + 1, 80x60): its choice, and per light fraction the
median of its predicted relMSE x cost over c = 0's.
``--split``: every method twice, with one glass lobe drawn (``glass_split``
off, as before Fresnel splitting) and with both lobes split.
``--pilot-passes N``: the pilot with N passes in place of PILOT_PASSES (its
module constant, set in this process, where the pilot decides).
``--pilot-cap``: where the pilot's error estimate comes from, over the
pixels that see the floor or sky directly (``metrics.direct_view``) and
the others ("through glass"): its predicted relMSE per pass per light
fraction with its own denominators (each pixel's pilot mean), with the
pilot mean box- or median-filtered over 3, 5 and 9 pixels, and with the
reference's values; then the relMSE per pass measured at c = 1 over
``--samples`` passes (relMSE x passes, mean and median over the seeds).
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
    from engine.core.bidir import PILOT_PASSES
    _, sd = reference(name)
    chosen, ratios = [], []
    for seed in range(seed0, seed0 + seeds):
        r = render(sd, RenderSettings(method="BIDIR", samples=max(8, PILOT_PASSES + 1), seed=seed))
        rep = r.stats["bidir_pilot"]
        eff = np.array(rep["relmse_per_pass"]) * np.array(rep["cost_per_pass"])
        chosen.append(r.stats["bidir_light_fraction"])
        ratios.append(eff / eff[0])
    fr = ", ".join(f"{c:g}: {v:.3g}" for c, v in zip(rep["fractions"],
                                                       np.median(ratios, axis=0)))
    print(f"{name:14s} chosen {chosen}; predicted error x cost / c = 0's (median): {fr}")


def pilot_cap(name, seeds, seed0, samples):
    from engine.core import bidir
    ref, sd = reference(name)
    W = sd.camera.width
    through = ~metrics.direct_view(sd).ravel()
    yref = ref.reshape(-1, 3) @ bidir.LUMA
    est = {}
    decide = bidir.LightFractionPilot.decide

    def filtered(img, k, how):
        H = len(img) // W
        a = np.pad(img.reshape(H, W), k // 2, mode="edge")
        st = np.stack([a[y:y + H, x:x + W] for y in range(k) for x in range(k)])
        return (np.median(st, axis=0) if how == "median" else st.mean(axis=0)).ravel()

    def spy(self):
        # the pilot's own V(c) (bidir.LightFractionPilot.decide), kept per pixel
        P = float(self.done)
        mean = self._s1 / P
        var1 = np.maximum((self._s2 - self._s1 * mean) / (P - 1.0), 0.0)
        mom = self._mom / P
        var = np.maximum(var1[:, None] + (mom - mom[:, -1:]), 0.0)
        dens = {"own": mean, "reference": yref}
        for k in (3, 5, 9):
            for how in ("box", "median"):
                dens[f"{how} {k}x{k}"] = filtered(mean, k, how)
        for key, den in dens.items():
            e = var / (den * den + metrics.REL_EPS)[:, None]
            est.setdefault(key, []).append((e[~through].sum(axis=0), e[through].sum(axis=0)))
        return decide(self)

    bidir.LightFractionPilot.decide = spy
    try:
        for seed in range(seed0, seed0 + seeds):
            render(sd, RenderSettings(method="BIDIR", samples=8, seed=seed))
    finally:
        bidir.LightFractionPilot.decide = decide
    print(f"{name}: {int(through.sum())} pixels through glass; the pilot's predicted relMSE "
          f"per pass at c = {', '.join(f'{c:g}' for c in bidir.LIGHT_FRACTIONS)} "
          f"(mean of {seeds} seeds), direct | through glass:")
    for key, v in est.items():
        d, t = np.mean([x[0] for x in v], axis=0), np.mean([x[1] for x in v], axis=0)
        print(f"  {key:12s} " + " ".join(f"{x:.4g}" for x in d) + " | "
              + " ".join(f"{x:.4g}" for x in t))
    m = []
    for seed in range(seed0, seed0 + seeds):
        r = render(sd, RenderSettings(method="BIDIR", samples=samples, seed=seed,
                                      bidir_light_fraction=1.0))
        y = r.image.reshape(-1, 3).astype(np.float64) @ bidir.LUMA
        e = (y - yref) ** 2 / (yref ** 2 + metrics.REL_EPS) * samples
        m.append((e[~through].sum(), e[through].sum()))
    m = np.array(m)
    print(f"  measured at c = 1 over {samples} passes: direct mean {m[:, 0].mean():.4g} "
          f"(median {np.median(m[:, 0]):.4g}) | through glass mean {m[:, 1].mean():.4g} "
          f"(median {np.median(m[:, 1]):.4g})")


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
    ap.add_argument("--pilot-passes", type=int, default=None)
    ap.add_argument("--pilot-cap", action="store_true")
    ap.add_argument("--samples", type=int, default=142)
    ap.add_argument("--split", action="store_true",
                    help="each method with Fresnel splitting off (glass_split=False) and on")
    a = ap.parse_args(argv)
    if a.pilot_passes is not None:
        from engine.core import bidir
        bidir.PILOT_PASSES = a.pilot_passes
    if a.pilot_cap:
        for name in a.scenes:
            pilot_cap(name, a.seeds, a.seed0, a.samples)
        return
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
