"""LIGHT and PATH agree, region by region, within 4 combined standard errors.

Each scene targets a known weak spot (issues 3 and 8).  Every case is sized
for power: a light tracer whose light-traced part is 5% too bright
(``flux_scaled``) must fail the same check, and the z such an error can
expect (``power_z``) must be at least ``MIN_POWER_Z``.  Every scene also has
a twin with a physically meaningful error (a wrong plane pdf, a missing
cosine, a region that misses part of the scene, a BOXES start inside the
wrong box, ...).  Every twin breaks one LightTracer instance only (passed to
render()), so PATH and the other tests never see it, in any test order.

Regions (stats.check_regions): the whole image, the pixels that see a
diffuse surface first (the light-traced part, without the camera-side noise
of a sun seen in a mirror), and a 2 x 3 grid (against a local error).
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

import scenes
from engine.core import plane as plane_mod
from engine.core.scene_data import GLASS, MIRROR
from stats import (PdfScaled, agree, check_regions, flux_scaled, light_traced_pixels, power_z,
                   render_seeds, wrong_light_tracer, z_scores)

MIN_POWER_Z = 5.0         # a 5% error in the light-traced part: expected z at least this

# Independent samples: every case's K and samples were sized for power (a 5%
# error must give an expected z of 5 or more, bench/bench_power.py) with
# RANDOM, and its standard errors over seeds are those of independent
# samples.  The default SOBOL sampler is checked against RANDOM on its own
# (tests/test_sobol_render.py).  Under SOBOL at these seeds, flat RECT +
# LUMINANCE gave z 4.06 in one of 8 regions; reruns at 32 other seeds gave max
# z 1.8 (SOBOL) and 2.0 (RANDOM), a chance excursion of a t-distributed z
# (K = 16) among the suite's ~70 correct comparisons.
SAMPLER = "RANDOM"
PATH_SEED, LIGHT_SEED = 7, 11

# Scenes: builder and the size of the shared PATH reference (K, samples).
# The reference is several times more precise than each LIGHT case, so the
# combined SE is mostly the light tracer's own.
SCENES = {
    "sun_diffuse": (scenes.scene_sun_diffuse, 16, 64),
    "flat": (scenes.scene_flat, 16, 48),
    # Sparse: both objects fill a wide, low frame (the point is the scene's
    # bounds, 9 units across, against two objects of 1.2).
    "sparse": (functools.partial(scenes.scene_sparse, 48, 8, 44), 16, 256),
    # A softer sun than the scene's default, so the sky under the roof counts.
    "occluder": (functools.partial(scenes.scene_occluder, sun=300.0), 16, 96),
    "mirror": (scenes.scene_mirror, 16, 64),
    "glass": (scenes.scene_glass, 16, 96),
}

# Cases: (scene, plane region, direction density, K, samples), each sized so
# that a 5% error in the light-traced part has an expected z of 6 or more
# (bench/bench_power.py measures it).  Every region and every density is
# covered with power: UNIFORM on the occluder (its light-traced part sees
# only the sky) and in test_furnace.py; with a sun in view of the objects,
# UNIFORM needs hundreds of times the samples, so it is not checked there.
CASES = [
    ("sun_diffuse", "BOXES", "PRODUCT", 16, 16),        # the default
    ("sun_diffuse", "RECT", "PRODUCT", 16, 24),
    ("flat", "DISK", "LUMINANCE", 16, 20),
    ("flat", "RECT", "LUMINANCE", 16, 12),
    ("flat", "HULL", "PRODUCT", 16, 6),
    ("sparse", "BOXES", "PRODUCT", 16, 80),
    ("occluder", "HULL", "UNIFORM", 16, 96),
    ("mirror", "BOXES", "PRODUCT", 16, 24),
    ("glass", "BOXES", "PRODUCT", 16, 20),
]
CASE_IDS = [f"{s}-{p}-{d}" for s, p, d, _, _ in CASES]


@functools.lru_cache(maxsize=None)
def scene(name):
    built = SCENES[name][0]()
    return built, light_traced_pixels(built)


def regions(name, images):
    return check_regions(images, scene(name)[1])


@functools.lru_cache(maxsize=None)
def path_regions(name):
    _, K, spp = SCENES[name]
    return regions(name, render_seeds(scene(name)[0], K=K, sampler=SAMPLER, method="PATH", samples=spp,
                                      seed=PATH_SEED))


def light_regions(case, make_light_tracer=None):
    name, plane, direction, K, spp = case
    imgs = render_seeds(scene(name)[0], K=K, sampler=SAMPLER, method="LIGHT", samples=spp, plane_domain=plane,
                        direction_sampling=direction, seed=LIGHT_SEED,
                        make_light_tracer=make_light_tracer)
    return regions(name, imgs)


@functools.lru_cache(maxsize=None)
def correct_light_regions(case):
    return light_regions(case)


def rejects(case, make_light_tracer):
    """Whether PATH and a wrong light tracer agree, and their z scores."""
    a, b = path_regions(case[0]), light_regions(case, make_light_tracer)
    return agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_light_agrees_with_path(case):
    a, b = path_regions(case[0]), correct_light_regions(case)
    assert agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_check_rejects_5_percent_too_much_flux(case):
    """Sized for power: the light-traced part 5% too bright fails, by a margin."""
    a, b = path_regions(case[0]), correct_light_regions(case)
    b5 = light_regions(case, flux_scaled(1.05))
    power = power_z(a, b, b5)
    assert power >= MIN_POWER_Z, power
    assert not agree(a, b5), z_scores(a, b5)


# --- physically meaningful errors, one per scene at least ------------------
def _small_box_region(tracer):
    box = tracer.ctx.accel.box
    c = box.mean(axis=0)
    small = np.stack([c + (box[0] - c) * 0.6, c + (box[1] - c) * 0.6])
    tracer.region = plane_mod.make_region("HULL", small)


def _no_cosine(tracer):
    real = tracer.bsdf_eval

    def no_cos(kind, color, alpha, wo, wi, ng, ns, mode):
        f, pf, pr = real(kind, color, alpha, wo, wi, ng, ns, mode)
        return f / np.maximum(np.abs(np.einsum("ij,ij->i", wi, ng)), 1e-3)[:, None], pf, pr
    tracer.bsdf_eval = no_cos


class _AreaWithoutCosine(PdfScaled):
    """p(y|w) of the region as if its area did not shrink by |w . e_z| (the
    flat scene's projected area is |w_z| Sx Sy)."""

    def sample(self, w, u):
        y, p = self.inner.sample(w, u)
        return y, p * np.maximum(np.abs(w[:, 2]), 1e-3)


def _area_without_cosine(tracer):
    tracer.region = _AreaWithoutCosine(tracer.region, 1.0)


def _boxes_missing_an_object(tracer):
    """BOXES built from every object box but the last (the sparse cube)."""
    accel = tracer.ctx.accel
    tracer.region = plane_mod.make_region("BOXES", accel.box, tracer._object_boxes(accel)[:-1])


def _start_in_own_box(tracer):
    """Rays that start on their own box, not outside the scene: light leaks."""
    tracer.region._slide = lambda w, x: x + 1e-6 * w


def _mirror_reflects_into_the_surface(tracer):
    """A sign error in the light paths' mirror reflection: the direction
    points into the ball, the path is dropped, the light it carries is lost."""
    real = tracer.bsdf_sample

    def sample(kind, color, ior, wo, ng, ns, u, mode, alpha=None):
        wi, weight, pdf, delta, valid = real(kind, color, ior, wo, ng, ns, u, mode, alpha=alpha)
        m = kind == MIRROR
        wi = np.where(m[:, None], -wi, wi)
        return wi, np.where(m[:, None], 0.0, weight), pdf, delta, valid & ~m
    tracer.bsdf_sample = sample


def _glass_without_refraction(tracer):
    real = tracer.bsdf_sample

    def sample(kind, color, ior, wo, ng, ns, u, mode, alpha=None):
        return real(kind, color, np.where(kind == GLASS, 1.0, ior), wo, ng, ns, u, mode, alpha=alpha)
    tracer.bsdf_sample = sample


# (case, what, edit): strong errors need a fraction of their scene's samples.
SUN, FLAT = ("sun_diffuse", "BOXES", "PRODUCT", 16, 4), ("flat", "HULL", "PRODUCT", 16, 4)
TWINS = [
    (("sun_diffuse", "HULL", "PRODUCT", 16, 8), "plane pdf x1.2",
     lambda t: setattr(t, "region", PdfScaled(t.region, 1.2))),
    (SUN, "missing cosine", _no_cosine),
    (SUN, "region missing part of the box", _small_box_region),
    (("sun_diffuse", "RECT", "PRODUCT", 16, 8), "direction pdf x0.9",
     lambda t: setattr(t, "directions", PdfScaled(t.directions, 0.9))),
    (FLAT, "area without the projection cosine", _area_without_cosine),
    (("sparse", "BOXES", "PRODUCT", 16, 16), "BOXES missing an object", _boxes_missing_an_object),
    (("occluder", "BOXES", "PRODUCT", 16, 16), "BOXES start inside the wrong box",
     _start_in_own_box),
    (("mirror", "BOXES", "PRODUCT", 16, 24), "mirror reflection into the surface",
     _mirror_reflects_into_the_surface),
    (("glass", "BOXES", "PRODUCT", 16, 8), "light paths do not refract", _glass_without_refraction),
]


@pytest.mark.parametrize("case,what,edit", TWINS, ids=[f"{c[0]}-{w}" for c, w, _ in TWINS])
def test_check_rejects_a_wrong_light_tracer(case, what, edit):
    ok, z = rejects(case, wrong_light_tracer(edit))
    assert not ok, z


def test_twins_leave_path_and_other_tracers_alone():
    """A twin's edits live on its own LightTracer: a correct render after one
    is bit-identical to a correct render before it."""
    case = ("flat", "HULL", "PRODUCT", 1, 1)
    before = light_regions(case)
    light_regions(case, wrong_light_tracer(_area_without_cosine))
    after = light_regions(case)
    assert np.array_equal(before, after)
    assert not np.array_equal(before, light_regions(case, wrong_light_tracer(_area_without_cosine)))


def test_boxes_are_clustered_and_still_cover_every_object():
    from engine.core import light_tracer as light_mod
    rng = np.random.default_rng(0)
    lo = rng.uniform(-10, 10, (300, 3))
    boxes = np.stack([lo, lo + rng.uniform(0.1, 1, (300, 3))], axis=1)
    merged = light_mod.cluster_boxes(boxes, 32)
    assert len(merged) == 32
    inside = ((boxes[:, None, 0] >= merged[None, :, 0] - 1e-12) &
              (boxes[:, None, 1] <= merged[None, :, 1] + 1e-12)).all(axis=2)
    assert inside.any(axis=1).all()          # every object box lies in some cluster box
    assert len(light_mod.cluster_boxes(boxes[:5], 32)) == 5
