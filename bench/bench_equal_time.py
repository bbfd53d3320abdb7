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
Each row also splits the mean relMSE into the pixels that see the floor or
sky directly and those that see glass or a mirror first
(``metrics.direct_view``); the two parts add up to the mean.
``--methods`` takes LIGHT variants as ``LIGHT:<region>:<density>`` and BIDIR
at a fixed light fraction and camera samples behind mirrors and glass as
``BIDIR:<c>:<K>`` (``auto`` for the pilot's choice of either).
``--fractions``: BIDIR at the fixed light fractions 0, 1/16, 1/4, 1/2, 1
(and PATH, LIGHT) instead of the methods.
``--pilot``: the automatic BIDIR's pilot on ``--seeds`` seeds from
``--seed0`` (8 samples or the pilot's passes + 1, 80x60): its choice of c and K (camera
samples behind mirrors and glass), and per light fraction the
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
``--strategy-spread C``: BIDIR at light fraction C, ``--samples`` passes per
seed with strategy images; per strategy (s, t) its variance over the seeds
(reference denominators), direct and through glass.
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
        chosen.append((r.stats["bidir_light_fraction"], r.stats["bidir_camera_samples"]))
        ratios.append(eff / eff[0])
    fr = ", ".join(f"{c:g}: {v:.3g}" for c, v in zip(rep["fractions"],
                                                       np.median(ratios, axis=0)))
    print(f"{name:14s} chosen (c, K) {chosen}, {rep['delta_pixels']} pixels behind mirrors "
          f"or glass; predicted error x cost at K = 1 / c = 0's (median): {fr}")


def filtered(img, W, k, how):
    """A flat image of width W, box- or median-filtered over k x k pixels."""
    if how == "box":
        from engine.core.bidir import box_mean
        return box_mean(img, W, k)
    H = len(img) // W
    a = np.pad(img.reshape(H, W), k // 2, mode="edge")
    st = np.stack([a[y:y + H, x:x + W] for y in range(k) for x in range(k)])
    return np.median(st, axis=0).ravel()


def pilot_mean(pilot):
    """Each pixel's mean luminance over a ``LightFractionPilot``'s passes so far."""
    return pilot._pass_images[:pilot.done].mean(axis=0)


def pilot_cap(name, seeds, seed0, samples):
    from engine.core import bidir
    ref, sd = reference(name)
    W = sd.camera.width
    through = ~metrics.direct_view(sd).ravel()
    yref = metrics.luminance(ref).reshape(-1)
    est = {}
    decide = bidir.LightFractionPilot.decide

    def spy(self):
        # the pilot's own V(c) (bidir.LightFractionPilot.variance), kept per pixel
        var = self.variance()
        mean = pilot_mean(self)
        dens = {"mean": mean, "median (own)": np.median(self._pass_images[:self.done], axis=0),
                "reference": yref}
        for k in (3, 5, 9):
            for how in ("box", "median"):
                dens[f"{how} {k}x{k}"] = filtered(mean, W, k, how)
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
        y = metrics.luminance(r.image).reshape(-1)
        e = (y - yref) ** 2 / (yref ** 2 + metrics.REL_EPS) * samples
        m.append((e[~through].sum(), e[through].sum()))
    m = np.array(m)
    print(f"  measured at c = 1 over {samples} passes: direct mean {m[:, 0].mean():.4g} "
          f"(median {np.median(m[:, 0]):.4g}) | through glass mean {m[:, 1].mean():.4g} "
          f"(median {np.median(m[:, 1]):.4g})")


def pilot_choice(name, seeds, seed0):
    """The c the pilot would choose with other per-pixel denominators than its
    own (each pixel's pilot mean, luminance): box- or median-filtered over
    3x3 or 5x5 pixels, the smaller of the two pilot passes (with 2 passes),
    the smaller of the own and the 3x3 box mean, the reference's values, and
    one pooled denominator (the image's mean of mean^2 + eps for every pixel)."""
    from engine.core import bidir
    ref, sd = reference(name)
    W = sd.camera.width
    yref = metrics.luminance(ref).reshape(-1)
    decide = bidir.LightFractionPilot.decide
    picks = {}

    def spy(self):
        choice = decide(self)
        var = self.variance()
        mean = pilot_mean(self)
        cost = np.array(self.report["cost_per_pass"])
        dens = {"own": mean * mean + metrics.REL_EPS, "reference": yref * yref + metrics.REL_EPS}
        for k in (3, 5, 9):
            for how in ("box", "median"):
                f = filtered(mean, W, k, how)
                dens[f"{how} {k}x{k}"] = f * f + metrics.REL_EPS
        box9 = filtered(mean, W, 9, "box")
        box = filtered(mean, W, 3, "box")
        dens["min(own, box 3x3)"] = np.minimum(mean, box) ** 2 + metrics.REL_EPS
        pp = np.sort(self._pass_images[:self.done], axis=0)
        if self.done == 2:
            dens["lower pass"] = pp[0] * pp[0] + metrics.REL_EPS
        med = np.median(pp, axis=0)
        dens["median pass"] = med * med + metrics.REL_EPS
        dens["max(median, box 9x9)"] = np.maximum(med, box9) ** 2 + metrics.REL_EPS
        dens["max(own, box 9x9)"] = np.maximum(mean, box9) ** 2 + metrics.REL_EPS
        trim = pp[:-1].mean(axis=0)
        dens["all but the top"] = trim * trim + metrics.REL_EPS
        dens["pooled"] = np.full(len(mean), (mean * mean + metrics.REL_EPS).mean())
        for key, den in dens.items():
            picks.setdefault(key, []).append(
                bidir.choose_fraction((var / den[:, None]).sum(axis=0) * cost))
        picks.setdefault("(as run)", []).append(choice)
        return choice

    bidir.LightFractionPilot.decide = spy
    try:
        for seed in range(seed0, seed0 + seeds):
            render(sd, RenderSettings(method="BIDIR", samples=max(8, bidir.PILOT_PASSES + 1),
                                      seed=seed))
    finally:
        bidir.LightFractionPilot.decide = decide
    print(f"{name}: the pilot's choice of c over seeds {seed0}..{seed0 + seeds - 1}, "
          f"by denominator:")
    for key, v in picks.items():
        print(f"  {key:18s} " + " ".join(f"{c:g}" for c in v), flush=True)


def strategy_spread(name, seeds, seed0, samples, fraction):
    """Which strategies carry BIDIR's variance: ``seeds`` renders of ``samples``
    passes at the light fraction ``fraction`` with strategy images; per
    strategy (s, t), its relMSE-weighted variance over the seeds (sum over
    the direct-view and the through-glass pixels / all pixels, the
    reference's denominators), the largest first."""
    ref, sd = reference(name)
    through = ~metrics.direct_view(sd)
    den = ref[..., :3] ** 2 + metrics.REL_EPS
    imgs, full = {}, []
    for seed in range(seed0, seed0 + seeds):
        r = render(sd, RenderSettings(method="BIDIR", samples=samples, seed=seed,
                                      bidir_light_fraction=fraction,
                                      bidir_strategy_images=True))
        full.append(np.asarray(r.image, np.float64)[..., :3])
        for k, v in r.strategies.items():
            imgs.setdefault(k, []).append(np.asarray(v, np.float64)[..., :3])
    rows = []
    for k, v in list(imgs.items()) + [("all", full)]:
        var = (np.var(np.array(v), axis=0, ddof=1) / den).mean(axis=2)
        rows.append((k, var[~through].sum() / var.size, var[through].sum() / var.size))
    print(f"{name}: BIDIR c = {fraction:g}, {samples} passes, {seeds} seeds from {seed0}: "
          f"variance over the seeds / (reference^2 + eps), direct | through glass")
    for k, d, t in sorted(rows, key=lambda r: -(r[1] + r[2]))[:12]:
        print(f"  {str(k):10s} {d:.3g} | {t:.3g}")


def method_settings(label):
    """``PATH``, ``BIDIR``, ``LIGHT`` or ``LIGHT:<plane_domain>:<direction_sampling>``
    (a LIGHT variant of the chart, e.g. ``LIGHT:DISK:LUMINANCE``), or
    ``BIDIR:<c>:<K>`` (a fixed light fraction and camera samples behind
    mirrors and glass; ``auto`` for either: the pilot's choice)."""
    parts = label.split(":")
    kw = {"method": parts[0]}
    if len(parts) == 3 and parts[0] == "BIDIR":
        kw.update(bidir_light_fraction=-1.0 if parts[1] == "auto" else float(parts[1]),
                  bidir_camera_samples=0 if parts[2] == "auto" else int(parts[2]))
    elif len(parts) == 3:
        kw.update(plane_domain=parts[1], direction_sampling=parts[2])
    elif len(parts) != 1:
        raise SystemExit(f"method {label!r}: want METHOD, LIGHT:REGION:DENSITY or BIDIR:C:K")
    return kw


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
    ap.add_argument("--pilot-choice", action="store_true",
                    help="the pilot's choice with other denominators")
    ap.add_argument("--strategy-spread", type=float, default=None, metavar="C",
                    help="per strategy, BIDIR's variance over the seeds at light fraction C")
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
    if a.pilot_choice:
        for name in a.scenes:
            pilot_choice(name, a.seeds, a.seed0)
        return
    if a.strategy_spread is not None:
        for name in a.scenes:
            strategy_spread(name, a.seeds, a.seed0, a.samples, a.strategy_spread)
        return
    if a.where:
        for name in a.scenes:
            where(name, a.samples, a.seed0)
        return
    if a.pilot:
        for name in a.scenes:
            pilot(name, a.seeds, a.seed0)
        return
    runs = [(m, method_settings(m)) for m in a.methods.split(",")]
    if a.fractions:
        runs = [("PATH", {"method": "PATH"}), ("LIGHT", {"method": "LIGHT"})] + [
            (f"BIDIR c={c:g}", {"method": "BIDIR", "bidir_light_fraction": c})
            for c in (0.0, 1 / 16, 0.25, 0.5, 1.0)]
    if a.split:
        runs = [(f"{label} {tag}", dict(kw, glass_split=on)) for label, kw in runs
                for tag, on in (("drawn", False), ("split", True))]
    for name in a.scenes:
        ref, sd = reference(name)
        through = ~metrics.direct_view(sd)
        for label, kw in runs:
            es, part, cpu = [], [], []
            for seed in range(a.seed0, a.seed0 + a.seeds):
                r = render(sd, RenderSettings(samples=10 ** 6, time_limit=a.time, seed=seed, **kw))
                es.append(metrics.rel_mse(r.image, ref))
                # the same relMSE per pixel, summed over each part / all pixels:
                # the parts add up to the total
                img = np.nan_to_num(np.asarray(r.image, np.float64)[..., :3], nan=0.0,
                                    posinf=0.0, neginf=0.0)
                e = ((img - ref[..., :3]) ** 2 / (ref[..., :3] ** 2 + metrics.REL_EPS)).mean(axis=2)
                part.append((e[~through].sum() / e.size, e[through].sum() / e.size))
                cpu.append(r.stats["worker_cpu_seconds"])
            es, part = np.array(es), np.array(part)
            print(f"{name:14s} {label:18s} relMSE mean {es.mean():.3g} median {np.median(es):.3g} "
                  f"min {es.min():.3g} max {es.max():.3g}  worker CPU {np.mean(cpu):.2f} s  "
                  f"direct {part[:, 0].mean():.3g} through glass {part[:, 1].mean():.3g} "
                  f"(median {np.median(part[:, 1]):.3g})", flush=True)


if __name__ == "__main__":
    main()
