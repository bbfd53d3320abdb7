"""Image texture lookups (engine/core/texture.py): Blender's conventions checked
exactly at texel centres and between them, and textured renders where PATH
and LIGHT agree while a V-flipped light tracer fails."""
import functools

import numpy as np
import pytest

import scenes
from engine.core.scene_data import DIFFUSE, EnvironmentData, GLOSSY
from engine.core.texture import Texture, TextureData, srgb_to_linear
from stats import region_means, render_seeds, z_scores

W, H = 4, 3


def _texels():
    rng = np.random.default_rng(1)
    t = np.ones((H, W, 4), np.float32)
    t[..., :3] = rng.uniform(0.1, 0.9, (H, W, 3))
    return t


def _centre(i, j):
    return np.array([[(i + 0.5) / W, (j + 0.5) / H]])


@pytest.mark.parametrize("interp", ["Closest", "Linear"])
def test_texel_centres_and_v_direction(interp):
    t = _texels()
    tex = Texture(TextureData(t, interp, "REPEAT"))
    for j in range(H):
        for i in range(W):
            # row 0 of the texels is the bottom row: v = 0 is the bottom of the image
            assert np.allclose(tex.lookup(_centre(i, j)), t[j, i, :3], atol=1e-6)
    tex.flip_v = True                                   # wrong: rows read top-down
    assert not np.allclose(tex.lookup(_centre(0, 0)), t[0, 0, :3], atol=1e-3)
    tex.flip_v, tex.texel_offset = False, 0.5           # wrong: centres off by half a texel
    vals = np.concatenate([tex.lookup(_centre(i, 1)) for i in range(W)])
    assert not np.allclose(vals, t[1, :, :3], atol=1e-3)


def test_linear_between_centres_and_at_the_edges():
    t = _texels()
    mid = np.array([[1.0 / W, 0.5 / H]])                 # between texels 0 and 1 of row 0
    edge = np.array([[0.0, 0.5 / H]])                    # the left border of row 0
    lin = {e: Texture(TextureData(t, "Linear", e)) for e in ("REPEAT", "EXTEND", "CLIP")}
    assert np.allclose(lin["REPEAT"].lookup(mid), 0.5 * (t[0, 0, :3] + t[0, 1, :3]))
    assert np.allclose(lin["REPEAT"].lookup(edge), 0.5 * (t[0, 0, :3] + t[0, W - 1, :3]))
    assert np.allclose(lin["EXTEND"].lookup(edge), t[0, 0, :3])
    assert np.allclose(lin["CLIP"].lookup(edge), 0.5 * t[0, 0, :3])
    out = np.array([[-0.5 / W, 0.5 / H], [1.2, 0.5], [0.5, -0.7]])
    assert np.allclose(lin["CLIP"].lookup(out), 0.0)
    assert np.allclose(Texture(TextureData(t, "Closest", "CLIP")).lookup(out), 0.0)
    # REPEAT: a whole period away is the same lookup; EXTEND: the border texel
    assert np.allclose(lin["REPEAT"].lookup(mid + [[2.0, -3.0]]), lin["REPEAT"].lookup(mid))
    assert np.allclose(lin["EXTEND"].lookup(np.array([[5.0, 0.5 / H]])), t[0, W - 1, :3])


def test_srgb_is_decoded_after_interpolation():
    t = _texels()
    tex = Texture(TextureData(t, "Linear", "REPEAT", srgb_encoded=True))
    mid = np.array([[1.0 / W, 0.5 / H]])
    assert np.allclose(tex.lookup(mid), srgb_to_linear(0.5 * (t[0, 0, :3] + t[0, 1, :3])))
    tex.decode_srgb = False                              # wrong: not decoded
    assert not np.allclose(tex.lookup(mid), srgb_to_linear(0.5 * (t[0, 0, :3] + t[0, 1, :3])),
                           atol=1e-2)


def test_mapping_and_alpha():
    t = _texels()
    t[0, 0, 3] = 0.5
    M = np.zeros((3, 4))
    M[0, 0], M[1, 1], M[0, 3] = 2.0, 1.0, 0.25 / W       # u' = 2u + a quarter texel
    tex = Texture(TextureData(t, "Closest", "REPEAT", mapping=M))
    uv = np.array([[0.1 / W, 0.5 / H]])                  # u' = 0.45 texel: texel 0
    assert np.allclose(tex.lookup(uv), 0.5 * t[0, 0, :3])   # colour premultiplied by alpha
    assert np.allclose(tex.lookup(np.array([[np.nan, 0.0]])), 0.0)


# ---------------------------------------------------------------------------
# rendering: a textured quad and sphere, PATH vs LIGHT

K = 6
GRID = (3, 4)


def _scene(kind=DIFFUSE):
    V, F, N = scenes.quad(size=2.4)
    uq = (V[:, :2] + 1.2) / 2.4 * 1.6 - 0.3              # UVs -0.3 .. 1.3
    Vs, Fs, Ns = scenes.uv_sphere((0.5, 0.3, 0.45), 0.42, 24, 12)
    d = Vs[Fs] - np.array([0.5, 0.3, 0.45], np.float32)
    us = np.stack([0.5 + np.arctan2(d[..., 1], d[..., 0]) / (2 * np.pi),
                   0.5 + np.arcsin(np.clip(d[..., 2] / 0.42, -1, 1)) / np.pi], -1)
    cam = scenes.look_at((0, -2.3, 2.6), (0, 0.1, 0.2), fov_deg=45, width=24, height=18)
    mats = scenes.materials((kind, (1, 1, 1), 1.5, 0.4), (DIFFUSE, (1, 1, 1)))
    mats.texture = np.array([0, 0], np.int32)
    rng = np.random.default_rng(3)
    tex = np.ones((6, 8, 4), np.float32)
    tex[..., :3] = rng.uniform(0.1, 0.9, (6, 8, 3))
    sc = scenes.assemble([(V, F, N, 0), (Vs, Fs, Ns, 1)], cam,
                         EnvironmentData(image=scenes._soft_sky()), mats)
    sc.uvs = np.concatenate([uq[F], us]).astype(np.float32)
    sc.textures = [TextureData(tex, "Linear", "CLIP", srgb_encoded=True)]
    return sc


def _flip(ctx, tracer):
    for t in ctx.textures:
        t.flip_v = True


@functools.lru_cache(maxsize=None)
def _regions(method, kind=DIFFUSE, wrong=False):
    imgs = render_seeds(_scene(kind), K=K, method=method, samples=16,
                        seed=21 if method == "PATH" else 22, prepare=_flip if wrong else None)
    return region_means(imgs, GRID)


@pytest.mark.parametrize("kind", [DIFFUSE, GLOSSY])
def test_textured_light_tracer_agrees_with_path(kind):
    z = z_scores(_regions("LIGHT", kind), _regions("PATH", kind))
    assert (z < 4).all(), z


def test_v_flipped_light_tracer_fails():
    z = z_scores(_regions("LIGHT", DIFFUSE, True), _regions("PATH", DIFFUSE))
    assert z.max() > 4, z
