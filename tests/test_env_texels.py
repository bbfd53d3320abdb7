"""Negative texels in the world image: noise is clamped silently, real loss is reported.

Blender's bundled HDRIs hold hundreds of texels a little below zero (lossy
compression noise, about -1e-3); a user cannot act on a warning about them.
A map with negative radiance of the size of its content gets a warning that
says how much of the map's power the clamp changes.
"""
import glob
import importlib.util
import os

import numpy as np
import pytest

from engine.core.environment import NEGATIVE_NOISE_SHARE, Environment, clamp_negative_texels
from engine.core.exr_io import read_exr
from engine.core.scene_data import EnvironmentData


def _bundled_worlds():
    spec = importlib.util.find_spec("bpy")          # locates the wheel without importing it
    roots = list(spec.submodule_search_locations or []) if spec else []
    found = []
    for root in roots:
        found += glob.glob(os.path.join(root, "*", "datafiles", "studiolights", "world", "*.exr"))
    return sorted(found)


WORLDS = _bundled_worlds()


def test_bundled_worlds_are_found():
    # Blender 5.0 ships eight; the check below is vacuous if none is found.
    assert len(WORLDS) >= 8, WORLDS


@pytest.mark.parametrize("path", WORLDS, ids=[os.path.basename(p) for p in WORLDS])
def test_bundled_world_noise_is_clamped_silently(path):
    img = read_exr(path, top_row_first=True)[..., :3]
    env = Environment(EnvironmentData(image=img))
    assert not [w for w in env.warnings if "negative" in w], env.warnings
    assert env.image.min() >= 0.0


def test_old_rule_warns_on_the_bundled_noise():
    """The wrong variant (every negative texel is news) fires on Blender's own maps."""
    noisy = [p for p in WORLDS if (read_exr(p)[..., :3] < 0).any()]
    assert len(noisy) >= 4, noisy
    for p in noisy:
        img = read_exr(p, top_row_first=True)[..., :3]
        _, msg = clamp_negative_texels(img, noise_share=0.0)
        assert msg is not None and "negative texels" in msg, p


def _map_with_block(value, h=32, w=64):
    img = np.full((h, w, 3), 0.5, np.float32)
    img[20:22, 10:14] = value
    return img


def test_real_negative_radiance_is_reported_with_its_share():
    img = _map_with_block(-3.0)
    out, msg = clamp_negative_texels(img)
    assert out.min() == 0.0 and out.dtype == img.dtype
    assert msg is not None and msg.startswith("8 negative texels"), msg
    # Independent figure: power lost over the power of the positive texels,
    # each row weighted by the solid angle of its band (exact band integral).
    h = img.shape[0]
    edges = np.cos(np.pi * np.arange(h + 1) / h)
    band = edges[:-1] - edges[1:]
    lost = 3.0 * 4 * band[20:22].sum()
    total = 0.5 * (64 * band.sum() - 4 * band[20:22].sum())
    share = 100.0 * lost / total
    quoted = float(msg.split("changes ")[1].split("%")[0])
    # sin(theta) at the band centre differs from the band integral by < 0.1%.
    assert quoted == pytest.approx(share, rel=2e-3), (msg, share)


def test_noise_below_the_threshold_is_silent_and_just_above_is_not():
    mean = 0.5                               # the map's luminance, constant
    quiet = _map_with_block(-0.9 * NEGATIVE_NOISE_SHARE * mean)
    loud = _map_with_block(-1.1 * NEGATIVE_NOISE_SHARE * mean)
    assert clamp_negative_texels(quiet)[1] is None
    assert clamp_negative_texels(loud)[1] is not None
    env = Environment(EnvironmentData(image=loud))
    assert any("negative texels" in w for w in env.warnings), env.warnings
    assert Environment(EnvironmentData(image=quiet)).image.min() == 0.0
