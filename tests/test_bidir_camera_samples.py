"""BIDIR's extra camera samples behind mirrors and glass (renderer.camera_lanes,
bidir.LightFractionPilot, ``bidir_camera_samples``).

A pixel whose camera ray meets a delta vertex first gets its light through
it, which no light subpath connects to: the light fraction c does not reduce
its error, more camera samples do.  The pilot marks those pixels and chooses
K camera samples per pass for them (with c); K - 1 of the lanes have no
light subpath, every lane weights its camera-only strategies (s = 0, 1) by
1 / K, and the base lane's connections and splats keep weight 1.  Checks
(DESIGN.md sec. 8), each with a wrong variant that must fail it:

- at K = 4 the image agrees with PATH (4 combined standard errors); with
  one lane too many per marked pixel (K more lanes, an off-by-one) it does not;
- the connections and splats are the same at any K, bit for bit (only the
  camera-only strategies take 1 / K); with the connections weighted 1 / K
  as well they are not;
- the variance of the marked pixels falls (here to about a quarter at K = 8
  against K = 2); with the more lanes drawing the base lane's numbers
  (correlated copies) it does not;
- the lanes' sample indices are distinct and past every pass's own;
- the automatic choice renders what the fixed one renders, on any worker count;
  at K = 8 processes and threads render the same bits.
"""
import functools

import numpy as np
import pytest

import scenes
from engine.core import bidir as bidir_mod
from engine.core import renderer
from engine.core.renderer import camera_lanes, render
from engine.core.settings import RenderSettings
from stats import agree, region_means, render_seeds, z_scores

K = 8
GRID = (2, 3)


@functools.lru_cache(maxsize=None)
def path_regions():
    return region_means(render_seeds(scenes.scene_glass(), K=K, method="PATH", samples=16,
                                     seed=7), GRID)


def connections_scaled(ctx, tracer):
    tracer.scale_camera_only = False


def test_camera_lanes_layout():
    pix = np.array([5, 6, 7])
    mult = np.array([1, 3, 2])
    lanes, index, scale, owner = camera_lanes(pix, 4, mult, samples=100)
    assert lanes.tolist() == [5, 6, 7, 6, 6, 7]
    assert owner.tolist() == [1, 1, 2]
    kmax = max(bidir_mod.CAMERA_MULTIPLICITIES)
    # base lanes at the pass's own index, the more ones past every pass's
    assert index[:3].tolist() == [4, 4, 4]
    assert index[3:].tolist() == [100 + 4 * (kmax - 1), 100 + 4 * (kmax - 1) + 1,
                                  100 + 4 * (kmax - 1)]
    assert np.allclose(scale, [1, 1 / 3, 1 / 2, 1 / 3, 1 / 3, 1 / 2])
    # distinct (pixel, index) over all passes of a render at the largest K
    S = 50
    seen = set()
    for p in range(S):
        lanes, index, _, _ = camera_lanes(pix, p, np.full(3, kmax), samples=S)
        seen.update(zip(lanes.tolist(), index.tolist()))
    assert len(seen) == S * 3 * kmax


def test_more_camera_samples_agree_with_path():
    imgs = []
    for seed in range(13000, 13000 + K):
        r = render(scenes.scene_glass(), RenderSettings(
            method="BIDIR", samples=8, seed=seed, bidir_light_fraction=0.25,
            bidir_camera_samples=4))
        assert r.stats["bidir_camera_samples"] == 4
        assert r.stats["bidir_pilot"]["delta_pixels"] > 0
        imgs.append(r.image.astype(np.float64))
    a, b = path_regions(), region_means(np.stack(imgs), GRID)
    assert agree(a, b), z_scores(a, b)


def one_lane_too_many(pixels, sample, mult, samples):
    """The wrong lanes: K more lanes per marked pixel in place of K - 1 (an
    off-by-one), each still weighted 1 / K: those pixels' camera strategies
    count (K + 1) / K times."""
    lanes, index, scale, owner = camera_lanes(pixels, sample, np.where(mult > 1, mult + 1, 1),
                                              samples)
    m = np.concatenate([mult, mult.take(owner)])
    return lanes, index, 1.0 / m, owner


def test_rejects_one_lane_too_many(monkeypatch):
    a = path_regions()
    monkeypatch.setattr(renderer, "camera_lanes", one_lane_too_many)
    imgs = np.stack([render(scenes.scene_glass(), RenderSettings(
        method="BIDIR", samples=8, seed=13000 + j, bidir_light_fraction=0.25,
        bidir_camera_samples=4), processes=False).image.astype(np.float64) for j in range(K)])
    b = region_means(imgs, GRID)
    print(f"one more lane than K - 1: max z {z_scores(a, b).max():.1f}")
    assert not agree(a, b)


def _strategies(k, prepare=None):
    return render(scenes.scene_mirror(), RenderSettings(
        method="BIDIR", samples=8, seed=21, bidir_light_fraction=0.25, bidir_camera_samples=k,
        bidir_strategy_images=True), processes=False, prepare=prepare).strategies


def test_connections_and_splats_do_not_depend_on_k():
    """The base lanes draw the same numbers and carry the same light subpaths
    at any K, and only their camera-only strategies (s = 0, 1) are weighted
    1 / K: the strategy images with s >= 2 (connections, splats) are the same
    at K = 2 and K = 8, bit for bit, and those of s = 0, 1 differ.  With the
    connections weighted 1 / K as well, they differ too."""
    def split(im):
        inner = {key: v for key, v in im.items() if isinstance(key, tuple) and key[0] >= 2}
        camera = {key: v for key, v in im.items() if isinstance(key, tuple) and key[0] < 2}
        return inner, camera
    (i2, c2), (i8, c8) = split(_strategies(2)), split(_strategies(8))
    assert i2 and c2 and any(v.any() for v in i2.values())
    assert all(np.array_equal(i2[key], i8[key]) for key in i2)
    assert not all(np.array_equal(c2[key], c8[key]) for key in c2)
    w2, w8 = (split(_strategies(k, connections_scaled))[0] for k in (2, 8))
    assert not all(np.array_equal(w2[key], w8[key]) for key in w2)


def _marked_pixel_variance(k, seeds=12):
    """The mean over the pixels the pilot marked (in every render) of each
    pixel's variance over ``seeds`` renders at ``bidir_camera_samples = k``
    (threads, so a test may replace camera_lanes)."""
    marked = []
    decide = bidir_mod.LightFractionPilot.decide

    def spy(self):
        out = decide(self)
        marked.append(self._delta > 0)
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(bidir_mod.LightFractionPilot, "decide", spy)
    try:
        imgs = np.stack([render(scenes.scene_glass(), RenderSettings(
            method="BIDIR", samples=8, seed=500 + j, bidir_light_fraction=0.25,
            bidir_camera_samples=k), processes=False).image.astype(np.float64)
            for j in range(seeds)])
    finally:
        mp.undo()
    mask = np.logical_and.reduce(marked).reshape(imgs.shape[1:3])
    var = imgs.var(axis=0, ddof=1).mean(axis=2)
    return float(var[mask].mean()), int(mask.sum())


def test_more_camera_samples_reduce_the_marked_pixels_variance(monkeypatch):
    v2, n = _marked_pixel_variance(2)
    v8, _ = _marked_pixel_variance(8)

    def copies(pixels, sample, mult, samples):
        lanes, index, scale, owner = camera_lanes(pixels, sample, mult, samples)
        index = np.concatenate([index[:len(pixels)], index[:len(pixels)].take(owner)])
        return lanes, index, scale, owner

    monkeypatch.setattr(renderer, "camera_lanes", copies)
    v8_copies, _ = _marked_pixel_variance(8)
    print(f"{n} marked pixels: variance K = 2 {v2:.4g}, K = 8 {v8:.4g}, "
          f"K = 8 as copies of one lane {v8_copies:.4g}")
    assert n > 20
    assert v8 < 0.6 * v2
    assert not v8_copies < 0.6 * v2


@pytest.mark.parametrize("workers", [1, 2])
def test_automatic_choice_is_the_fixed_one_on_any_worker_count(workers):
    """The automatic K (and c) rerendered as fixed settings give the same image,
    bit for bit, on processes and threads."""
    sc = scenes.scene_caustic_glass()
    auto = render(sc, RenderSettings(method="BIDIR", samples=10, seed=3, threads=workers))
    k = auto.stats["bidir_camera_samples"]
    c = auto.stats["bidir_light_fraction"]
    print("chosen", c, k, auto.stats["bidir_pilot"])
    assert k > 1
    fixed = RenderSettings(method="BIDIR", samples=10, seed=3, threads=workers,
                           bidir_light_fraction=c, bidir_camera_samples=k)
    for processes in (True, False):
        r = render(sc, fixed, processes=processes)
        assert r.stats["bidir_camera_samples"] == k
        assert np.array_equal(auto.image, r.image)


@pytest.mark.parametrize("c", [1.0, 0.25])
def test_eight_camera_samples_render_the_same_on_processes_and_threads(c):
    """At K = 8 the lanes are long enough that OpenBLAS splits a float32
    matrix-vector product among its threads (the thread fallback runs the
    default BLAS threads, a worker process one), and the seams round
    differently: the camera's cosine at the first vertex was such a product
    and put 3 values 9.5e-7 apart.  The images must be equal bit for bit."""
    sc = scenes.scene_caustic_glass()
    s = RenderSettings(method="BIDIR", samples=10, seed=3, threads=2,
                       bidir_light_fraction=c, bidir_camera_samples=8)
    a = render(sc, s, processes=True)
    b = render(sc, s, processes=False)
    assert a.stats["worker_mode"] == "processes" and b.stats["worker_mode"] == "threads"
    assert np.array_equal(a.image, b.image)


def test_bad_camera_samples_are_refused():
    for bad in (-1, 9, 2.5, True):
        with pytest.raises(ValueError, match="bidir_camera_samples"):
            RenderSettings(method="BIDIR", bidir_camera_samples=bad).validated()
