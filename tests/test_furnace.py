"""Furnace: a diffuse sphere of albedo 0.8 under uniform radiance 1 is 0.8.

A known answer, so only the renderer's own standard error counts.  LIGHT is
checked with the default plane region and direction density and with
UNIFORM (the density the seed assumes; under a uniform sky it is as good as
any, so this is where UNIFORM is checked with power).  The LIGHT cases are
sized for power: a light tracer whose light-traced part (here the whole
sphere) is 5% too bright must fail, with an expected z of at least
``MIN_POWER_Z``.  Wrong variants are injected into one estimator instance.
"""
import numpy as np
import pytest

from engine.core.context import RenderContext
from scenes import furnace_scene
from stats import (PdfScaled, agree, flux_scaled, power_z, render_seeds, wrong_light_tracer,
                   z_scores)

ALBEDO = 0.8

# The default sampler.  The cases were sized for power with independent
# samples (bench/bench_power.py); re-measured under both samplers after SOBOL
# became the default, the LIGHT HULL + UNIFORM case has power 10.3 with SOBOL
# at 16 spp but only 3.7 with RANDOM (4.7 at 32 spp): the furnace suite runs
# with SOBOL, and tests/test_sobol_render.py checks SOBOL against RANDOM here.
SAMPLER = "SOBOL"
MIN_POWER_Z = 5.0
K = 16
# method, plane region, direction density, samples
CASES = {
    "PATH": ("PATH", "BOXES", "PRODUCT", 8),
    "LIGHT": ("LIGHT", "BOXES", "PRODUCT", 40),
    "LIGHT-UNIFORM": ("LIGHT", "HULL", "UNIFORM", 16),
}


def sphere_and_background(images):
    """Samples of the sphere (every pixel within 7 of the image centre; the
    sphere's image has a radius of 8.5 pixels) and of a background corner."""
    K, H, W, _ = images.shape
    y, x = np.mgrid[:H, :W] + 0.5
    disk = (y - H / 2) ** 2 + (x - W / 2) ** 2 < 7.0 ** 2
    sphere = images[:, disk].mean(axis=(1, 2))
    corner = images[:, :3, :3].mean(axis=(1, 2, 3))
    return sphere[:, None], corner[:, None]


def furnace(case, **hooks):
    method, plane, direction, spp = CASES[case]
    imgs = render_seeds(furnace_scene(), K=K, sampler=SAMPLER, method=method, samples=spp, plane_domain=plane,
                        direction_sampling=direction, seed=5, **hooks)
    return sphere_and_background(imgs)


@pytest.mark.parametrize("case", list(CASES))
def test_furnace(case):
    sphere, bg = furnace(case)
    assert agree(sphere, ALBEDO), z_scores(sphere, ALBEDO)
    assert np.allclose(bg, 1.0)


@pytest.mark.parametrize("case", ["LIGHT", "LIGHT-UNIFORM"])
def test_furnace_check_rejects_5_percent_too_much_flux(case):
    sphere, _ = furnace(case)
    sphere5, _ = furnace(case, make_light_tracer=flux_scaled(1.05))
    power = power_z(ALBEDO, sphere, sphere5)
    assert power >= MIN_POWER_Z, power
    assert not agree(sphere5, ALBEDO), z_scores(sphere5, ALBEDO)


class _WrongNeeContext(RenderContext):
    """The camera paths' environment sampler reports 0.7 times its pdf."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.env_sampler = PdfScaled(self.env_sampler, 0.7)


def test_furnace_check_rejects_wrong_nee_pdf():
    sphere, _ = furnace("PATH", make_context=_WrongNeeContext)
    assert not agree(sphere, ALBEDO), z_scores(sphere, ALBEDO)


def test_furnace_check_rejects_wrong_plane_pdf():
    wrong = wrong_light_tracer(lambda t: setattr(t, "region", PdfScaled(t.region, 1.25)))
    sphere, _ = furnace("LIGHT", make_light_tracer=wrong)
    assert not agree(sphere, ALBEDO), z_scores(sphere, ALBEDO)
