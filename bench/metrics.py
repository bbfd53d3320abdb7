"""Error and stability metrics for the speed-against-accuracy chart (no bpy).

Images are (H, W, 3) float arrays, an estimate ``a`` against a reference
``r`` of the same shape.  Definitions (the numbers in results.json mean
exactly this):

- ``rmse(a, r)``: sqrt of the mean over pixels and channels of (a - r)^2.
- ``rel_mse(a, r)``: mean over pixels and channels of
  (a - r)^2 / (r^2 + REL_EPS), REL_EPS = 1e-2.  The epsilon keeps black
  reference pixels from dominating; above a radiance of about 0.1 it is a
  plain relative squared error, so bright and dark scenes weigh alike.
- ``nonfinite_count(a)``: number of pixels with any NaN or +-Inf channel.
- ``firefly_share(a, r)``: share of pixels whose luminance exceeds
  FIREFLY_FACTOR (10) times the reference luminance, where the reference
  luminance is floored at FIREFLY_FLOOR (5%) of the reference's mean
  luminance (so a noisy pixel over a black reference pixel only counts when
  it is visibly bright).
- ``loglog_slope(times, mses, floor)``: least-squares slope (and intercept,
  r^2) of log(MSE - floor) against log(time); ``floor`` is the part of the
  MSE that no render can remove (the reference's own noise variance), kept
  from making a converging method look like a plateau.  An unbiased,
  well-behaved Monte Carlo method has slope about -1.
- ``verdict(...)``: 'NaN/Inf' if any run had non-finite pixels; else
  'plateau (bias?)' if slope > -0.3; else 'fireflies' if the firefly share
  at the largest budget is above FIREFLY_LIMIT (0.1% of the pixels) or the
  MSE jumps up (more than JUMP_FACTOR x) from one budget to the next; else
  'plateau (bias?)' if, with 4 or more budgets, the slope over the longer
  half of the ladder (n//2 + 1 runs) is > -0.2 (the error stopped falling
  at the end, with no outliers to blame); else 'stable' if
  -1.4 <= slope <= -0.6; else 'slow (slope > -0.6)' or
  'unsettled (slope < -1.4)' (a steep fall: an estimator whose early
  samples miss the light, e.g. UNIFORM directions against a small sun).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

REL_EPS = 1e-2
FIREFLY_FACTOR = 10.0
FIREFLY_FLOOR = 0.05
FIREFLY_LIMIT = 1e-3
JUMP_FACTOR = 1.5
STABLE_SLOPE = (-1.4, -0.6)
PLATEAU_SLOPE = -0.3
TAIL_PLATEAU_SLOPE = -0.2
LUMA = np.array([0.2126, 0.7152, 0.0722])


def _pair(a, r):
    a = np.asarray(a, np.float64)
    r = np.asarray(r, np.float64)
    if a.shape != r.shape:
        raise ValueError(f"image shapes differ: {a.shape} vs {r.shape}")
    return a, r


def _finite(a):
    return np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)


def mse(a, r) -> float:
    """Mean squared error; non-finite pixels of ``a`` count as 0 (they are
    reported separately by ``nonfinite_count``)."""
    a, r = _pair(a, r)
    return float(np.mean((_finite(a) - r) ** 2))


def rmse(a, r) -> float:
    return math.sqrt(mse(a, r))


def rel_mse(a, r, eps: float = REL_EPS) -> float:
    a, r = _pair(a, r)
    return float(np.mean((_finite(a) - r) ** 2 / (r * r + eps)))


def nonfinite_count(a) -> int:
    a = np.asarray(a)
    bad = ~np.isfinite(a)
    return int(bad.any(axis=-1).sum()) if a.ndim == 3 else int(bad.sum())


def luminance(img) -> np.ndarray:
    return np.asarray(img, np.float64)[..., :3] @ LUMA


def firefly_share(a, r, factor: float = FIREFLY_FACTOR, floor: float = FIREFLY_FLOOR) -> float:
    a, r = _pair(a, r)
    ya, yr = luminance(_finite(a)), luminance(r)
    base = np.maximum(yr, floor * max(float(yr.mean()), 1e-12))
    return float(np.mean(ya > factor * base))


def downsample(img, factor: int) -> np.ndarray:
    """Box-average ``factor`` x ``factor`` blocks (a box-filtered pixel of the
    coarse image is exactly the mean of its fine pixels, same camera)."""
    img = np.asarray(img, np.float64)
    if factor == 1:
        return img
    H, W = img.shape[:2]
    if H % factor or W % factor:
        raise ValueError(f"{W}x{H} is not divisible by {factor}")
    return img.reshape(H // factor, factor, W // factor, factor, -1).mean(axis=(1, 3))


def loglog_slope(times: Sequence[float], mses: Sequence[float], floor: float = 0.0):
    """(slope, intercept, r2) of the least-squares line log(mse - floor) =
    intercept + slope log(time).  Points whose MSE is not above the floor are
    clipped to 5% of their raw MSE (and a plateau still shows).  Returns NaNs
    with fewer than two usable points."""
    t = np.asarray(times, np.float64)
    m = np.asarray(mses, np.float64)
    ok = np.isfinite(t) & np.isfinite(m) & (t > 0) & (m > 0)
    t, m = t[ok], m[ok]
    if len(t) < 2 or np.ptp(np.log(t)) == 0:
        return float("nan"), float("nan"), float("nan")
    y = np.log(np.maximum(m - floor, 0.05 * m))
    x = np.log(t)
    A = np.stack([x, np.ones_like(x)], axis=1)
    (slope, icpt), *_ = np.linalg.lstsq(A, y, rcond=None)
    fit = A @ np.array([slope, icpt])
    ss = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - float(((y - fit) ** 2).sum()) / ss if ss > 0 else 1.0
    return float(slope), float(icpt), r2


def has_jump(times: Sequence[float], mses: Sequence[float], factor: float = JUMP_FACTOR) -> bool:
    """True if the MSE grows by more than ``factor`` between consecutive
    (time-sorted) runs: more time made the image clearly worse."""
    order = np.argsort(np.asarray(times, np.float64))
    m = np.asarray(mses, np.float64)[order]
    return bool(np.any(m[1:] > factor * m[:-1]))


def verdict(slope: float, nonfinite: int, firefly_last: float, jump: bool = False,
            tail_slope: float = float("nan")) -> str:
    if nonfinite > 0:
        return "NaN/Inf"
    if not np.isfinite(slope):
        return "n/a"
    if slope > PLATEAU_SLOPE:
        return "plateau (bias?)"
    if firefly_last > FIREFLY_LIMIT or jump:
        return "fireflies"
    if np.isfinite(tail_slope) and tail_slope > TAIL_PLATEAU_SLOPE:
        return "plateau (bias?)"
    lo, hi = STABLE_SLOPE
    if lo <= slope <= hi:
        return "stable"
    if slope > hi:
        return "slow (slope > -0.6)"
    return "unsettled (slope < -1.4)"


def assess(times, mses, nonfinite_counts, firefly_shares, floor: float = 0.0) -> dict:
    """The whole stability record of one method on one scene (runs in any order)."""
    times = list(map(float, times))
    slope, icpt, r2 = loglog_slope(times, mses, floor)
    last = int(np.argmax(times)) if times else 0
    ff_last = float(firefly_shares[last]) if len(firefly_shares) else 0.0
    nf = int(sum(int(n) for n in nonfinite_counts))
    jump = has_jump(times, mses) if len(times) > 1 else False
    tail = float("nan")
    if len(times) >= 4:
        order = np.argsort(times)
        k = len(times) // 2 + 1                       # the longer half of the ladder, >= 3 runs
        idx = order[-k:]
        tail = loglog_slope(np.asarray(times)[idx], np.asarray(mses)[idx], floor)[0]
    return {"slope": slope, "intercept": icpt, "r2": r2, "tail_slope": tail, "nonfinite": nf,
            "firefly_last": ff_last, "jump": jump,
            "verdict": verdict(slope, nf, ff_last, jump, tail)}


def tonemap(img, exposure: float = 1.0) -> np.ndarray:
    """Display only: x / (1 + x) after exposure, then sRGB-ish gamma 1/2.2,
    rows flipped so row 0 is the top (for matplotlib's imshow)."""
    x = np.maximum(_finite(np.asarray(img, np.float64)) * exposure, 0.0)
    return np.clip((x / (1.0 + x)) ** (1 / 2.2), 0.0, 1.0)[::-1]


def display_exposure(ref) -> float:
    """An exposure that puts the reference's median luminance near 0.4."""
    y = luminance(_finite(np.asarray(ref, np.float64)))
    med = float(np.median(y[y > 0])) if np.any(y > 0) else 1.0
    return 0.7 / max(med, 1e-6)


def direct_view(scene) -> np.ndarray:
    """(H, W) bool: the pixels whose centre sees a diffuse surface or the sky
    first (the others see glass, a mirror or glossy metal first), for a core
    ``SceneData``.  Splits an error into the direct view and the view
    through specular surfaces (bench_bidir, bench_split, test_vcm)."""
    from engine.core.accel import Accel
    from engine.core.camera import Camera
    from engine.core.scene_data import DIFFUSE
    cam, accel = Camera(scene.camera), Accel(scene)
    pix = np.arange(cam.num_pixels)
    o, d = cam.generate_rays(pix % cam.width + 0.5, pix // cam.width + 0.5)
    h = accel.intersect(o, d)
    kind = np.asarray(scene.materials.kind)[accel.material[h.prim]]
    return ((~h.hit) | (kind == DIFFUSE)).reshape(cam.height, cam.width)
