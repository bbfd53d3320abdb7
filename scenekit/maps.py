"""Equirectangular environment maps made with numpy (no bpy).

Every map is an ``(h, w, 3)`` float32 array, row 0 the TOP row, in the
mapping of DESIGN.md sec. 3: texel (u, t) looks in direction
``(sin th cos ph, sin th sin ph, cos th)`` with ``ph = 2 pi (0.5 - u)`` and
``th = pi t``.  Blender's ``image.pixels`` wants the bottom row first:
``primitives.image_from_pixels`` flips.

- ``sky_map``: the bench's sky gradient + disc sun; ``bench_map_path`` caches
  the bench's maps as EXR files (OpenEXR, imported only there);
- ``asymmetric_map``: the small asymmetric map of the Blender tests;
- ``check_map``: the map of the real-Blender test scene (``make test-blender``).
"""
from __future__ import annotations

import math
import os
import tempfile

import numpy as np


def texel_directions(w: int, h: int) -> np.ndarray:
    """(h, w, 3) unit directions of the texel centres (row 0 = top)."""
    u = (np.arange(w) + 0.5) / w
    t = (np.arange(h) + 0.5) / h
    U, T = np.meshgrid(u, t)
    phi = 2.0 * np.pi * (0.5 - U)          # u = 0.5 - atan2(y, x) / 2pi
    theta = np.pi * T                      # t = acos(z) / pi from the top row
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], -1)


def texel_u(w: int, h: int) -> np.ndarray:
    """(h, w) horizontal texture coordinate u of the texel centres."""
    return np.broadcast_to((np.arange(w) + 0.5) / w, (h, w))


# ---------------------------------------------------------------------------
# the bench's maps

def sky_map(w=512, h=256, sun_dir=(0.5, -0.4, 0.75), sun_radius_deg=1.5, sun_ratio=1e3,
            glow_deg=0.0, glow_ratio=0.0) -> np.ndarray:
    """A blue-ish sky gradient (luminance ~0.5 at the horizon to ~0.8 at the
    zenith), a darker ground (0.22) below the horizon, and a uniform disc sun
    of radiance ``sun_ratio`` x (1, 0.92, 0.8), i.e. about ``sun_ratio``
    times the sky; an optional broad glow (a soft, big "sun")."""
    d = texel_directions(w, h)
    z = d[..., 2]
    zc = np.clip(z, 0.0, 1.0)
    sky = np.stack([0.35 + 0.25 * zc, 0.5 + 0.3 * zc, 0.8 + 0.2 * zc], -1)
    ground = np.array([0.25, 0.22, 0.2])
    img = np.where((z >= 0)[..., None], sky, ground)
    sd = np.asarray(sun_dir, float)
    sd /= np.linalg.norm(sd)
    cosang = d @ sd
    if glow_ratio > 0:
        g = np.exp(-(np.degrees(np.arccos(np.clip(cosang, -1, 1))) / glow_deg) ** 2)
        img = img + glow_ratio * g[..., None] * np.array([1.0, 0.9, 0.75])
    if sun_ratio > 0:
        sun = cosang > math.cos(math.radians(sun_radius_deg))
        img[sun] = sun_ratio * np.array([1.0, 0.92, 0.8])
    return img.astype(np.float32)


BENCH_MAPS = {
    "sky_sun": lambda: sky_map(sun_ratio=1e3, sun_radius_deg=1.5),
    # sun radius 2 deg: smaller makes its glint on the ball a sub-pixel speck
    # whose aliasing noise (same for every method) would dominate the MSE
    "caustic": lambda: sky_map(w=1024, h=512, sun_dir=(0.25, 0.35, 0.9), sun_ratio=1500.0,
                               sun_radius_deg=2.0),
    "soft": lambda: sky_map(sun_ratio=0.0, glow_deg=12.0, glow_ratio=8.0,
                            sun_dir=(-0.4, -0.6, 0.7)),
    "hdr": lambda: sky_map(w=1024, h=512, sun_dir=(0.4, -0.5, 0.77), sun_ratio=1e5,
                           sun_radius_deg=0.6),
    # the sky_sun map without its sun: the sun is a Sun lamp (bench sky_sun_lamp)
    "sky": lambda: sky_map(sun_ratio=0.0),
    "window": lambda: sky_map(sun_dir=(0.0, -0.75, 0.66), sun_ratio=300.0, sun_radius_deg=1.5),
}
# Part of the cached file names: bump it whenever a map above changes, so no
# stale cache file stands in for the new map.
BENCH_MAP_VERSION = 3


def cache_dir() -> str:
    """Where the bench's maps are cached (``PLANELIGHT_BENCH_CACHE``, else the temp folder)."""
    d = os.environ.get("PLANELIGHT_BENCH_CACHE") or os.path.join(
        tempfile.gettempdir(), "planelight_bench_cache")
    os.makedirs(d, exist_ok=True)
    return d


def write_exr_once(name: str, img: np.ndarray) -> str:
    """``<cache_dir>/<name>.exr`` (float32 RGB, ZIP), written unless it exists
    (atomically, so parallel processes never read half a file)."""
    import OpenEXR
    path = os.path.join(cache_dir(), f"{name}.exr")
    if not os.path.exists(path):
        img = np.ascontiguousarray(img.astype(np.float32))
        hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        tmp = path + f".{os.getpid()}.tmp.exr"
        with OpenEXR.File(hdr, {"RGB": img}) as f:
            f.write(tmp)
        os.replace(tmp, path)
    return path


def bench_map_path(key: str) -> str:
    """The cached EXR file of bench map ``key`` (a key of ``BENCH_MAPS``)."""
    return write_exr_once(f"bench_{key}_v{BENCH_MAP_VERSION}", BENCH_MAPS[key]())


# ---------------------------------------------------------------------------
# the tests' maps

def asymmetric_map(w: int = 64, h: int = 32) -> np.ndarray:
    """An asymmetric, smooth-ish map: red grows left to right, green from the
    bottom row to the top row, blue is a bump around the +Y direction, so any
    flip or rotation shows."""
    d = texel_directions(w, h)
    u = texel_u(w, h)
    t = np.broadcast_to(((np.arange(h) + 0.5) / h)[:, None], (h, w))
    rgb = np.empty((h, w, 3), np.float32)
    rgb[..., 0] = 0.2 + 0.8 * u
    rgb[..., 1] = 0.2 + 0.8 * (1 - t)
    rgb[..., 2] = 0.1 + 1.5 * np.maximum(d[..., 1], 0) ** 4
    return rgb


def check_map(w: int = 128, h: int = 64) -> np.ndarray:
    """The real-Blender test's map: a sky gradient over a darker "ground"
    half, a warm "sun" blob of peak ~40 and a cool patch, so any flip,
    rotation or missing importance sampling changes the picture."""
    d = texel_directions(w, h)
    u = texel_u(w, h)
    sun = np.array([0.6, -0.5, 0.62])
    cool = np.array([-0.7, 0.6, 0.2])
    sun, cool = sun / np.linalg.norm(sun), cool / np.linalg.norm(cool)
    up = np.maximum(d[..., 2], 0.0)
    s = np.maximum(d @ sun, 0.0) ** 64 * 40.0
    c = np.maximum(d @ cool, 0.0) ** 8 * 2.0
    r = 0.25 + 0.35 * up + 0.1 * u
    g = 0.3 + 0.45 * up
    b = np.where(d[..., 2] > 0, 0.45 + 0.6 * up, 0.12 + 0.05 * u)
    return np.stack([r + s, g + 0.8 * s, b + 0.5 * s + c], -1).astype(np.float32)


def tile_texture(w: int = 64, h: int = 64, tiles: int = 8) -> np.ndarray:
    """(h, w, 3) display-encoded values in [0, 1], row 0 the top: a checker of
    warm and cool tiles with a thin dark grout, for 8-bit sRGB image textures."""
    y, x = np.mgrid[0:h, 0:w]
    tx, ty = (x * tiles) // w, (y * tiles) // h
    warm = np.array([0.80, 0.55, 0.35])
    cool = np.array([0.45, 0.55, 0.65])
    rgb = np.where(((tx + ty) % 2 == 0)[..., None], warm, cool)
    shade = 0.85 + 0.15 * np.sin(0.7 * tx + 1.3 * ty)[..., None]
    fx, fy = (x * tiles) % w, (y * tiles) % h
    grout = (fx < tiles) | (fy < tiles)
    rgb = np.where(grout[..., None], 0.15, rgb * shade)
    return np.clip(rgb, 0, 1).astype(np.float32)
