"""LIGHT and PATH agree, region by region, within 4 combined standard errors.

Each scene targets a known weak spot (issue 3).  Every plane region and every
direction density must give the same answer as the path tracer; deliberately
broken light tracers (a wrong plane pdf, a missing cosine, a region that
misses part of the box, a BOXES start inside the wrong box) must fail the
same check.
"""
import functools

import numpy as np
import pytest

import scenes
from engine import bsdf as bsdf_mod
from engine import light_tracer as light_mod
from engine import plane as plane_mod
from stats import agree, region_means, render_seeds, z_scores

K = 12
SAMPLES = 16
GRID = (2, 3)
ALL = [(p, d) for p in ("DISK", "RECT", "HULL", "BOXES") for d in ("UNIFORM", "LUMINANCE", "PRODUCT")]


@functools.lru_cache(maxsize=None)
def path_regions(name):
    imgs = render_seeds(getattr(scenes, name)(), K=K, method="PATH", samples=SAMPLES, seed=7)
    return region_means(imgs, GRID)


# DISK + UNIFORM under the 300x sun is heavy-tailed: over 240 renders of
# scene_sparse, region 3 has mean 0.536 (= PATH) but median 0.509, and ~10 %
# of renders carry the rare sun hits.  With K = 12 a quarter of the seed sets
# holds none, and their standard error (the bulk's, small under SOBOL) makes
# an unbiased estimator fail by 10+ (issue 9); K = 48 sees the tail.
K_HEAVY = 48


def light_regions(name, plane="HULL", direction="PRODUCT", samples=SAMPLES):
    k = K_HEAVY if (plane, direction) == ("DISK", "UNIFORM") else K
    imgs = render_seeds(getattr(scenes, name)(), K=k, method="LIGHT", samples=samples,
                        plane_domain=plane, direction_sampling=direction, seed=11)
    return region_means(imgs, GRID)


# The plane-sensitive scenes get every region x density; the others the default.
@pytest.mark.parametrize("name", ["scene_sun_diffuse", "scene_flat", "scene_sparse", "scene_occluder"])
@pytest.mark.parametrize("plane,direction", ALL)
def test_every_variant_agrees(name, plane, direction):
    a, b = path_regions(name), light_regions(name, plane, direction)
    assert agree(a, b), z_scores(a, b)


@pytest.mark.parametrize("name", ["scene_mirror", "scene_glass"])
@pytest.mark.parametrize("plane,direction", [("HULL", "PRODUCT"), ("DISK", "LUMINANCE")])
def test_specular_scenes_agree(name, plane, direction):
    a, b = path_regions(name), light_regions(name, plane, direction)
    assert agree(a, b), z_scores(a, b)


# --- the same check rejects broken light tracers ---------------------------
def _patch_region(monkeypatch, wrap):
    orig = light_mod.LightTracer.__init__

    def init(self, ctx):
        orig(self, ctx)
        wrap(self)

    monkeypatch.setattr(light_mod.LightTracer, "__init__", init)


def test_rejects_plane_pdf_off_by_a_factor(monkeypatch):
    def wrap(tracer):
        inner = tracer.region.sample
        tracer.region.sample = lambda w, u: (lambda y, p: (y, p * 1.2))(*inner(w, u))
    _patch_region(monkeypatch, wrap)
    assert not agree(path_regions("scene_sun_diffuse"), light_regions("scene_sun_diffuse"))


def test_rejects_missing_cosine(monkeypatch):
    real = bsdf_mod.diffuse_eval

    def no_cos(color, wo, wi, ng, ns, mode=bsdf_mod.RADIANCE):
        f = real(color, wo, wi, ng, ns, mode)
        return f / np.maximum(np.abs(bsdf_mod.dot(wi, ng)), 1e-3)[:, None]
    monkeypatch.setattr(light_mod.bsdf, "diffuse_eval", no_cos)
    assert not agree(path_regions("scene_sun_diffuse"), light_regions("scene_sun_diffuse"))


def test_rejects_region_missing_part_of_the_box(monkeypatch):
    def wrap(tracer):
        box = tracer.ctx.accel.box
        c = box.mean(axis=0)
        small = np.stack([c + (box[0] - c) * 0.6, c + (box[1] - c) * 0.6])
        tracer.region = plane_mod.make_region("HULL", small)
    _patch_region(monkeypatch, wrap)
    assert not agree(path_regions("scene_sun_diffuse"), light_regions("scene_sun_diffuse"))


def test_rejects_boxes_start_inside_the_wrong_box(monkeypatch):
    """Rays that start on the small cube's box skip the roof: light leaks."""
    monkeypatch.setattr(plane_mod.BoxesRegion, "_slide", lambda self, w, x: x + 1e-6 * w)
    b = light_regions("scene_occluder", "BOXES", "PRODUCT")
    assert not agree(path_regions("scene_occluder"), b)


def test_boxes_are_clustered_and_still_cover_every_object():
    rng = np.random.default_rng(0)
    lo = rng.uniform(-10, 10, (300, 3))
    boxes = np.stack([lo, lo + rng.uniform(0.1, 1, (300, 3))], axis=1)
    merged = light_mod.cluster_boxes(boxes, 32)
    assert len(merged) == 32
    inside = ((boxes[:, None, 0] >= merged[None, :, 0] - 1e-12) &
              (boxes[:, None, 1] <= merged[None, :, 1] + 1e-12)).all(axis=2)
    assert inside.any(axis=1).all()          # every object box lies in some cluster box
    assert len(light_mod.cluster_boxes(boxes[:5], 32)) == 5
