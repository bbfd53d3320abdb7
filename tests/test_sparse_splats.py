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
    """The wrong variant: the job's last nonzero pixel is lost, from the
    frame-sized image or from rows the tracer binned itself."""
    img = b.image
    if img is not None and img.ndim == 2:
        pix = np.flatnonzero(img.any(axis=1))[:-1]
        b.image_pix, b.image_rows, b.image = pix, img.take(pix, axis=0), None
    elif img is None and b.image_pix is not None and len(b.image_pix):
        b.image_pix, b.image_rows = b.image_pix[:-1], b.image_rows[:-1]
    return b


@pytest.mark.parametrize("method", ["LIGHT", "BIDIR"])
@pytest.mark.parametrize("rows_below", [None, 0])
def test_rows_render_the_whole_image_bit_for_bit(method, rows_below, monkeypatch):
    """Rows as the render makes them (``rows_below`` None: the tracers bin
    few splats straight to rows, ``light_tracer.splat_rows``; 0: always)
    against the whole frame-sized image added as it is."""
    from engine.core import light_tracer
    below = light_tracer.ROWS_BELOW if rows_below is None else rows_below
    monkeypatch.setattr(light_tracer, "ROWS_BELOW", below)
    rows = _render(method)
    monkeypatch.setattr(light_tracer, "ROWS_BELOW", 10 ** 12)     # the tracers' images ...
    monkeypatch.setattr(renderer, "sparse_splats", _dense)        # ... added whole
    dense = _render(method)
    assert np.array_equal(rows.image, dense.image)
    monkeypatch.setattr(light_tracer, "ROWS_BELOW", below)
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


@pytest.mark.parametrize("wrong", [False, True])
def test_splat_rows_are_the_image_rows(wrong):
    """``light_tracer.splat_rows`` against the frame-sized image it stands in
    for: the same pixels and sums, bit for bit (zero sums left out); None
    where the splats are too many for the image's size.  ``wrong`` sums the
    rows in another order (caught: the last bits differ)."""
    from engine.core.light_tracer import ROWS_BELOW, bin_rgb, splat_rows
    rng = np.random.default_rng(3)
    npix, m = 50_000, 4_000
    px = rng.integers(0, npix // 20, m)               # many splats a pixel
    val = rng.random((m, 3)) * 10.0 ** rng.uniform(-3, 3, (m, 1))
    val[:5] = 0.0                                    # a zero-sum pixel at most
    img = bin_rgb(px, val, npix)
    ref = np.flatnonzero(img.any(axis=1))
    order = rng.permutation(m) if wrong else np.arange(m)
    pix, rows = splat_rows(px[order], val[order], npix)
    same = np.array_equal(pix, ref) and np.array_equal(rows, img[ref])
    assert same != wrong
    many = npix // ROWS_BELOW
    assert splat_rows(rng.integers(0, npix, many), rng.random((many, 3)), npix) is None
    assert splat_rows(px[: many - 1], val[: many - 1], npix) is not None


def _add_at(out, idx, val):
    """The wrong variant: each value added to ``out`` on its own (np.add.at),
    not each lane's values summed first: other roundings where lanes repeat."""
    np.add.at(out, idx, val)


@pytest.mark.parametrize("cols", [3, 6])
@pytest.mark.parametrize("m", [300, 3000, 30000])
def test_add_rgb_is_the_binned_sum(m, cols):
    """``light_tracer.add_rgb`` (through the distinct lanes when the values
    are few) adds the same sums as ``out += bin_rgb(...)``, bit for bit,
    with repeated lanes, for RGB and for the pilot's six candidates (whose
    moments were one bincount per column); the check rejects adding the
    values one by one."""
    from engine.core.light_tracer import ADD_UNIQUE_BELOW, add_rgb, bin_rgb
    rng = np.random.default_rng(m)
    n = 20000
    idx = rng.integers(0, n // 50 if m < 1000 else n, m)        # lanes repeat
    val = rng.random((m, cols)) * 10.0 ** rng.uniform(-3, 3, (m, 1))
    base = rng.random((n, cols))
    want = base + bin_rgb(idx, val, n)
    per_column = base.copy()
    for k in range(cols):
        per_column[:, k] += np.bincount(idx, weights=val[:, k], minlength=n)
    assert np.array_equal(per_column, want)
    for add, same in ((add_rgb, True), (_add_at, False)):
        got = base.copy()
        add(got, idx, val)
        assert np.array_equal(got, want) == same, (add.__name__, m)
    assert (m * ADD_UNIQUE_BELOW < n) == (m < 2000)     # both of add_rgb's ways are seen


@pytest.mark.parametrize("m", [300, 30000])
def test_add_rgb3_is_add_rgb_on_rows(m):
    """``light_tracer.add_rgb3`` (BIDIR's and VCM's per-lane radiance, held as
    (3, n) channel rows) adds the same sums as ``add_rgb`` on the transposed
    arrays, bit for bit, through both of its ways, also from a transposed
    (non-contiguous) view; the check rejects adding the values one by one,
    and the distinct-lane add of ``_Accum.camera3`` equals the (n, 3) fancy
    add it replaced."""
    from engine.core.bidir import _Accum
    from engine.core.light_tracer import add_rgb, add_rgb3
    rng = np.random.default_rng(m + 1)
    n = 20000
    idx = rng.integers(0, n // 50 if m < 1000 else n, m)
    val = rng.random((m, 3)) * 10.0 ** rng.uniform(-3, 3, (m, 1))
    base = rng.random((n, 3))
    want = base.copy()
    add_rgb(want, idx, val)
    for rows in (np.ascontiguousarray(val.T), val.T):
        got = np.ascontiguousarray(base.T)
        add_rgb3(got, idx, rows)
        assert np.array_equal(got.T, want)
    wrong = np.ascontiguousarray(base.T)
    for c in range(3):
        np.add.at(wrong[c], idx, val[:, c])
    assert not np.array_equal(wrong.T, want)
    lanes = rng.permutation(n)[:m]                       # distinct lanes
    v = val[:len(lanes)]
    acc = _Accum(n, 1, False)
    acc.rad3[:] = base.T
    acc.camera3(lanes, np.ascontiguousarray(v.T), 0, 2)
    old = base.copy()
    old[lanes] += v
    assert np.array_equal(acc.radiance, old)
