"""Image textures on surfaces: texels and the per-hit lookup (no bpy).

Conventions (Blender / Cycles):
- ``texels`` is (h, w, 4) float32 RGBA with row 0 the *bottom* row, the row
  order of ``image.pixels``; UV (0, 0) is the bottom-left corner of the
  image and v grows upwards.
- Texel (i, j) covers [i/w, (i+1)/w] x [j/h, (j+1)/h]: its centre is at
  ((i + 0.5)/w, (j + 0.5)/h).  Closest takes the texel containing the point;
  Linear blends the four nearest texel centres (x = u w - 0.5).
- Extension: REPEAT wraps texel indices (so Linear blends across the seam),
  EXTEND clamps them to the border, CLIP reads texels outside the image as
  transparent black: Closest is black outside [0, 1]^2, Linear fades the
  border texels to black over the half texel on either side of the border
  (as Cycles' CPU kernel does: it does not cut at [0, 1] itself).
- Colour is interpolated premultiplied by alpha, the Color output Cycles
  gives when the node's Alpha output is not used (opaque images: plain RGB);
  a Clip lookup outside the image is colour 0, so the BSDF colour is black.
- ``srgb_encoded``: the texels are the 8-bit sRGB-encoded values (/255);
  Cycles interpolates those and decodes to linear afterwards, and so do we.
  Float images are stored linear; Non-Color data is used as stored.
- ``mapping``: 3x4 affine matrix of a Mapping node applied to (u, v, 0, 1);
  the lookup uses the first two components of the result.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

INTERPOLATIONS = ("Closest", "Linear")
EXTENSIONS = ("REPEAT", "EXTEND", "CLIP")


@dataclass
class TextureData:
    texels: np.ndarray                      # (h, w, 4) float32, row 0 at the bottom
    interpolation: str = "Linear"
    extension: str = "REPEAT"
    srgb_encoded: bool = False
    mapping: np.ndarray = field(default_factory=lambda: np.eye(3, 4))
    name: str = ""

    @property
    def nbytes(self) -> int:
        return int(self.texels.nbytes)


def srgb_to_linear(c):
    return np.where(c <= 0.04045, c / 12.92, ((np.maximum(c, 0.0) + 0.055) / 1.055) ** 2.4)


class Texture:
    """Vectorized lookups in one ``TextureData``."""

    def __init__(self, data: TextureData):
        t = np.asarray(data.texels, np.float32)
        if t.ndim != 3 or t.shape[0] < 1 or t.shape[1] < 1:
            raise ValueError("texture texels must be (h, w, channels)")
        if t.shape[2] == 3:
            t = np.concatenate([t, np.ones(t.shape[:2] + (1,), np.float32)], axis=2)
        t = np.nan_to_num(t, nan=0.0, posinf=0.0, neginf=0.0)
        # premultiplied colour, then alpha
        self.premul = np.concatenate([t[..., :3] * t[..., 3:4], t[..., 3:4]], axis=2)
        self.h, self.w = t.shape[:2]
        self.interpolation = data.interpolation if data.interpolation in INTERPOLATIONS else "Linear"
        self.extension = data.extension if data.extension in EXTENSIONS else "REPEAT"
        self.srgb_encoded = bool(data.srgb_encoded)
        self.mapping = np.asarray(data.mapping, np.float64).reshape(3, 4)
        # Test hooks for deliberately wrong lookups (tests only).
        self.flip_v = False          # rows read top-down
        self.texel_offset = 0.0      # texel centres moved by this many texels
        self.decode_srgb = True      # decode srgb_encoded texels

    def _index(self, i, n):
        """Wrapped / clamped integer texel indices and an inside mask."""
        if self.extension == "REPEAT":
            return np.mod(i, n), np.ones(i.shape, bool)
        inside = (i >= 0) & (i < n)
        return np.clip(i, 0, n - 1), (inside if self.extension == "CLIP" else np.ones(i.shape, bool))

    def _fetch(self, ix, iy):
        ix, okx = self._index(ix, self.w)
        iy, oky = self._index(iy, self.h)
        if self.flip_v:
            iy = self.h - 1 - iy
        v = self.premul[iy, ix].astype(np.float64)
        return np.where((okx & oky)[:, None], v, 0.0)

    def lookup(self, uv: np.ndarray) -> np.ndarray:
        """(n, 2) UVs -> (n, 3) linear colour (premultiplied, see module doc)."""
        uv = np.asarray(uv, np.float64)
        M = self.mapping
        u = M[0, 0] * uv[:, 0] + M[0, 1] * uv[:, 1] + M[0, 3]
        v = M[1, 0] * uv[:, 0] + M[1, 1] * uv[:, 1] + M[1, 3]
        good = np.isfinite(u) & np.isfinite(v)
        u, v = np.where(good, u, 0.0), np.where(good, v, 0.0)
        x = u * self.w + self.texel_offset
        y = v * self.h + self.texel_offset
        if self.interpolation == "Closest":
            c = self._fetch(np.floor(x).astype(np.int64), np.floor(y).astype(np.int64))
        else:
            x, y = x - 0.5, y - 0.5
            x0, y0 = np.floor(x), np.floor(y)
            fx, fy = (x - x0)[:, None], (y - y0)[:, None]
            ix, iy = x0.astype(np.int64), y0.astype(np.int64)
            c = ((1 - fy) * ((1 - fx) * self._fetch(ix, iy) + fx * self._fetch(ix + 1, iy))
                 + fy * ((1 - fx) * self._fetch(ix, iy + 1) + fx * self._fetch(ix + 1, iy + 1)))
        rgb = c[:, :3]
        if self.srgb_encoded and self.decode_srgb:
            rgb = srgb_to_linear(rgb)
        return np.where(good[:, None], rgb, 0.0)


def surface_color(ctx, mid, uv):
    """Per-hit BSDF colour: the material's constant, or its texture at ``uv``."""
    color = ctx.mat_color[mid]
    if not ctx.textures:
        return color
    tid = ctx.mat_texture[mid]
    textured = np.nonzero(tid >= 0)[0]
    if not len(textured):
        return color
    color = color.copy()
    for k in np.unique(tid[textured]):
        sel = textured[tid[textured] == k]
        color[sel] = np.clip(ctx.textures[k].lookup(uv[sel]), 0.0, 1.0)
    return color


def surface_color3(ctx, mid, uv_of):
    """``surface_color`` as (3, n) float32 lanes; ``uv_of(rows)`` gives the
    (2, k) UVs of the textured rows only (nothing is interpolated otherwise)."""
    table = getattr(ctx, "_color_rows32", None)
    if table is None or table.shape[1] != len(ctx.mat_color):
        table = np.ascontiguousarray(ctx.mat_color.T, np.float32)
        ctx._color_rows32 = table
    color = table.take(mid, axis=1)
    if not ctx.textures:
        return color
    tid = ctx.mat_texture.take(mid)
    textured = np.nonzero(tid >= 0)[0]
    if not len(textured):
        return color
    uv = uv_of(textured).T
    tt = tid[textured]
    for k in np.unique(tt):
        m = np.nonzero(tt == k)[0]
        color[:, textured[m]] = np.clip(ctx.textures[k].lookup(uv[m]), 0.0, 1.0).T
    return color
