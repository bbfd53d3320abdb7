"""Facts about Cycles that Planelight's models rest on, measured with the
bpy module's Cycles (so they can be re-measured on a new Blender):

1. Rough metal: Cycles' default Multiscatter GGX against the single-scattering
   GGX Planelight models, and a metallic Principled BSDF (F82-tint Fresnel)
   against a Glossy BSDF of the same colour, as per-channel ratios of the
   metal sphere's mean radiance (README "Differences from Cycles").
2. Sun lamp Strength is irradiance: a diffuse plane of albedo rho facing the
   sun renders rho * Strength / pi whatever the Angle (README "Lights").

Each figure is a ratio of means over K seeds of a small Cycles render, with
its standard error.  Usage:

    .venv/bin/python bench/bench_cycles_facts.py [--samples 256] [--seeds 4]
"""
from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)


def _mean_over(scene, samples, seeds, mask_fn):
    from bench.references import cycles_render
    vals = []
    for k in range(seeds):
        img, _ = cycles_render(scene, samples, seed=17 + k)
        vals.append(img[mask_fn(img.shape[:2])].reshape(-1, 3).mean(axis=0))
    v = np.array(vals)
    return v.mean(axis=0), v.std(axis=0, ddof=1) / np.sqrt(len(v))


def _ratio(a, b):
    (ma, sa), (mb, sb) = a, b
    r = ma / mb
    return r, r * np.sqrt((sa / ma) ** 2 + (sb / mb) ** 2)


def _metal_scene(kind, roughness, distribution, W=48, H=36):
    from scenekit import primitives as P
    from scenekit import maps
    scene = P.new_scene(W, H)
    P.world_image(scene, maps.bench_map_path("soft"))
    P.plane(scene, "Ground", 4.0, P.material("Ground", "DIFFUSE", (0.6, 0.6, 0.6)))
    extra = {"Metallic": 1.0} if kind == "PRINCIPLED" else {}
    mat = P.material("Metal", kind, (0.9, 0.6, 0.3), distribution=distribution,
                     Roughness=roughness, **extra)
    P.uv_sphere(scene, "Ball", (0, 0, 0.7), 0.7, segments=48, rings=24, material=mat)
    P.camera(scene, (0, -4, 1.2), (0, 0, 0.7), lens=60)
    return scene


def _radius(shape):
    H, W = shape
    y, x = np.mgrid[0:H, 0:W]
    return np.hypot(x - W / 2 + 0.5, y - H / 2 + 0.5) / H


def _sphere_mask(shape):
    """The sphere's centre (its silhouette is about 0.40 H in radius)."""
    return _radius(shape) < 0.3


def _rim_mask(shape):
    """A ring inside the silhouette: grazing reflections."""
    r = _radius(shape)
    return (r > 0.33) & (r < 0.38)


def rough_metal(samples, seeds):
    print("rough metal sphere (colour 0.9/0.6/0.3), Cycles: ratios of mean radiance (r, g, b)")
    f = lambda r, e: ", ".join(f"{a:.3f}±{b:.3f}" for a, b in zip(r, e))  # noqa: E731
    for name, mask in (("centre", _sphere_mask), ("rim", _rim_mask)):
        print(f"{name}: {'roughness':>9}  {'Multiscatter GGX / GGX':<40}  "
              f"{'Principled metal / Glossy GGX':<40}")
        for rough in (0.35, 0.7, 1.0):
            ggx = _mean_over(_metal_scene("GLOSSY", rough, "GGX"), samples, seeds, mask)
            multi = _mean_over(_metal_scene("GLOSSY", rough, "MULTI_GGX"), samples, seeds, mask)
            prin = _mean_over(_metal_scene("PRINCIPLED", rough, "GGX"), samples, seeds, mask)
            print(f"{'':8}{rough:9.2f}  {f(*_ratio(multi, ggx)):<40}  {f(*_ratio(prin, ggx)):<40}")


def sun_strength(samples, seeds, rho=0.5, strength=3.0):
    from scenekit import primitives as P
    print(f"sun lamp, Strength {strength}, diffuse plane rho {rho} facing it, no world light:"
          f" rho*E/pi = {rho * strength / math.pi:.5f}")
    for angle in (0.0, 10.0, 90.0, 170.0):
        scene = P.new_scene(16, 12)
        P.world_color(scene, (0.0, 0.0, 0.0), 0.0)
        P.plane(scene, "Ground", 50.0, P.material("Ground", "DIFFUSE", (rho,) * 3))
        P.sun(scene, (0.0, 0.0, 1.0), strength, (1.0, 1.0, 1.0), angle)
        P.camera(scene, (0, -0.5, 3), (0, 0, 0), lens=80)
        m, se = _mean_over(scene, samples, seeds, lambda s: np.ones(s, bool))
        ratio = m.mean() / (rho * strength / math.pi)
        print(f"  angle {angle:5.1f} deg: {m.mean():.5f} ± {se.mean():.5f}  "
              f"(ratio to rho*E/pi {ratio:.4f})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--seeds", type=int, default=4)
    a = ap.parse_args()
    import bpy  # noqa: F401  (Cycles)
    rough_metal(a.samples, a.seeds)
    sun_strength(a.samples // 4, a.seeds)


if __name__ == "__main__":
    main()
