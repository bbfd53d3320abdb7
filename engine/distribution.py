"""Piecewise-constant distribution over a 2D table, with a matching pdf."""
from __future__ import annotations

import numpy as np


class Distribution2D:
    """Sample (u, v) in [0,1)^2 proportionally to a nonnegative (rows, cols) table.

    Row index runs along v, column along u.  A texel is chosen from one
    cumulative table over all texels, then a point uniformly inside it, so
    ``pdf(u, v)`` (density per unit (u, v) area) is exactly what ``sample``
    draws.  An all-zero or non-finite table falls back to uniform.
    """

    def __init__(self, weights: np.ndarray):
        w = np.asarray(weights, np.float64)
        w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
        if not w.sum() > 0:
            w = np.ones_like(w)
        self.rows, self.cols = w.shape
        flat = w.ravel()
        self.total = flat.sum()
        self.cdf = np.cumsum(flat) / self.total
        self.cdf[-1] = 1.0
        self.texel_pdf = w / self.total * (self.rows * self.cols)

    def sample(self, u_select: np.ndarray, u_x: np.ndarray, u_y: np.ndarray):
        """Returns (u, v, pdf, row, col) for three arrays of uniforms in [0, 1)."""
        k = np.searchsorted(self.cdf, u_select, side="right")
        k = np.minimum(k, self.cdf.size - 1)
        r, c = np.divmod(k, self.cols)
        u = (c + u_x) / self.cols
        v = (r + u_y) / self.rows
        return u, v, self.texel_pdf[r, c], r, c

    def pdf(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        c = np.clip((np.asarray(u) * self.cols).astype(np.int64), 0, self.cols - 1)
        r = np.clip((np.asarray(v) * self.rows).astype(np.int64), 0, self.rows - 1)
        return self.texel_pdf[r, c]
