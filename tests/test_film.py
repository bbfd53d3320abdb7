"""Film.add_camera: a batch of consecutive pixels is added through slices
(engine/core/film.py), any other pixel list through a gather and scatter;
both must give the reference sums exactly, and NaN/Inf samples are counted
and dropped either way."""
import numpy as np
import pytest

from engine.core.film import Film


def reference(n, batches):
    s, c, bad = np.zeros((n, 3)), np.zeros(n), 0
    for pix, rad in batches:
        for p, r in zip(pix, rad):
            if np.isfinite(r).all():
                s[p] += r
            else:
                bad += 1
            c[p] += 1
    return s, c, bad


@pytest.mark.parametrize("pixels", [
    np.arange(5, 17),                                  # a run: slices
    np.array([7]),                                     # one pixel
    np.array([4, 6, 5, 7]),                            # ends n - 1 apart, not a run
    np.array([0, 2, 1, 3, 4, 5, 6, 8, 7, 9, 10, 11]),  # the same, longer
    np.array([3, 9, 1, 0]),                            # scattered
], ids=["run", "single", "shuffled4", "shuffled12", "scattered"])
def test_add_camera_matches_reference(pixels):
    rng = np.random.default_rng(len(pixels))
    rad = rng.random((len(pixels), 3))
    rad[len(pixels) // 2, 1] = np.nan
    if len(pixels) > 2:
        rad[0, 2] = np.inf
    f = Film(6, 3)
    f.add_camera(pixels, rad)
    f.add_camera(pixels, rad[::-1].copy())
    s, c, bad = reference(18, [(pixels, rad), (pixels, rad[::-1])])
    assert np.array_equal(f.camera_sum, s) and np.array_equal(f.camera_count, c)
    assert f.nonfinite_samples == bad


def test_endpoint_only_run_check_would_misplace_samples():
    """The wrong variant of the run test (ends n - 1 apart, order unchecked)
    adds a shuffled batch's samples to the wrong pixels."""
    pixels = np.array([4, 6, 5, 7])
    rad = np.arange(12, dtype=float).reshape(4, 3)
    wrong = np.zeros((18, 3))
    wrong[4:8] += rad                      # what an endpoint-only check would do
    f = Film(6, 3)
    f.add_camera(pixels, rad)
    assert not np.array_equal(wrong, f.camera_sum)
    assert np.array_equal(f.camera_sum[[4, 6, 5, 7]], rad)
