"""The light tracer's adjoint details: shading normals and refraction.

- Shading normals make BSDFs non-symmetric; light paths use the adjoint
  factor |wo.ns| |wi.ng| / (|wo.ng| |wi.ns|) (Veach 1997, sec. 5.3).
- Refraction scales radiance by (eta_t/eta_i)^2, but not flux: only camera
  paths apply it.
Each is shown by LIGHT (default plane region and direction density) agreeing
with PATH, by the same check rejecting a light tracer that gets it wrong, and
by the check's power: a light-traced part 5% too bright fails too, with an
expected z of at least ``MIN_POWER_Z``.  Wrong variants replace the BSDF
hooks of one LightTracer instance, so PATH never sees them.
"""
import functools

import numpy as np
import pytest

import scenes
from engine.core import bsdf as bsdf_mod
from engine.core.scene_data import DIFFUSE, GLASS
from stats import (agree, check_regions, flux_scaled, light_traced_pixels, power_z,
                   render_seeds, wrong_light_tracer, z_scores)

K = 16

# The default sampler (the cases pass, and their twins fail, under both SOBOL
# and RANDOM; tests/test_light_vs_path.py says why that suite pins RANDOM).
SAMPLER = "SOBOL"
MIN_POWER_Z = 5.0
SAMPLES = {"scene_shading_normals": (32, 112), "scene_under_water": (16, 20)}   # PATH, LIGHT

# Found by this test once it had power (issue 8): in IMPORTANCE mode the
# diffuse BSDF weighted a light direction wo by |wo . ns| even when wo lay
# below the shading hemisphere (wo . ns_f < 0, above the geometric one), where
# the radiance form max(wi . ns_f, 0) gives 0; LIGHT was 2.6% too bright here
# (z 7.2 at 112 spp).  engine/core/bsdf.py now zeroes those lanes in both places
# (diffuse_eval and the continuation weight); ``_unclamped_adjoint`` below
# restores the old form on one light tracer and must fail.


@functools.lru_cache(maxsize=None)
def scene(name):
    built = getattr(scenes, name)()
    return built, light_traced_pixels(built)


@functools.lru_cache(maxsize=None)
def path_regions(name):
    sc, mask = scene(name)
    imgs = render_seeds(sc, K=K, sampler=SAMPLER, method="PATH", samples=SAMPLES[name][0], seed=3)
    return check_regions(imgs, mask)


def light_regions(name, make_light_tracer=None):
    sc, mask = scene(name)
    imgs = render_seeds(sc, K=K, sampler=SAMPLER, method="LIGHT", samples=SAMPLES[name][1], seed=4,
                        make_light_tracer=make_light_tracer)
    return check_regions(imgs, mask)


@functools.lru_cache(maxsize=None)
def correct_light_regions(name):
    return light_regions(name)


@pytest.mark.parametrize("name", ["scene_shading_normals", "scene_under_water"])
def test_light_agrees_with_path(name):
    a, b = path_regions(name), correct_light_regions(name)
    assert agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("name", list(SAMPLES))
def test_check_rejects_5_percent_too_much_flux(name):
    a, b = path_regions(name), correct_light_regions(name)
    b5 = light_regions(name, flux_scaled(1.05))
    power = power_z(a, b, b5)
    assert power >= MIN_POWER_Z, power
    assert not agree(a, b5), z_scores(a, b5)


def _radiance_form(tracer):
    """Light paths that use the camera-side (radiance) form of the BSDF."""
    real_eval, real_sample = tracer.bsdf_eval, tracer.bsdf_sample
    tracer.bsdf_eval = lambda k, c, al, wo, wi, ng, ns, mode: real_eval(k, c, al, wo, wi, ng, ns,
                                                                        bsdf_mod.RADIANCE)
    tracer.bsdf_sample = lambda *a, **kw: real_sample(*a[:7], bsdf_mod.RADIANCE, **kw)


def test_shading_normals_check_rejects_the_non_adjoint_bsdf():
    b = light_regions("scene_shading_normals", wrong_light_tracer(_radiance_form))
    a = path_regions("scene_shading_normals")
    assert not agree(a, b), z_scores(a, b)


def _unclamped_adjoint(tracer):
    """The adjoint diffuse BSDF before the fix: light from below the shading
    hemisphere (wo . ns_f <= 0) is weighted by |wo . ns| instead of 0."""
    real_eval = tracer.bsdf_eval

    def eval_(kind, color, alpha, wo, wi, ng, ns, mode):
        f, pf, pr = real_eval(kind, color, alpha, wo, wi, ng, ns, mode)
        ngf, _ = bsdf_mod.facing(wo, ng, ns)
        den = np.abs(bsdf_mod.dot(wo, ng))
        c = np.where(den > 1e-12, np.abs(bsdf_mod.dot(wo, ns)) * np.abs(bsdf_mod.dot(wi, ng))
                     / np.maximum(den, 1e-300), 0.0)
        old = color * bsdf_mod.INV_PI * np.where(bsdf_mod.dot(wi, ngf) > 0, c, 0.0)[:, None]
        return np.where((kind == DIFFUSE)[:, None], old, f), pf, pr
    real = tracer.bsdf_sample

    def sample(kind, color, ior, wo, ng, ns, u, mode, alpha=None):
        wi, weight, pdf, delta, valid = real(kind, color, ior, wo, ng, ns, u, mode, alpha=alpha)
        _, nsf = bsdf_mod.facing(wo, ng, ns)
        below = (kind == DIFFUSE) & (bsdf_mod.dot(wo, nsf) <= 0)
        redo = color * bsdf_mod.adjoint_factor(wo, wi, ng, ns)[:, None]
        return wi, np.where(below[:, None], redo, weight), pdf, delta, valid
    tracer.bsdf_eval, tracer.bsdf_sample = eval_, sample


def test_shading_normals_check_rejects_the_unclamped_adjoint_bsdf():
    b = light_regions("scene_shading_normals", wrong_light_tracer(_unclamped_adjoint))
    a = path_regions("scene_shading_normals")
    z = z_scores(a, b)
    print(f"shading normals, unclamped adjoint BSDF: max z {z.max():.2f}")
    assert not agree(a, b), z


def _flux_scaled_by_eta_squared(tracer):
    """A light tracer that scales flux at refraction the way radiance is scaled."""
    real = tracer.bsdf_sample

    def scaled(kind, color, ior, wo, ng, ns, u, mode, alpha=None):
        wi, weight, pdf, delta, valid = real(kind, color, ior, wo, ng, ns, u, mode, alpha=alpha)
        cos_o, cos_i = bsdf_mod.dot(wo, ng), bsdf_mod.dot(wi, ng)
        refr = (kind == GLASS) & (cos_o * cos_i < 0)
        eta = np.where(cos_o > 0, ior, 1.0 / ior)
        weight = weight * np.where(refr, 1.0 / eta ** 2, 1.0)[:, None]
        return wi, weight, pdf, delta, valid
    tracer.bsdf_sample = scaled


def test_under_water_check_rejects_flux_scaled_by_eta_squared():
    b = light_regions("scene_under_water", wrong_light_tracer(_flux_scaled_by_eta_squared))
    a = path_regions("scene_under_water")
    assert not agree(a, b), z_scores(a, b)
