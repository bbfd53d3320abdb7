"""The environment: equirectangular radiance and direction samplers.

Blender's equirectangular mapping (DESIGN.md sec. 3): for a lookup direction
d = (x, y, z), u = 0.5 - atan2(y, x) / (2 pi) (mod 1) and t = acos(z) / pi,
with t counted from the top row.  The lookup direction is ``mapping @ w``.

Direction samplers share one interface, ``sample(u) -> (w, pdf)`` and
``pdf(w)``, with pdfs per unit solid angle; they use the first two columns
of ``u`` (n, >= 2), a pair that a stratified sampler keeps stratified.  A piecewise-constant table over
(u, t) has the solid-angle density p(w) = p_uv / (2 pi^2 sin theta).
"""
from __future__ import annotations

import numpy as np

from .distribution import Distribution2D
from .scene_data import EnvironmentData

LUMA = np.array([0.2126, 0.7152, 0.0722])       # Rec.709, Blender's default
INV_4PI = 1.0 / (4.0 * np.pi)
CONSTANT_TABLE = (64, 128)                      # lat-long grid for a constant world
# Negative texels of magnitude below this share of the map's mean luminance are
# compression noise (Blender's bundled HDRIs carry values down to -1.4% of it,
# night.exr the worst): clamped to 0 without a word.  Larger ones are radiance
# the renderer cannot represent, and the user is told how much is lost.
NEGATIVE_NOISE_SHARE = 0.05


def luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb @ LUMA


def dir_to_ut(d: np.ndarray):
    u = np.mod(0.5 - np.arctan2(d[:, 1], d[:, 0]) / (2.0 * np.pi), 1.0)
    t = np.arccos(np.clip(d[:, 2], -1.0, 1.0)) / np.pi
    return u, t


def ut_to_dir(u: np.ndarray, t: np.ndarray) -> np.ndarray:
    phi = 2.0 * np.pi * (0.5 - u)
    theta = np.pi * t
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def sample_uniform_sphere(u1, u2):
    z = 1.0 - 2.0 * u1
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * np.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def clamp_negative_texels(rgb: np.ndarray, noise_share: float = NEGATIVE_NOISE_SHARE):
    """(rgb clamped to >= 0, warning text or None) for an (h, w, 3) lat-long map.

    Values above ``-noise_share`` x the map's mean luminance are
    noise and are clamped silently.  Below that, the warning gives the texel
    count and the share of the map's radiant power (luminance over solid
    angle, sin(theta)-weighted rows) that the clamp removes.
    """
    rgb = np.asarray(rgb)
    neg = rgb < 0
    if not neg.any():
        return rgb, None
    h = rgb.shape[0]
    sin_t = np.sin(np.pi * (np.arange(h) + 0.5) / h)[:, None]
    pos_lum = luminance(np.maximum(rgb, 0.0).astype(np.float64))
    mean = float((pos_lum * sin_t).sum() / max(float(sin_t.sum()) * rgb.shape[1], 1e-300))
    worst = rgb.min(axis=2)
    real = worst < -noise_share * mean
    msg = None
    if real.any():
        neg_lum = luminance(np.minimum(rgb, 0.0).astype(np.float64))
        lost = float(-(neg_lum * sin_t)[real].sum())
        total = float((pos_lum * sin_t).sum())
        share = f"{100.0 * lost / total:.3g}% of the map's power" if total > 0 else "all of its power"
        msg = (f"{int(real.sum())} negative texels (down to {float(worst.min()):.3g}, "
               f"mean luminance {mean:.3g}) are clamped to 0, which changes {share}")
    return np.maximum(rgb, 0.0), msg


class Environment:
    def __init__(self, data: EnvironmentData):
        self.warnings = []
        self.scale = np.asarray(data.color, np.float64).reshape(3) * float(data.strength)
        if not np.isfinite(self.scale).all():
            self.warnings.append("World color/strength is not finite; using black.")
            self.scale = np.zeros(3)
        if (self.scale < 0).any():
            self.warnings.append("World color/strength is negative; clamped to 0.")
            self.scale = np.maximum(self.scale, 0.0)
        M = np.asarray(data.mapping, np.float64)
        # Keep only the rotation part of the mapping (lookups need a unit vector).
        U, _, Vt = np.linalg.svd(M)
        self.M = U @ Vt
        self.closest = str(data.interpolation).lower() == "closest"
        self.image = None
        if data.image is not None:
            img = np.asarray(data.image, np.float32)[:, :, :3]
            bad = ~np.isfinite(img)
            if bad.any():
                self.warnings.append(f"Environment image has {int(bad.any(axis=2).sum())} "
                                     "NaN/Inf texels; they are treated as black.")
                img = np.where(bad, 0.0, img)
            img, msg = clamp_negative_texels(img)
            if msg:
                self.warnings.append(f"Environment image has {msg}.")
            self.image = np.ascontiguousarray(img, np.float32)
            # Pre-scaled float64 texels, flat, for fast gathers in eval().
            self._flat = (self.image.reshape(-1, 3).astype(np.float64) * self.scale)
        self._table = None
        self._samplers = {}
        if not (self.max_luminance() > 0):
            self.warnings.append("The environment is black: the image will be black.")

    # -- radiance -----------------------------------------------------------
    def eval(self, w: np.ndarray) -> np.ndarray:
        """Radiance arriving from directions w (n, 3) -> (n, 3) float64."""
        if self.image is None:
            return np.broadcast_to(self.scale, w.shape).copy()
        d = w @ self.M.T
        u, t = dir_to_ut(d)
        h, wd = self.image.shape[:2]
        if self.closest:
            c = np.minimum((u * wd).astype(np.int64), wd - 1)
            r = np.minimum((t * h).astype(np.int64), h - 1)
            return self._flat.take(r * wd + c, axis=0)
        x = u * wd - 0.5
        y = t * h - 0.5
        x0 = np.floor(x)
        y0 = np.floor(y)
        fx = (x - x0)[:, None]
        fy = (y - y0)[:, None]
        x0 = x0.astype(np.int64)
        y0 = y0.astype(np.int64)
        c0 = np.mod(x0, wd)
        c1 = np.where(c0 + 1 == wd, 0, c0 + 1)
        r0 = np.clip(y0, 0, h - 1) * wd
        r1 = np.clip(y0 + 1, 0, h - 1) * wd
        im = self._flat
        top = im.take(r0 + c0, axis=0) * (1 - fx) + im.take(r0 + c1, axis=0) * fx
        bot = im.take(r1 + c0, axis=0) * (1 - fx) + im.take(r1 + c1, axis=0) * fx
        return top + (bot - top) * fy

    def max_luminance(self) -> float:
        base = float(luminance(self.scale))
        if self.image is None:
            return base
        return float(luminance(self.image.reshape(-1, 3).max(axis=0).astype(np.float64) * self.scale)) if base > 0 else 0.0

    # -- sampling tables ----------------------------------------------------
    def luminance_table(self) -> np.ndarray:
        """(h, w) luminance whose support covers that of ``eval`` over each texel.

        With bilinear lookup a texel's footprint mixes its neighbours, so the
        table holds the 3x3 neighbourhood maximum (u wraps, t clamps).
        (The texel mean of the interpolant has the same support and wastes
        fewer samples on a sun's dark neighbours: measured in issue 9, it
        lowers LIGHT's variance by ~40 % but raises PATH + SOBOL's 2.6x on
        bench sky_sun, through the larger L / p inside those texels.)
        """
        if self._table is None:
            if self.image is None:
                self._table = np.full(CONSTANT_TABLE, float(luminance(self.scale)))
            else:
                Y = luminance(self._flat).reshape(self.image.shape[:2])
                if not self.closest:
                    Y = np.maximum.reduce([np.roll(Y, s, axis=1) for s in (-1, 0, 1)])
                    up = np.vstack([Y[:1], Y[:-1]])
                    dn = np.vstack([Y[1:], Y[-1:]])
                    Y = np.maximum(np.maximum(up, dn), Y)
                self._table = Y
        return self._table

    def _texel_areas(self, area, band_texels=1 << 18):
        """area(w) at every texel centre, a band of rows at a time (bounded memory)."""
        h, w = self.luminance_table().shape
        out = np.empty((h, w))
        u = (np.arange(w) + 0.5) / w
        rows = max(1, band_texels // w)
        for r0 in range(0, h, rows):
            r1 = min(h, r0 + rows)
            t = (np.arange(r0, r1) + 0.5) / h
            uu, tt = np.meshgrid(u, t)
            d = ut_to_dir(uu.ravel(), tt.ravel()) @ self.M
            out[r0:r1] = area(d).reshape(r1 - r0, w)
        return out

    def sampler(self, kind: str, area=None):
        """Direction sampler 'UNIFORM', 'LUMINANCE' or 'PRODUCT' (needs ``area(w)``)."""
        key = kind if kind != "PRODUCT" else (kind, id(area))
        if key not in self._samplers:
            if kind == "UNIFORM":
                s = UniformSphere()
            elif kind == "LUMINANCE":
                s = TableSampler(self, self.luminance_table())
            elif kind == "PRODUCT":
                if area is None:
                    raise ValueError("PRODUCT sampling needs the plane region's area(w)")
                s = TableSampler(self, self.luminance_table() * self._texel_areas(area))
            else:
                raise ValueError(f"unknown direction sampling {kind!r}")
            self._samplers[key] = s
        return self._samplers[key]


class UniformSphere:
    def sample(self, u: np.ndarray):
        w = sample_uniform_sphere(u[:, 0], u[:, 1])
        return w, np.full(len(w), INV_4PI)

    def pdf(self, w: np.ndarray) -> np.ndarray:
        return np.full(len(w), INV_4PI)


class TableSampler:
    """Piecewise constant over the (u, t) texels of ``weights`` (row 0 = top)."""

    def __init__(self, env: Environment, weights: np.ndarray):
        h = weights.shape[0]
        sin_t = np.sin(np.pi * (np.arange(h) + 0.5) / h)
        self.M = env.M
        self.dist = Distribution2D(weights * sin_t[:, None])

    def sample(self, u: np.ndarray):
        # rows (t) by u[:, 0], the column by u[:, 1], the rest of each for the
        # point in the texel: a stratified pair stays stratified (sampler.py)
        uu, tt, p_uv, _, _ = self.dist.sample_2d(u[:, 0], u[:, 1])
        d = ut_to_dir(uu, tt)
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - d[:, 2] ** 2))
        pdf = np.where(sin_t > 0, p_uv / (2.0 * np.pi ** 2 * np.maximum(sin_t, 1e-300)), 0.0)
        return d @ self.M, pdf

    def pdf(self, w: np.ndarray) -> np.ndarray:
        d = w @ self.M.T
        u, t = dir_to_ut(d)
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - d[:, 2] ** 2))
        p_uv = self.dist.pdf(u, t)
        return np.where(sin_t > 0, p_uv / (2.0 * np.pi ** 2 * np.maximum(sin_t, 1e-300)), 0.0)
