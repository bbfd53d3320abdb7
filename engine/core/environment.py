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

import collections
import hashlib
import threading

import numpy as np

from .distribution import Distribution2D
from .scene_data import EnvironmentData
from .smallmat import dot_rows, rotate_rows, times_matrix

LUMA = np.array([0.2126, 0.7152, 0.0722])       # Rec.709, Blender's default
INV_4PI = 1.0 / (4.0 * np.pi)
CONSTANT_TABLE = (64, 128)                      # lat-long grid for a constant world
# Negative texels of magnitude below this share of the map's mean luminance are
# compression noise (Blender's bundled HDRIs carry values down to -1.4% of it,
# night.exr the worst): clamped to 0 without a word.  Larger ones are radiance
# the renderer cannot represent, and the user is told how much is lost.
NEGATIVE_NOISE_SHARE = 0.05
RADIANCE32_MAX = 1e30        # radiance lanes beyond this are float64 (float32 tops out at 3.4e38)


def luminance(rgb: np.ndarray) -> np.ndarray:
    return dot_rows(rgb, LUMA)                      # (no BLAS: smallmat.py)


def dir_to_ut(d: np.ndarray):
    u = np.mod(0.5 - np.arctan2(d[:, 1], d[:, 0]) / (2.0 * np.pi), 1.0)
    t = np.arccos(np.clip(d[:, 2], -1.0, 1.0)) / np.pi
    return u, t


F32 = np.float32
_TWO_PI_32 = F32(2.0 * np.pi)
_INV_2PI_32 = F32(1.0 / (2.0 * np.pi))
_INV_PI_32 = F32(1.0 / np.pi)
_PI_32 = F32(np.pi)
_INV_2PI2_32 = F32(1.0 / (2.0 * np.pi ** 2))


def dir_to_ut3(d: np.ndarray):
    """``dir_to_ut`` for (3, n) float32 lanes (lookup-space directions)."""
    u = np.arctan2(d[1], d[0])
    u *= -_INV_2PI_32
    u += F32(0.5)
    u -= np.floor(u)          # mod 1 (u in (-0.5, 1] before it)
    t = np.arccos(np.clip(d[2], F32(-1.0), F32(1.0)))
    t *= _INV_PI_32
    return u, t


def ut_to_dir3(u: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``ut_to_dir`` as (3, n) float32 lanes."""
    phi = (F32(0.5) - np.asarray(u, F32)) * _TWO_PI_32
    theta = np.asarray(t, F32) * _PI_32
    s = np.sin(theta)
    out = np.empty((3, len(phi)), F32)
    np.multiply(s, np.cos(phi), out=out[0])
    np.multiply(s, np.sin(phi), out=out[1])
    np.cos(theta, out=out[2])
    return out


def ut_to_dir(u: np.ndarray, t: np.ndarray) -> np.ndarray:
    phi = 2.0 * np.pi * (0.5 - u)
    theta = np.pi * t
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def grid_areas(area, h, w, M, band_texels=1 << 13) -> np.ndarray:
    """(h, w) ``area(d)`` at the centres of an h x w lat-long grid, ``d`` the
    world direction of each (``ut_to_dir`` times the mapping ``M``), a band
    of rows at a time (bounded memory).  The angles are separable: phi per
    column and theta per row, so the sines and cosines are taken once per
    column and per row (the same products as ``ut_to_dir``'s).  The
    directions are built and rotated as (3, n) rows (``rotate_rows`` by
    ``M.T``: the products and sums of ``d @ M``) and handed to ``area`` as
    their (n, 3) view, whose columns are contiguous.  Bands of 8k texels:
    temporaries of 200 kB that the allocator reuses, where bands of 256k
    texels had fresh pages to fault in, band after band (a fresh worker's
    PRODUCT table: ``bench/bench_parent.py``'s tables part)."""
    out = np.empty((h, w))
    phi = 2.0 * np.pi * (0.5 - (np.arange(w) + 0.5) / w)
    cos_p, sin_p = np.cos(phi), np.sin(phi)
    MT = np.ascontiguousarray(np.asarray(M, np.float64).T)
    rows = max(1, band_texels // w)
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        theta = np.pi * ((np.arange(r0, r1) + 0.5) / h)
        s = np.sin(theta)[:, None]
        d = np.empty((3, r1 - r0, w))
        np.multiply(s, cos_p, out=d[0])
        np.multiply(s, sin_p, out=d[1])
        d[2] = np.cos(theta)[:, None]
        out[r0:r1] = area(rotate_rows(MT, d.reshape(3, -1)).T).reshape(r1 - r0, w)
    return out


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


# The texel arrays derived from a map (clamped texels, the scaled float64
# and lane tables, the luminance table) are kept for the last TEXEL_CACHE maps
# and shared by every Environment of the same map, world strength and
# interpolation: building them costs 0.2-0.6 s of CPU for the default scene's
# 512x1024 map in a fresh process (0.06 s with warm pages), and a
# persistent worker builds a context for every render (each viewport restart,
# each F12), each worker its own.  Keyed by a hash of the texels; the shared
# arrays are read-only.
TEXEL_CACHE = 1
# direction samplers kept per cached map (bench_world.py): a render uses two
# (the context's LUMINANCE, the light tracer's PRODUCT), and a 4k map's
# sampler holds about 170 MB, so only the last render's are kept
SAMPLER_CACHE = 2
_TEXELS: "collections.OrderedDict[tuple, _Texels]" = collections.OrderedDict()
_TEXELS_LOCK = threading.Lock()


def _lanes_dtype(img_max, scale):
    """Radiance lanes are float32 unless the world is beyond its range
    (float64 then, so such a world still renders finite values)."""
    big = float((img_max * np.abs(scale)).max()) > RADIANCE32_MAX
    return np.dtype(np.float64 if big else np.float32)


class _Texels:
    """A map's derived arrays for one world scale (``Environment``; the
    interpolation enters only the luminance table, built by the
    Environment, and the cache's key)."""

    def __init__(self, image, scale):
        self.warnings = []
        img = np.asarray(image, np.float32)[:, :, :3]
        bad = ~np.isfinite(img)
        if bad.any():
            self.warnings.append(f"Environment image has {int(bad.any(axis=2).sum())} "
                                 "NaN/Inf texels; they are treated as black.")
            img = np.where(bad, 0.0, img)
        img, msg = clamp_negative_texels(img)
        if msg:
            self.warnings.append(f"Environment image has {msg}.")
        self.image = np.ascontiguousarray(img, np.float32)
        self.scale = np.asarray(scale, np.float64)
        self._flat = self._luminance = None      # built on first use (``flat``, ``luminance``)
        self._lock = threading.Lock()
        # (texels are >= 0 and finite here)
        # (a max down the rows of (h, 3 w), then of (w, 3): a reduction over
        # the outer axis of (h w, 3) runs 3 elements at a time, 25x slower)
        h, wd = self.image.shape[:2]
        self.img_max = (self.image.reshape(h, 3 * wd).max(axis=0).reshape(wd, 3).max(axis=0)
                        .astype(np.float64))
        self.lanes_dtype = dt = _lanes_dtype(self.img_max, scale)
        # the texels for the lane kernels (eval_ut3): row i holds texel i and
        # its right neighbour (u wraps), so a bilinear lookup is two row
        # gathers.  Filled as whole texels (one void item of 3 channels), not
        # channel by channel: 2.4x faster (a fresh worker's setup, every render)
        scaled = np.multiply(self.image, scale.astype(dt))
        pairs = np.empty((h, wd, 6), dt)
        texel = np.dtype((np.void, 3 * dt.itemsize))
        pv = pairs.view(texel).reshape(h, wd, 2)
        sv = scaled.view(texel).reshape(h, wd)
        pv[:, :, 0] = sv
        pv[:, :-1, 1] = sv[:, 1:]
        pv[:, -1, 1] = sv[:, 0]
        del scaled
        self.pairs = pairs.reshape(h * wd, 6)
        self.table = None                # Environment.luminance_table, built on first use
        # the last SAMPLER_CACHE direction samplers of this map (LUMINANCE by
        # the mapping's rotation, PRODUCT by rotation and plane region; built
        # on first use: a 4k map's cost 0.2-0.6 s of every render's setup)
        self.samplers = collections.OrderedDict()
        # other values of the texels alone (lights.world_integral, the block
        # luminance of lights.world_region_power), by name
        self.derived = {}
        for a in (self.image, self.img_max, self.pairs):
            a.flags.writeable = False

    @property
    def flat(self):
        """(h w, 3) float64 pre-scaled texels for the (n, 3) ``eval``, built on
        first use: the lane kernels read ``pairs``, so a PATH or LIGHT worker
        never builds these 8 bytes a channel (a 1k map: 12.6 MB, about 10 ms
        of every fresh worker's setup)."""
        if self._flat is None:
            with self._lock:
                if self._flat is None:
                    f = self.image.reshape(-1, 3).astype(np.float64) * self.scale
                    f.flags.writeable = False
                    self._flat = f
        return self._flat

    def luminance(self):
        """(h, w) float64 luminance of the scaled texels, computed once (the
        sampling table, ``lights.world_integral`` and ``world_region_power``
        read it).  Channel by channel from the float32 texels: the same
        products and sums as ``luminance(flat)``, bit for bit, without
        ``flat``."""
        if self._luminance is None:
            with self._lock:
                if self._luminance is None:
                    h, wd = self.image.shape[:2]
                    c = self.image.reshape(-1, 3)
                    y = c[:, 0].astype(np.float64)
                    y *= self.scale[0]
                    y *= LUMA[0]
                    for k in (1, 2):
                        t = c[:, k].astype(np.float64)
                        t *= self.scale[k]
                        t *= LUMA[k]
                        y += t
                    y = y.reshape(h, wd)
                    y.flags.writeable = False
                    self._luminance = y
        return self._luminance


def _neighbourhood_max(Y):
    """The 3x3 neighbourhood maximum of the (h, w) table ``Y`` (u wraps, t
    clamps), on slices in place: the left and right neighbours, then the
    rows above and below."""
    H = np.empty_like(Y)
    np.maximum(Y[:, :-1], Y[:, 1:], out=H[:, :-1])
    np.maximum(Y[:, -1], Y[:, 0], out=H[:, -1])
    np.maximum(H[:, 1:], Y[:, :-1], out=H[:, 1:])
    np.maximum(H[:, 0], Y[:, -1], out=H[:, 0])
    M = H.copy()
    np.maximum(M[1:], H[:-1], out=M[1:])
    np.maximum(M[:-1], H[1:], out=M[:-1])
    return M


def _texels(image, scale, closest) -> _Texels:
    """The cached ``_Texels`` of (image, scale, closest), built if new."""
    a = np.ascontiguousarray(image)
    h = hashlib.blake2b(a.view(np.uint8).reshape(-1), digest_size=16)
    key = (a.shape, a.dtype.str, h.digest(), np.asarray(scale, np.float64).tobytes(),
           bool(closest))
    with _TEXELS_LOCK:
        t = _TEXELS.get(key)
        if t is not None:
            _TEXELS.move_to_end(key)
            return t
    t = _Texels(a, scale)
    with _TEXELS_LOCK:
        _TEXELS[key] = t
        while len(_TEXELS) > TEXEL_CACHE:
            _TEXELS.popitem(last=False)
    return t


class Environment:
    lanes_ut = True                 # eval_ut3: radiance from a sampled (u, t)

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
        self._texels = None
        if data.image is not None:
            tx = self._texels = _texels(data.image, self.scale, self.closest)
            self.warnings += tx.warnings
            self.image, self._pairs = tx.image, tx.pairs
            self._img_max, self.lanes_dtype = tx.img_max, tx.lanes_dtype
        else:
            self._img_max = np.ones(3)
            self.lanes_dtype = _lanes_dtype(self._img_max, self.scale)
        self._scale32 = self.scale.astype(self.lanes_dtype)[:, None]
        self._M32 = self.M.astype(np.float32)
        self._identity = bool(np.array_equal(self.M, np.eye(3)))
        self._table = None
        self._samplers = {}
        if not (self.max_luminance() > 0):
            self.warnings.append("The environment is black: the image will be black.")

    @property
    def _flat(self):
        """The map's (h w, 3) float64 scaled texels (``_Texels.flat``, lazy)."""
        return self._texels.flat

    def texel_luminance(self) -> np.ndarray:
        """(h, w) float64 luminance of the scaled texels (``_Texels.luminance``)."""
        return self._texels.luminance()

    # -- radiance -----------------------------------------------------------
    def eval(self, w: np.ndarray) -> np.ndarray:
        """Radiance arriving from directions w (n, 3) -> (n, 3) float64."""
        if self.image is None:
            return np.broadcast_to(self.scale, w.shape).copy()
        d = times_matrix(w, self.M.T)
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

    # -- (3, n) float32 lanes (the camera loop) --------------------------------
    def lookup3(self, w: np.ndarray) -> np.ndarray:
        """World directions (3, n) -> lookup-space directions (the mapping)."""
        return w if self._identity else rotate_rows(self._M32, w)

    def eval3(self, w: np.ndarray) -> np.ndarray:
        """``eval`` for (3, n) float32 lanes -> (3, n) float32."""
        if self.image is None:
            return np.repeat(self._scale32, w.shape[1], axis=1)
        u, t = dir_to_ut3(self.lookup3(w))
        return self.eval_ut3(u, t)

    def eval_ut3(self, u: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Radiance (3, n) float32 at lookup coordinates (u, t) (as ``eval``)."""
        n = len(u)
        if self.image is None:
            return np.repeat(self._scale32, n, axis=1)
        h, wd = self.image.shape[:2]
        P = self._pairs
        if self.closest:
            c = np.minimum((u * wd).astype(np.int64), wd - 1)
            r = np.minimum((t * h).astype(np.int64), h - 1)
            return np.ascontiguousarray(P.take(r * wd + c, axis=0)[:, :3].T)
        x = u * F32(wd) - F32(0.5)
        y = t * F32(h) - F32(0.5)
        x0 = np.floor(x)
        y0 = np.floor(y)
        fx = x - x0
        fy = y - y0
        c0 = x0.astype(np.int64)           # u in [0, 1]: c0 in [-1, wd - 1]
        np.add(c0, wd, out=c0, where=c0 < 0)   # c0 mod wd (3x faster than %)
        yi = y0.astype(np.int64)
        r1 = yi + 1
        np.maximum(yi, 0, out=yi)          # t in [0, 1]: yi >= -1, yi + 1 <= h
        np.minimum(r1, h - 1, out=r1)
        yi *= wd
        yi += c0
        r1 *= wd
        r1 += c0
        A = P.take(yi, axis=0)             # (n, 6): texels (r0, c0), (r0, c0 + 1)
        B = P.take(r1, axis=0)             # (r1, c0), (r1, c0 + 1)
        gx = F32(1.0) - fx
        out = np.empty((3, n), P.dtype)
        for ch in range(3):
            a = out[ch]
            np.multiply(A[:, ch], gx, out=a)
            a += A[:, ch + 3] * fx
            c = B[:, ch] * gx
            c += B[:, ch + 3] * fx
            c -= a
            c *= fy
            a += c
        return out

    def max_luminance(self) -> float:
        base = float(luminance(self.scale))
        if self.image is None:
            return base
        return float(luminance(self._img_max * self.scale)) if base > 0 else 0.0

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
            elif self._texels.table is not None:          # built by an earlier render
                self._table = self._texels.table
            else:
                Y = self.texel_luminance()
                if not self.closest:
                    Y = _neighbourhood_max(Y)
                Y.flags.writeable = False
                self._table = self._texels.table = Y
        return self._table

    def _texel_areas(self, area):
        """area(w) at every texel centre (``grid_areas``)."""
        h, w = self.luminance_table().shape
        return grid_areas(area, h, w, self.M)

    def sampler(self, kind: str, area=None):
        """Direction sampler 'UNIFORM', 'LUMINANCE' or 'PRODUCT' (needs ``area(w)``)."""
        # (the bound method itself, not its id: a temporary's id is reused)
        key = kind if kind != "PRODUCT" else (kind, area)
        if key not in self._samplers:
            if kind == "UNIFORM":
                s = UniformSphere()
            elif kind == "LUMINANCE":
                s = self._shared_sampler((kind,), self.luminance_table)
            elif kind == "PRODUCT":
                if area is None:
                    raise ValueError("PRODUCT sampling needs the plane region's area(w)")
                s = self._shared_sampler(
                    _area_key(area), lambda: self.luminance_table() * self._texel_areas(area))
            else:
                raise ValueError(f"unknown direction sampling {kind!r}")
            self._samplers[key] = s
        return self._samplers[key]

    def _shared_sampler(self, key, weights):
        """A TableSampler of ``weights()``, kept with the cached texels under
        ``key`` and the rotation (the only inputs besides the texels); a
        ``key`` of None, or no texels, builds one for this Environment only."""
        if key is None or self._texels is None:
            return TableSampler(self, weights())
        full = key + (self.M.tobytes(),)
        cache = self._texels.samplers
        with _TEXELS_LOCK:
            s = cache.get(full)
            if s is not None:
                cache.move_to_end(full)
                return s
        s = TableSampler(self, weights())
        with _TEXELS_LOCK:
            cache[full] = s
            while len(cache) > SAMPLER_CACHE:
                cache.popitem(last=False)
        return s


def put_cols(dst: np.ndarray, idx: np.ndarray, src: np.ndarray) -> None:
    """dst[:, idx] = src for (m, n) lanes, one row at a time (a 1-d fancy
    assignment per row: about 3x faster than the 2-d one, the same values)."""
    for ch in range(dst.shape[0]):
        dst[ch][idx] = src[ch]


def add_cols(dst: np.ndarray, idx: np.ndarray, src: np.ndarray) -> None:
    """dst[:, idx] += src (idx distinct; src (m, k) or (m, 1)), one row at a
    time (about 3x faster than the 2-d fancy add, the same values)."""
    for ch in range(dst.shape[0]):
        r = dst[ch]
        r[idx] += src[ch]


def add_lanes(dst: np.ndarray, idx: np.ndarray, src: np.ndarray) -> None:
    """``add_cols`` where ``idx`` may repeat (unbuffered: every entry adds)."""
    for ch in range(dst.shape[0]):
        np.add.at(dst[ch], idx, src[ch])


def _same_lookup(env, sampler):
    """Does ``sampler`` (a ``TableSampler``) map directions to (u, t) as
    ``env`` does (the same rotation, so its ``pdf3`` of the same lanes reads
    the same (u, t, z))?"""
    return (type(sampler) is TableSampler and sampler._identity == env._identity
            and np.array_equal(sampler._M32, env._M32))


def eval_and_pdf3(env, sampler, w: np.ndarray, other=None):
    """(radiance (3, n), pdf (n,)) of the world at (3, n) float32 directions,
    one (u, t) computation for both when env is an ``Environment`` and
    sampler its ``TableSampler``.  ``other``: a second direction sampler,
    whose pdf is returned third, from the same (u, t) where it is a
    ``TableSampler`` of env's mapping (BIDIR's escaped camera rays: the
    pdfs of next event estimation and of the light paths' directions)."""
    if type(env) is not Environment or type(sampler) is not TableSampler:
        out = (lanes_env(env).eval3(w), lanes_sampler(sampler).pdf3(w))
        return out if other is None else out + (lanes_sampler(other).pdf3(w),)
    d = env.lookup3(w)
    u, t = dir_to_ut3(d)
    Le = env.eval_ut3(u, t)
    ut = (u, t, d[2])
    if other is None:
        return Le, sampler.pdf3(w, ut)
    return (Le, sampler.pdf3(w, ut),
            other.pdf3(w, ut) if _same_lookup(env, other) else lanes_sampler(other).pdf3(w))


class _Env3:
    """Lanes view of any object with ``Environment.eval``'s (n, 3) interface
    (a test's wrapper): its own ``eval``, converted."""
    lanes_ut = False

    def __init__(self, env):
        self.env = env

    lanes_dtype = np.dtype(np.float64)

    def eval3(self, w):
        return np.ascontiguousarray(self.env.eval(w.T.astype(np.float64)).T)


class _Sampler3:
    """Lanes view of any direction sampler with the ``sample(u)``/``pdf(w)``
    interface (a test's wrapper): its own methods, converted."""

    def __init__(self, s):
        self.s = s

    def sample3(self, u0, u1):
        w, pdf = self.s.sample(np.stack([u0, u1], axis=1).astype(np.float64))
        return np.ascontiguousarray(w.T, F32), pdf.astype(F32), None, None

    def pdf3(self, w, ut=None):
        return self.s.pdf(w.T.astype(np.float64)).astype(F32)


def lanes_env(env):
    """env itself if it is an ``Environment`` (``eval3``, ``eval_ut3``), else a
    converting view of its ``eval``."""
    return env if type(env) is Environment else _Env3(env)


def sampled_radiance3(env, w, uu, tt, rows=None):
    """Radiance (3, n) of the lanes world ``env`` (``lanes_env``) at the
    directions w (3, n) a lanes sampler drew, with the lookup coordinates
    (uu, tt) it returned: from (u, t) when it returned them and env reads
    them (only the core's own TableSampler returns them, only the core's own
    Environment has ``lanes_ut``), else by direction.  ``rows``: only those
    lanes of the draw."""
    if uu is not None and env.lanes_ut:
        if rows is not None:
            uu, tt = uu.take(rows), tt.take(rows)
        return env.eval_ut3(uu, tt)
    return env.eval3(w if rows is None else w.take(rows, axis=1))


def lanes_sampler(s):
    """s itself if it is one of this module's samplers, else a converting view."""
    return s if type(s) in (TableSampler, UniformSphere) else _Sampler3(s)


class UniformSphere:
    def sample(self, u: np.ndarray):
        w = sample_uniform_sphere(u[:, 0], u[:, 1])
        return w, np.full(len(w), INV_4PI)

    def pdf(self, w: np.ndarray) -> np.ndarray:
        return np.full(len(w), INV_4PI)

    def sample3(self, u0, u1):
        w, pdf = self.sample(np.stack([u0, u1], axis=1).astype(np.float64))
        return np.ascontiguousarray(w.T, F32), pdf.astype(F32), None, None

    def pdf3(self, w: np.ndarray, ut=None) -> np.ndarray:
        return np.full(w.shape[1], INV_4PI, F32)


def _area_key(area):
    """What a PRODUCT table's ``area(w)`` depends on, for the sampler cache:
    a plane region's bound ``area`` gives its class, the function itself and
    the region's ``signature()``; any other callable None (not shared)."""
    region, func = getattr(area, "__self__", None), getattr(area, "__func__", None)
    sig = getattr(region, "signature", None)
    if func is None or sig is None:
        return None
    return ("PRODUCT", type(region), func, sig())


class TableSampler:
    """Piecewise constant over the (u, t) texels of ``weights`` (row 0 = top)."""

    def __init__(self, env: Environment, weights: np.ndarray):
        h = weights.shape[0]
        sin_t = np.sin(np.pi * (np.arange(h) + 0.5) / h)
        self.M = env.M
        self._identity = env._identity
        self._M32 = env.M.astype(F32)
        self._MT32 = np.ascontiguousarray(env.M.T, F32)
        self.dist = Distribution2D(weights * sin_t[:, None])

    def sample(self, u: np.ndarray):
        # rows (t) by u[:, 0], the column by u[:, 1], the rest of each for the
        # point in the texel: a stratified pair stays stratified (sampler.py)
        uu, tt, p_uv, _, _ = self.dist.sample_2d(u[:, 0], u[:, 1])
        d = ut_to_dir(uu, tt)
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - d[:, 2] ** 2))
        pdf = np.where(sin_t > 0, p_uv / (2.0 * np.pi ** 2 * np.maximum(sin_t, 1e-300)), 0.0)
        return times_matrix(d, self.M), pdf

    # -- (3, n) float32 lanes ---------------------------------------------------
    def sample3(self, u0: np.ndarray, u1: np.ndarray):
        """``sample`` for float32 uniforms: (w (3, n) float32, pdf (n,) float32,
        and the lookup coordinates (u, t) of w, for ``Environment.eval_ut3``)."""
        uu, tt, p_uv, _, _ = self.dist.sample_2d(u0, u1)
        # sin(theta) from the distance to the nearer pole, taken in float64
        # (1 - z^2, or pi t near t = 1, lose float32 digits there)
        sin_t = np.sin(np.minimum(tt, 1.0 - tt).astype(F32) * _PI_32)
        uu = uu.astype(F32)
        tt = tt.astype(F32)
        d = ut_to_dir3(uu, tt)
        pdf = np.zeros(len(sin_t), F32)
        np.divide(p_uv.astype(F32) * _INV_2PI2_32, sin_t, out=pdf, where=sin_t > 0)
        return (d if self._identity else rotate_rows(self._MT32, d)), pdf, uu, tt

    def _solid_angle_pdf3(self, p_uv, z):
        sin_t = F32(1.0) - z              # (1 - z)(1 + z): exact near the poles
        sin_t *= F32(1.0) + z
        np.maximum(sin_t, F32(0.0), out=sin_t)
        np.sqrt(sin_t, out=sin_t)
        num = p_uv.astype(F32)
        num *= _INV_2PI2_32
        out = np.zeros(len(num), F32)
        np.divide(num, sin_t, out=out, where=sin_t > 0)
        return out

    def pdf3(self, w: np.ndarray, ut=None) -> np.ndarray:
        """``pdf`` of (3, n) float32 directions; ``ut``: their lookup
        coordinates and lookup-space z, if known (``dir_to_ut3``)."""
        if ut is None:
            d = w if self._identity else rotate_rows(self._M32, w)
            u, t = dir_to_ut3(d)
            z = d[2]
        else:
            u, t, z = ut
        return self._solid_angle_pdf3(self.dist.pdf32(u, t), z)

    def pdf(self, w: np.ndarray) -> np.ndarray:
        d = times_matrix(w, self.M.T)
        u, t = dir_to_ut(d)
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - d[:, 2] ** 2))
        p_uv = self.dist.pdf(u, t)
        return np.where(sin_t > 0, p_uv / (2.0 * np.pi ** 2 * np.maximum(sin_t, 1e-300)), 0.0)
