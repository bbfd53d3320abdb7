"""On a caustic, LIGHT at equal samples beats PATH by at least 10x in MSE.

Error is the mean squared error against a long LIGHT reference made of two
independent halves; the reference's own noise (a quarter of the halves'
mean squared difference) is subtracted, so both errors are those of the
renders alone.  The assertion is on error at equal samples, never on time.
"""
import functools

import numpy as np

import scenes
from engine import light_tracer as light_mod
from engine.renderer import render
from engine.scene_data import GLASS
from engine.settings import RenderSettings

SAMPLES = 128
REF_SAMPLES = 1024


@functools.lru_cache(maxsize=None)
def reference():
    sc = scenes.scene_caustic()
    a = render(sc, RenderSettings(method="LIGHT", samples=REF_SAMPLES, seed=901)).image.astype(np.float64)
    b = render(sc, RenderSettings(method="LIGHT", samples=REF_SAMPLES, seed=902)).image.astype(np.float64)
    return 0.5 * (a + b), float(((a - b) ** 2).mean() / 4.0)


def mse(method):
    ref, ref_var = reference()
    img = render(scenes.scene_caustic(), RenderSettings(method=method, samples=SAMPLES, seed=3)).image
    return float(((img - ref) ** 2).mean()) - ref_var


def test_light_has_ten_times_lower_error_on_the_caustic():
    e_path, e_light = mse("PATH"), mse("LIGHT")
    print(f"caustic MSE at {SAMPLES} spp: PATH {e_path:.4g}, LIGHT {e_light:.4g}, "
          f"ratio {e_path / e_light:.1f}")
    assert e_light > 0 and e_path / e_light >= 10.0


def test_the_ratio_check_rejects_a_light_tracer_without_caustics(monkeypatch):
    """Light paths that die at glass miss the caustic: the same check fails."""
    real = light_mod.bsdf.sample

    def no_glass(kind, *args):
        wi, weight, pdf, delta, valid = real(kind, *args)
        return wi, weight, pdf, delta, valid & (kind != GLASS)

    e_path = mse("PATH")
    monkeypatch.setattr(light_mod.bsdf, "sample", no_glass)
    e_light = mse("LIGHT")
    assert e_path / e_light < 10.0
