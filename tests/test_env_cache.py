"""The environment's texel arrays are shared across renders of the same map
(``environment._texels``): a persistent worker builds a context for every
render, and the map's tables cost more than the rest of it.  The cache must
give what a fresh build gives: the key holds the texels, the world's scale and
the interpolation, so a change of any of them builds anew; the shared arrays
are read-only, so no render can change another's."""
import numpy as np
import pytest

from engine.core import environment as env_mod
from engine.core.environment import Environment
from engine.core.scene_data import EnvironmentData


def _map(seed=0, h=16, w=32):
    return np.random.default_rng(seed).random((h, w, 3)).astype(np.float32) * 4.0


def _dirs(n=500):
    d = np.random.default_rng(7).normal(size=(3, n)).astype(np.float32)
    return d / np.linalg.norm(d, axis=0)


def _fresh(data):
    env_mod._TEXELS.clear()
    return Environment(data)


def test_the_same_map_shares_its_arrays_and_renders_the_same():
    img = _map()
    a = _fresh(EnvironmentData(image=img))
    ta = a.luminance_table()
    b = Environment(EnvironmentData(image=img.copy()))          # equal texels, another array
    assert b._pairs is a._pairs and b._flat is a._flat
    assert b.luminance_table() is ta
    c = _fresh(EnvironmentData(image=img))
    assert c._pairs is not a._pairs
    np.testing.assert_array_equal(b.eval3(_dirs()), c.eval3(_dirs()))
    np.testing.assert_array_equal(b.luminance_table(), c.luminance_table())


def _rot_z(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_the_luminance_sampler_is_shared_per_rotation():
    """The LUMINANCE sampler (a 4k map's costs 0.5-0.6 s) is kept with the
    cached texels: the same map and rotation give the same sampler; another
    rotation or other texels build their own, and each samples as a fresh
    build does."""
    img = _map()
    u = np.random.default_rng(3).random((400, 3))
    a = _fresh(EnvironmentData(image=img)).sampler("LUMINANCE")
    b = Environment(EnvironmentData(image=img.copy())).sampler("LUMINANCE")
    assert b is a
    rotated = Environment(EnvironmentData(image=img, mapping=_rot_z(30.0))).sampler("LUMINANCE")
    assert rotated is not a
    fresh_rot = _fresh(EnvironmentData(image=img, mapping=_rot_z(30.0))).sampler("LUMINANCE")
    for got, ref in ((rotated, fresh_rot), (b, _fresh(EnvironmentData(image=img)).sampler(
            "LUMINANCE"))):
        w, pdf = got.sample(u)
        w_ref, pdf_ref = ref.sample(u)
        np.testing.assert_array_equal(w, w_ref)
        np.testing.assert_array_equal(pdf, pdf_ref)
    # the rotation is part of the key: the rotated sampler's directions are not a's
    assert not np.allclose(rotated.sample(u)[0], a.sample(u)[0])
    img2 = img.copy()
    img2[2, 3] += 5.0
    assert Environment(EnvironmentData(image=img2)).sampler("LUMINANCE") is not a


def test_the_product_sampler_keys_on_the_area_function(monkeypatch):
    """A region class whose ``area`` is replaced (the class, the signature
    and the rotation unchanged) gets a sampler of its own."""
    from engine.core import plane
    img = _map(h=32, w=64)
    box = np.array([[-1.0, -1.0, 0.0], [1.0, 2.0, 0.5]])
    a = _fresh(EnvironmentData(image=img)).sampler("PRODUCT",
                                                   area=plane.make_region("HULL", box).area)
    plain = plane.HullRegion.area
    monkeypatch.setattr(plane.HullRegion, "area", lambda self, w: plain(self, w) * (1.5 + _dirs_z(w)))
    b = Environment(EnvironmentData(image=img)).sampler("PRODUCT",
                                                        area=plane.make_region("HULL", box).area)
    assert b is not a
    u = np.random.default_rng(2).random((200, 3))
    assert not np.array_equal(b.sample(u)[1], a.sample(u)[1])


def test_the_product_sampler_is_shared_per_region_and_rotation():
    """PRODUCT tables (luminance times the region's area(w), per texel) are
    kept with the texels by the region's class, its area function and its
    signature: an equal region shares, another box, another class or another
    rotation builds anew, each sampling as a fresh build; only the last
    SAMPLER_CACHE samplers stay."""
    from engine.core import plane
    img = _map(h=32, w=64)
    box = np.array([[-1.0, -1.0, 0.0], [1.0, 2.0, 0.5]])
    u = np.random.default_rng(5).random((300, 3))

    def product(env, region):
        return env.sampler("PRODUCT", area=region.area)

    a_env = _fresh(EnvironmentData(image=img))
    a = product(a_env, plane.make_region("HULL", box))
    b = product(Environment(EnvironmentData(image=img.copy())), plane.make_region("HULL", box))
    assert b is a
    other_box = product(Environment(EnvironmentData(image=img)),
                        plane.make_region("HULL", box * 2.0))
    other_kind = product(Environment(EnvironmentData(image=img)),
                         plane.make_region("RECT", box))

    class Skewed(plane.HullRegion):              # the same signature, another area(w)
        def area(self, w):
            return super().area(w) * (1.5 + _dirs_z(w))
    sk = plane.make_region("HULL", box)
    sk.__class__ = Skewed
    skewed = product(Environment(EnvironmentData(image=img)), sk)
    rotated = product(Environment(EnvironmentData(image=img, mapping=_rot_z(40.0))),
                      plane.make_region("HULL", box))
    got = [other_box, other_kind, skewed, rotated]
    assert len({id(x) for x in [a] + got}) == 5
    refs = [product(_fresh(EnvironmentData(image=img)), plane.make_region("HULL", box * 2.0)),
            product(_fresh(EnvironmentData(image=img)), plane.make_region("RECT", box)),
            product(_fresh(EnvironmentData(image=img)), sk),
            product(_fresh(EnvironmentData(image=img, mapping=_rot_z(40.0))),
                    plane.make_region("HULL", box))]
    for g, r in zip(got, refs):
        w, pdf = g.sample(u)
        w_ref, pdf_ref = r.sample(u)
        np.testing.assert_array_equal(w, w_ref)
        np.testing.assert_array_equal(pdf, pdf_ref)
    # bounded: one map's cache keeps the last SAMPLER_CACHE samplers
    env = _fresh(EnvironmentData(image=img))
    for k in range(env_mod.SAMPLER_CACHE + 2):
        product(env_mod.Environment(EnvironmentData(image=img)),
                plane.make_region("HULL", box * (1.0 + k)))
    assert len(env._texels.samplers) == env_mod.SAMPLER_CACHE


def _dirs_z(w):
    w = np.atleast_2d(np.asarray(w, np.float64))
    return np.abs(w[:, 2])


def test_texel_sums_are_kept_with_the_texels():
    """lights.world_integral and world_region_power's block luminance are
    computed once per cached map: a second Environment of the map gets the
    fresh build's values from the cache, and another map its own."""
    from engine.core import lights, plane
    img = _map(h=64, w=128)
    area = plane.make_region("HULL", np.array([[-1.0, -1.0, 0.0], [1.0, 2.0, 0.5]])).area
    a = _fresh(EnvironmentData(image=img, mapping=_rot_z(20.0)))
    ref = (lights.world_integral(a), lights.world_region_power(a, area, max_rows=16))
    assert set(a._texels.derived) == {"integral", ("blocks", 16)}
    b = Environment(EnvironmentData(image=img.copy(), mapping=_rot_z(20.0)))
    assert b._texels is a._texels
    assert (lights.world_integral(b), lights.world_region_power(b, area, max_rows=16)) == ref
    # another rotation shares the texels' sums; the region's areas are its own
    d = Environment(EnvironmentData(image=img, mapping=_rot_z(70.0)))
    assert d._texels is a._texels
    got = lights.world_region_power(d, area, max_rows=16)
    fresh = lights.world_region_power(_fresh(EnvironmentData(image=img, mapping=_rot_z(70.0))),
                                      area, max_rows=16)
    assert got == fresh and got != ref[1]
    img2 = img.copy()
    img2[:8] *= 3.0
    c = Environment(EnvironmentData(image=img2, mapping=_rot_z(20.0)))
    assert c._texels.derived == {}
    assert lights.world_integral(c) > ref[0]
    assert lights.world_region_power(c, area, max_rows=16) > ref[1]


@pytest.mark.parametrize("change", ["texel", "strength", "color", "interpolation"])
def test_any_change_builds_anew(change):
    img = _map()
    a = _fresh(EnvironmentData(image=img))
    a.luminance_table()
    kw = dict(image=img)
    if change == "texel":
        img2 = img.copy()
        img2[3, 5, 1] += 1.0
        kw["image"] = img2
    elif change == "strength":
        kw["strength"] = 2.0
    elif change == "color":
        kw["color"] = np.array([1.0, 0.5, 1.0])
    else:
        kw["interpolation"] = "Closest"
    b = Environment(EnvironmentData(**kw))
    c = _fresh(EnvironmentData(**kw))
    assert b._pairs is not a._pairs
    np.testing.assert_array_equal(b.eval3(_dirs()), c.eval3(_dirs()))
    np.testing.assert_array_equal(b.luminance_table(), c.luminance_table())
    assert not np.array_equal(b.eval3(_dirs()), a.eval3(_dirs())) or change == "interpolation"


def _strengths():
    """(strength 1, strength 2) radiance of one map, each Environment built
    after the other (the second may hit the cache)."""
    img = _map()
    env_mod._TEXELS.clear()
    one = Environment(EnvironmentData(image=img)).eval3(_dirs())
    two = Environment(EnvironmentData(image=img, strength=2.0)).eval3(_dirs())
    return one, two


def test_the_key_holds_the_scale(monkeypatch):
    one, two = _strengths()
    np.testing.assert_allclose(two, 2.0 * one, rtol=1e-6)
    # the wrong variant: the world's scale left out of the key, so the second
    # render gets the first one's scaled texels
    real, seen = env_mod._texels, {}

    def scale_blind(image, scale, closest):
        key = (np.asarray(image).shape, bool(closest))
        if key not in seen:
            seen[key] = real(image, scale, closest)
        return seen[key]
    monkeypatch.setattr(env_mod, "_texels", scale_blind)
    one, two = _strengths()
    assert not np.allclose(two, 2.0 * one, rtol=1e-3)


def test_shared_arrays_are_read_only():
    e = _fresh(EnvironmentData(image=_map()))
    for a in (e.image, e._flat, e._pairs, e.luminance_table()):
        with pytest.raises(ValueError):
            a[0] = 0


def test_the_cache_holds_the_last_maps_only():
    env_mod._TEXELS.clear()
    for s in range(env_mod.TEXEL_CACHE + 3):
        Environment(EnvironmentData(image=_map(s)))
    assert len(env_mod._TEXELS) == env_mod.TEXEL_CACHE


@pytest.mark.parametrize("interp", ["Linear", "Closest"])
@pytest.mark.parametrize("strength", [1.5, 1e32])
def test_derived_texel_arrays_are_their_definitions(interp, strength):
    """What ``_Texels`` and ``luminance_table`` build the fast way (whole
    texels as void items, a max down a wide view, the neighbourhood max on
    slices, the luminance channel by channel) is, bit for bit, what the
    plain expressions give: the bilinear pairs (texel i, its right
    neighbour, u wrapping) in the lanes' dtype (float64 past float32's
    range), the texel maximum, the luminance of the scaled float64 texels,
    and the 3x3 neighbourhood maximum of it (u wraps, t clamps)."""
    img = _map(3, 9, 13)
    img[4, 12] = 50.0                                  # on the seam: the wrap matters
    e = _fresh(EnvironmentData(image=img, strength=strength, interpolation=interp))
    tx = e._texels
    dt = np.dtype(np.float64 if strength > 1e30 else np.float32)
    assert tx.lanes_dtype == dt
    scaled = (img * e.scale.astype(dt)).astype(dt)
    want = np.concatenate([scaled, np.roll(scaled, -1, axis=1)], axis=2).reshape(-1, 6)
    assert tx.pairs.dtype == dt and np.array_equal(tx.pairs, want)
    assert np.array_equal(tx.img_max, img.reshape(-1, 3).max(axis=0).astype(np.float64))
    flat = img.reshape(-1, 3).astype(np.float64) * e.scale
    Y = env_mod.luminance(flat).reshape(img.shape[:2])
    assert np.array_equal(tx.flat, flat) and np.array_equal(e.texel_luminance(), Y)
    if interp == "Linear":
        Y = np.maximum.reduce([np.roll(Y, s, axis=1) for s in (-1, 0, 1)])
        Y = np.maximum(np.maximum(np.vstack([Y[:1], Y[:-1]]), np.vstack([Y[1:], Y[-1:]])), Y)
        assert not np.array_equal(Y, e.texel_luminance())     # the filter does something here
    assert np.array_equal(e.luminance_table(), Y)
