"""On a caustic, LIGHT at equal samples beats PATH by at least 10x in MSE.

Error is the mean squared error against a long LIGHT reference made of two
independent halves; the reference's own noise (a quarter of the halves'
squared difference) is subtracted, so both errors are those of the renders
alone.  It is taken over the pixels that see the floor (with its caustic) or
the sky directly: the view through the ball (E S+ D paths) is path traced by
both methods, so it says nothing about light tracing.  The assertion is on
error at equal samples, never on time.
"""
import functools

import numpy as np

import scenes
from engine import light_tracer as light_mod
from engine.renderer import render
from engine.context import RenderContext
from engine.scene_data import DIFFUSE
from engine.settings import RenderSettings

SAMPLES = 256
REF_SAMPLES = 1024


@functools.lru_cache(maxsize=None)
def direct_view_mask():
    """Pixels whose centre sees a diffuse surface or the sky first."""
    sc = scenes.scene_caustic()
    ctx = RenderContext(sc, RenderSettings())
    cam = ctx.camera
    pix = np.arange(cam.num_pixels)
    o, d = cam.generate_rays(pix % cam.width + 0.5, pix // cam.width + 0.5)
    h = ctx.accel.intersect(o, d)
    kind = ctx.mat_kind[ctx.accel.material[h.prim]]
    return ((~h.hit) | (kind == DIFFUSE)).reshape(cam.height, cam.width)


@functools.lru_cache(maxsize=None)
def reference():
    sc = scenes.scene_caustic()
    a = render(sc, RenderSettings(method="LIGHT", samples=REF_SAMPLES, seed=901)).image.astype(np.float64)
    b = render(sc, RenderSettings(method="LIGHT", samples=REF_SAMPLES, seed=902)).image.astype(np.float64)
    m = direct_view_mask()
    return 0.5 * (a + b), float(((a - b) ** 2)[m].mean() / 4.0)


def mse(method):
    ref, ref_var = reference()
    img = render(scenes.scene_caustic(), RenderSettings(method=method, samples=SAMPLES, seed=3)).image
    return float(((img - ref) ** 2)[direct_view_mask()].mean()) - ref_var


def test_light_has_ten_times_lower_error_on_the_caustic():
    e_path, e_light = mse("PATH"), mse("LIGHT")
    print(f"caustic MSE at {SAMPLES} spp: PATH {e_path:.4g}, LIGHT {e_light:.4g}, "
          f"ratio {e_path / e_light:.1f}")
    assert direct_view_mask().mean() > 0.5
    assert e_light > 0 and e_path / e_light >= 10.0


def test_the_ratio_check_rejects_a_light_tracer_with_a_wrong_pdf(monkeypatch):
    """Directions drawn with a pdf reported 2x too small (flux 2x too high)."""
    orig = light_mod.LightTracer.__init__

    def init(self, ctx):
        orig(self, ctx)
        inner = self.directions.sample
        self.directions.sample = lambda u: (lambda w, p: (w, p * 0.5))(*inner(u))

    e_path = mse("PATH")
    monkeypatch.setattr(light_mod.LightTracer, "__init__", init)
    e_light = mse("LIGHT")
    print(f"wrong-pdf LIGHT MSE {e_light:.4g}, ratio {e_path / e_light:.1f}")
    assert e_path / e_light < 10.0
