"""Furnace: a diffuse sphere of albedo 0.8 under uniform radiance 1 is 0.8."""
import numpy as np
import pytest

from engine import context as context_mod
from engine import light_tracer as light_mod
from scenes import furnace_scene
from stats import agree, region_means, render_seeds, z_scores

ALBEDO = 0.8


def sphere_and_background(images):
    """Samples of the sphere's centre and of a background corner."""
    K, H, W, _ = images.shape
    cy, cx = H // 2, W // 2
    sphere = images[:, cy - 3:cy + 3, cx - 3:cx + 3].mean(axis=(1, 2, 3))
    corner = images[:, :3, :3].mean(axis=(1, 2, 3))
    return sphere[:, None], corner[:, None]


# LIGHT at 32 spp: at 8 spp the sphere centre's standard error over K = 8
# seeds is ~0.038, so the 20 % error of the wrong plane pdf below was only
# ~4.2 standard errors away: about even odds (issue 9 measured it).
LIGHT_SAMPLES = 32


@pytest.mark.parametrize("method", ["PATH", "LIGHT"])
def test_furnace(method):
    imgs = render_seeds(furnace_scene(), K=8, method=method,
                        samples=8 if method == "PATH" else LIGHT_SAMPLES)
    sphere, bg = sphere_and_background(imgs)
    assert agree(sphere, ALBEDO), z_scores(sphere, ALBEDO)
    assert np.allclose(bg, 1.0)


class _ScaledPdf:
    """A direction sampler whose reported pdf is off by a factor."""

    def __init__(self, inner, factor):
        self.inner, self.factor = inner, factor

    def sample(self, u):
        w, p = self.inner.sample(u)
        return w, p * self.factor

    def pdf(self, w):
        return self.inner.pdf(w) * self.factor


def test_furnace_check_rejects_wrong_nee_pdf(monkeypatch):
    orig = context_mod.RenderContext.__init__

    def broken(self, *a, **k):
        orig(self, *a, **k)
        self.env_sampler = _ScaledPdf(self.env_sampler, 0.7)

    monkeypatch.setattr(context_mod.RenderContext, "__init__", broken)
    imgs = render_seeds(furnace_scene(), K=8, method="PATH", samples=8)
    sphere, _ = sphere_and_background(imgs)
    assert not agree(sphere, ALBEDO)


def test_furnace_check_rejects_wrong_plane_pdf(monkeypatch):
    orig = light_mod.LightTracer.__init__

    def broken(self, ctx):
        orig(self, ctx)
        region = self.region
        inner = region.sample

        class Wrapped:
            def __getattr__(self, name):
                return getattr(region, name)

            def sample(self, w, u):
                y, p = inner(w, u)
                return y, p * 1.25

        self.region = Wrapped()

    monkeypatch.setattr(light_mod.LightTracer, "__init__", broken)
    imgs = render_seeds(furnace_scene(), K=8, method="LIGHT", samples=LIGHT_SAMPLES)
    sphere, _ = sphere_and_background(imgs)
    assert not agree(sphere, ALBEDO)
