"""A batch's splats travel as rows (``renderer.sparse_splats``): the pixels
with a nonzero sum and their sums, not the whole frame, so the parent adds a
few rows per job where it added an image.  The film must come out the same,
bit for bit, as with the whole image; a variant that loses one row a job
(its last nonzero pixel) must not."""
import numpy as np
import pytest

import scenes
from engine.core import renderer
from engine.core.renderer import render
from engine.core.settings import RenderSettings


def _render(method):
    # BIDIR at c = 1 (its pilot chooses c = 0 here, and the pilot's passes
    # leave the image): light subpaths in every pass
    extra = dict(bidir_light_fraction=1.0, bidir_camera_samples=1) if method == "BIDIR" else {}
    s = RenderSettings(method=method, samples=10, seed=4, threads=2, **extra)
    return render(scenes.scene_caustic_glass(), s, processes=False)


def _dense(b):
    return b


def _one_row_lost(b):
    img = b.image
    if img is None or img.ndim != 2:
        return b
    pix = np.flatnonzero(img.any(axis=1))[:-1]
    b.image_pix, b.image_rows, b.image = pix, img.take(pix, axis=0), None
    return b


@pytest.mark.parametrize("method", ["LIGHT", "BIDIR"])
def test_rows_render_the_whole_image_bit_for_bit(method, monkeypatch):
    rows = _render(method)
    monkeypatch.setattr(renderer, "sparse_splats", _dense)
    dense = _render(method)
    assert np.array_equal(rows.image, dense.image)
    monkeypatch.setattr(renderer, "sparse_splats", _one_row_lost)
    assert not np.array_equal(_render(method).image, dense.image)


def test_rows_are_the_nonzero_pixels():
    from engine.core.light_tracer import LightBatch
    img = np.zeros((6, 3))
    img[1] = (0.0, 0.0, 2.0)
    img[4] = (1.0, 0.5, 0.0)
    b = renderer.sparse_splats(LightBatch(image=img.copy(), paths=6, hit_scene=0,
                                          reached_camera=0, splats=2, splat_sum=0.0,
                                          splat_max=0.0))
    assert b.image is None and b.image_pix.tolist() == [1, 4]
    np.testing.assert_array_equal(b.image_rows, img[[1, 4]])
