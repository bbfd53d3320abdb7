"""The light tracer's adjoint details: shading normals and refraction.

- Shading normals make BSDFs non-symmetric; light paths use the adjoint
  factor |wo.ns| |wi.ng| / (|wo.ng| |wi.ns|) (Veach 1997, sec. 5.3).
- Refraction scales radiance by (eta_t/eta_i)^2, but not flux: only camera
  paths apply it.
Each is shown by LIGHT agreeing with PATH where it matters, and by the same
check rejecting a light tracer that gets it wrong.
"""
import functools

import numpy as np

import scenes
from engine import bsdf as bsdf_mod
from engine import light_tracer as light_mod
from engine.scene_data import GLASS
from stats import agree, region_means, render_seeds, z_scores

K = 16
GRID = (3, 4)


@functools.lru_cache(maxsize=None)
def regions(name, method, samples=32):
    imgs = render_seeds(getattr(scenes, name)(), K=K, method=method, samples=samples,
                        seed=3 if method == "PATH" else 4)
    return region_means(imgs, GRID)


def light_regions(name, samples=32):
    imgs = render_seeds(getattr(scenes, name)(), K=K, method="LIGHT", samples=samples, seed=4)
    return region_means(imgs, GRID)


def test_shading_normals_agree():
    a, b = regions("scene_shading_normals", "PATH"), regions("scene_shading_normals", "LIGHT")
    assert agree(a, b), z_scores(a, b)


def test_shading_normals_check_rejects_the_non_adjoint_bsdf(monkeypatch):
    """Light paths that use the camera-side (radiance) form of the BSDF."""
    real_eval, real_sample = bsdf_mod.diffuse_eval, bsdf_mod.sample
    monkeypatch.setattr(light_mod.bsdf, "diffuse_eval",
                        lambda c, wo, wi, ng, ns, mode=0: real_eval(c, wo, wi, ng, ns, bsdf_mod.RADIANCE))
    monkeypatch.setattr(light_mod.bsdf, "sample",
                        lambda *a, **k: real_sample(*a[:7], bsdf_mod.RADIANCE, **k))
    b = light_regions("scene_shading_normals")
    assert not agree(regions("scene_shading_normals", "PATH"), b)


def test_under_water_agrees():
    a, b = regions("scene_under_water", "PATH", 32), regions("scene_under_water", "LIGHT", 32)
    assert agree(a, b), z_scores(a, b)


def test_under_water_check_rejects_flux_scaled_by_eta_squared(monkeypatch):
    """A light tracer that scales flux at refraction the way radiance is scaled."""
    real = bsdf_mod.sample

    def scaled(kind, color, ior, wo, ng, ns, u, mode=bsdf_mod.RADIANCE, alpha=None):
        wi, weight, pdf, delta, valid = real(kind, color, ior, wo, ng, ns, u, mode, alpha=alpha)
        cos_o, cos_i = bsdf_mod.dot(wo, ng), bsdf_mod.dot(wi, ng)
        refr = (kind == GLASS) & (cos_o * cos_i < 0)
        eta = np.where(cos_o > 0, ior, 1.0 / ior)
        weight = weight * np.where(refr, 1.0 / eta ** 2, 1.0)[:, None]
        return wi, weight, pdf, delta, valid

    monkeypatch.setattr(light_mod.bsdf, "sample", scaled)
    b = light_regions("scene_under_water", 32)
    assert not agree(regions("scene_under_water", "PATH", 32), b)
