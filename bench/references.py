"""Reference images for the bench suite: ``make references`` (issue 4).

For every scene of ``bench/scenes.py``:
- the Planelight reference is rendered with the method that converges on it
  (VCM for the two caustic scenes, ``SceneSpec.reference``; LIGHT, HULL +
  PRODUCT, for other scenes with caustics; PATH otherwise) as two
  independent halves (different seeds, equal time budgets).  (A per-pixel
  inverse-variance mix of LIGHT and PATH was tried for the caustic scene and
  dropped: variance maps from probe renders are too unreliable for these
  heavy-tailed estimators, and the mix was noisier than LIGHT alone.)  Their sample-weighted mean is
  ``<scene>.planelight.exr`` (160x120, linear, half float) and the RMSE
  between the two halves is its noise estimate: for equal halves the mean's
  own per-pixel noise variance is about ``noise_rmse^2 / 4``
  (``mean_noise_mse`` in the JSON).
- ``<scene>.exr`` is the reference the chart uses ("used" in the JSON).
- for scenes without caustics, Cycles (bpy, CPU, BOX filter width 1.0,
  Standard view transform, no denoising, no clamping, no adaptive sampling)
  renders the same two-halves reference, stored as
  ``<scene>.cycles.exr``, and the JSON records how far it is from ours
  (``rmse_vs_planelight``) next to what noise alone would give
  (``expected_rmse_from_noise``) as an outside cross-check.

``bench/references/references.json`` records, per scene, the method,
settings, samples, seconds, noise and the command line.  The Cycles
helpers (``cycles_render``) are shared with ``bench/chart.py``.

Usage: python bench/references.py [--scenes a,b] [--seconds 8] [--no-cycles]
       [--vcm-radius R] [--vcm-alpha A]   (the VCM reference's r_0 in scene units,
                                           0 = automatic, and alpha)
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import metrics  # noqa: E402

REF_DIR = os.path.join(REPO, "bench", "references")
REF_JSON = os.path.join(REF_DIR, "references.json")
REF_W, REF_H = 160, 120
# Extra time for scenes whose reference method converges slowly.
TIME_FACTOR = {"interior": 2.5, "caustic": 6.0, "caustic_glass": 6.0}
CYCLES_FACTOR = {"interior": 0.5}          # Cycles is slow per sample there
AGREE_FACTOR = 1.25
LIGHT_REF = dict(plane_domain="HULL", direction_sampling="PRODUCT")
MAX_BOUNCES = 8


def reference_method(name: str) -> dict:
    from bench.scenes import SPECS
    if SPECS[name].reference == "VCM":
        # S D S paths: only merging converges (consistent: the radius shrinks
        # with alpha over the reference's many passes; --vcm-radius sets r_0)
        return dict(method="VCM", plane_domain="BOXES", direction_sampling="PRODUCT")
    if SPECS[name].caustics:
        return dict(method="LIGHT", **LIGHT_REF)
    return dict(method="PATH", plane_domain="HULL", direction_sampling="PRODUCT")


def load_reference(name: str, kind: str = ""):
    """(image, record) of a stored reference; ``kind`` '' or 'cycles'."""
    suffix = f".{kind}" if kind else ""
    from engine.core.exr_io import read_exr
    img = read_exr(os.path.join(REF_DIR, f"{name}{suffix}.exr"))
    with open(REF_JSON) as f:
        rec = json.load(f)["scenes"].get(name, {})
    return img, (rec.get(kind) if kind else rec)


def write_half_exr(path: str, image: np.ndarray) -> None:
    """Half-float RGB EXR, row 0 = bottom like exr_io (the files stay small:
    half precision rounds at ~5e-4 relative, far below any reference noise)."""
    import OpenEXR
    img = np.ascontiguousarray(np.asarray(image, np.float64)[::-1].astype(np.float16))
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(hdr, {"RGB": img}) as f:
        f.write(path)


# ---------------------------------------------------------------------------
# Cycles (bpy)

def cycles_setup(scene, samples: int, seed: int = 0, max_bounces: int = MAX_BOUNCES):
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = int(samples)
    c.seed = int(seed)
    c.use_animated_seed = False
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.blur_glossy = 0.0
    c.caustics_reflective = True
    c.caustics_refractive = True
    c.max_bounces = max_bounces
    c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = max_bounces
    c.transparent_max_bounces = max_bounces
    c.min_light_bounces = 0
    c.time_limit = 0.0
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    c.film_exposure = 1.0
    scene.render.film_transparent = False
    scene.render.threads_mode = "AUTO"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"


def cycles_render(scene, samples: int, seed: int = 0, times: dict | None = None):
    """(image (H, W, 3) float32 linear row 0 bottom, wall seconds of the render
    call); ``times``, if given, also receives 'wall' and 'cpu' (process CPU
    seconds, all threads)."""
    import bpy
    from engine.core.exr_io import read_exr
    cycles_setup(scene, samples, seed)
    t0, c0 = time.perf_counter(), time.process_time()
    bpy.ops.render.render()
    wall = time.perf_counter() - t0
    if times is not None:
        times.update(wall=wall, cpu=time.process_time() - c0)
    path = os.path.join(tempfile.gettempdir(), f"planelight_bench_cycles_{os.getpid()}.exr")
    bpy.data.images["Render Result"].save_render(path, scene=scene)
    img = read_exr(path)
    os.remove(path)
    return img, wall


# ---------------------------------------------------------------------------

def _planelight_halves(name, seconds, seeds=(1001, 2002), how=None, extra=None):
    from bench import scenes
    from engine.core.renderer import render
    from engine.core.settings import RenderSettings
    sd = scenes.export(name, REF_W, REF_H)
    how = how or reference_method(name)
    halves = []
    for seed in seeds:
        s = RenderSettings(samples=1_000_000, time_limit=seconds, seed=seed,
                           max_bounces=MAX_BOUNCES, **how, **(extra or {}))
        t0 = time.perf_counter()
        r = render(sd, s)
        halves.append((r.image.astype(np.float64), r.stats["samples_per_pixel"],
                       time.perf_counter() - t0))
    return how, halves


def _combine(halves):
    (a, na, ta), (b, nb, tb) = halves
    mean = (a * na + b * nb) / (na + nb)
    noise = metrics.rmse(a, b)
    # Per-pixel variance s^2 / n: Var(a - b) = s^2 (1/na + 1/nb) and the
    # sample-weighted mean has s^2 / (na + nb), i.e. noise^2 na nb / (na + nb)^2
    # (noise^2 / 4 for equal halves).
    w = (na * nb) / (na + nb) ** 2
    return mean, dict(samples=[na, nb], seconds=[ta, tb], noise_rmse=noise,
                      mean_noise_mse=noise ** 2 * w,
                      nonfinite=metrics.nonfinite_count(a) + metrics.nonfinite_count(b))


def make_reference(name: str, seconds: float, cycles: bool, cycles_samples: int, log=print,
                   vcm=None):
    """``vcm``: VCM settings for a VCM reference (vcm_radius, vcm_alpha)."""
    from bench import scenes
    os.makedirs(REF_DIR, exist_ok=True)
    secs = seconds * TIME_FACTOR.get(name, 1.0)
    t0 = time.perf_counter()
    extra = dict(vcm or {}) if reference_method(name)["method"] == "VCM" else {}
    how, halves = _planelight_halves(name, secs, extra=extra)
    mean, rec = _combine(halves)
    write_half_exr(os.path.join(REF_DIR, f"{name}.planelight.exr"), mean.astype(np.float32))
    used = mean
    rec["used"] = dict(source=how["method"].lower(), weights=[1.0, 0.0],
                       mean_noise_mse=rec["mean_noise_mse"])
    rec.update(how)
    rec.update(extra)
    rec.update(width=REF_W, height=REF_H, max_bounces=MAX_BOUNCES, seeds=[1001, 2002],
               time_limit_per_half=secs, breaks=scenes.SPECS[name].breaks,
               caustics=scenes.SPECS[name].caustics, mean_luminance=float(
                   metrics.luminance(mean).mean()))
    log(f"  {name}: {how['method']} {rec['samples'][0]:.0f}+{rec['samples'][1]:.0f} spp in "
        f"{sum(rec['seconds']):.1f} s, noise RMSE {rec['noise_rmse']:.4g}")
    if cycles and not scenes.SPECS[name].caustics:
        scene = scenes.build(name, REF_W, REF_H)
        cy = []
        n_cy = max(1, int(round(cycles_samples * CYCLES_FACTOR.get(name, 1.0))))
        for seed in (11, 22):
            img, wall = cycles_render(scene, n_cy, seed)
            cy.append((img.astype(np.float64), float(n_cy), wall))
        cmean, crec = _combine(cy)
        write_half_exr(os.path.join(REF_DIR, f"{name}.cycles.exr"), cmean.astype(np.float32))
        crec.update(method="CYCLES", seeds=[11, 22], filter="BOX 1.0", view_transform="Standard",
                    denoise=False, clamp=0.0, adaptive=False, max_bounces=MAX_BOUNCES)
        crec["rmse_vs_planelight"] = metrics.rmse(cmean, mean)
        crec["rel_mse_vs_planelight"] = metrics.rel_mse(cmean, mean)
        crec["expected_rmse_from_noise"] = float(np.sqrt(crec["mean_noise_mse"] +
                                                         rec["mean_noise_mse"]))
        crec["mean_luminance_ratio"] = float(metrics.luminance(cmean).mean() /
                                             max(metrics.luminance(mean).mean(), 1e-12))
        rec["cycles"] = crec
        # The chart's reference: inverse-variance combination when the two
        # agree within their noise (a bias between them would otherwise leak
        # into every error measured against the reference); else ours alone.
        agree = crec["rmse_vs_planelight"] <= AGREE_FACTOR * crec["expected_rmse_from_noise"]
        crec["agrees"] = bool(agree)
        if agree:
            wp, wc = 1.0 / max(rec["mean_noise_mse"], 1e-30), 1.0 / max(crec["mean_noise_mse"], 1e-30)
            used = (mean * wp + cmean * wc) / (wp + wc)
            rec["used"] = dict(source="planelight+cycles", weights=[wp / (wp + wc), wc / (wp + wc)],
                               mean_noise_mse=1.0 / (wp + wc))
        log(f"  {name}: Cycles {n_cy}+{n_cy} spp in "
            f"{sum(crec['seconds']):.1f} s, noise RMSE {crec['noise_rmse']:.4g}, vs ours RMSE "
            f"{crec['rmse_vs_planelight']:.4g} (noise alone ~{crec['expected_rmse_from_noise']:.4g}),"
            f" mean ratio {crec['mean_luminance_ratio']:.4f}")
    write_half_exr(os.path.join(REF_DIR, f"{name}.exr"), used.astype(np.float32))
    rec["total_seconds"] = time.perf_counter() - t0
    return rec


def main(argv=None):
    from bench import scenes
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default=",".join(scenes.NAMES))
    ap.add_argument("--seconds", type=float, default=8.0,
                    help="Planelight time per half (x TIME_FACTOR for slow scenes)")
    ap.add_argument("--cycles-samples", type=int, default=64, help="Cycles samples per half")
    ap.add_argument("--no-cycles", action="store_true")
    ap.add_argument("--vcm-radius", type=float, default=0.0,
                    help="VCM references: r_0 in scene units (0: automatic)")
    ap.add_argument("--vcm-alpha", type=float, default=0.75, help="VCM references: alpha")
    a = ap.parse_args(argv)
    names = [n for n in a.scenes.split(",") if n]
    db = {"scenes": {}}
    if os.path.exists(REF_JSON):
        with open(REF_JSON) as f:
            db = json.load(f)
    t0 = time.perf_counter()
    for i, name in enumerate(names):
        print(f"[{i + 1}/{len(names)}] reference {name}", flush=True)
        rec = make_reference(name, a.seconds, not a.no_cycles, a.cycles_samples,
                             log=lambda s: print(s, flush=True),
                             vcm=dict(vcm_radius=a.vcm_radius, vcm_alpha=a.vcm_alpha))
        rec["command"] = "python bench/references.py " + " ".join(
            argv if argv is not None else sys.argv[1:])
        rec["made"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        db["scenes"][name] = rec
        db["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform(),
                         "processor": platform.processor() or platform.machine()}
        db["command"] = "python bench/references.py " + " ".join(argv or sys.argv[1:])
        db["made"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        with open(REF_JSON, "w") as f:
            json.dump(db, f, indent=1, sort_keys=True)
    print(f"references done in {time.perf_counter() - t0:.0f} s -> {REF_DIR}")


if __name__ == "__main__":
    main()
