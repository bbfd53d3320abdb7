"""Fixed-radius neighbour search for photon merging (DESIGN.md sec. 12).

Photons are binned into cubic cells a little wider than 2r, so the ball of
radius r around any query point lies inside the 2 x 2 x 2 block of cells
whose lowest corner cell holds ``q - r``.  Cells get an exact linear key
(the photons' cell range, row-major) when it fits in int64, else a hashed
one (collisions only add candidates; the distance test removes them).
Photons are sorted by key once (``argsort``); each query cell's photons are
the range ``searchsorted(keys, key, 'left') .. 'right'``.  Candidate pairs
(query, photon) are produced in batches of at most ``max_pairs`` with
``np.repeat`` over the ranges, never by a Python loop over photons; a pair is
kept when ``|q - p|^2 <= r^2``.
"""
from __future__ import annotations

import numpy as np

from .smallmat import sum_rows

CELL_MARGIN = 1e-6          # cells are 2r (1 + margin) wide: rounding cannot push the ball out
_OFFSETS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], np.int64)


class HashGrid:
    def __init__(self, points: np.ndarray, radius: float):
        points = np.asarray(points, np.float64).reshape(-1, 3)
        if not (radius > 0 and np.isfinite(radius)):
            raise ValueError(f"merge radius must be a positive number, got {radius!r}")
        self.radius = float(radius)
        self.r2 = self.radius * self.radius
        self.inv_cell = 1.0 / (2.0 * self.radius * (1.0 + CELL_MARGIN))
        self.n = len(points)
        if not self.n:
            self.points = points
            self.keys = np.zeros(0, np.int64)
            self.order = np.zeros(0, np.int64)
            return
        cells = np.floor(points * self.inv_cell).astype(np.int64)
        self.lo = cells.min(axis=0)
        self.dims = cells.max(axis=0) - self.lo + 1
        self.exact = float(np.prod(self.dims.astype(np.float64))) < 2.0 ** 62
        keys = self._keys(cells - self.lo)
        self.order = np.argsort(keys, kind="stable")
        self.keys = keys[self.order]
        self.points = points[self.order]

    def _keys(self, rel: np.ndarray) -> np.ndarray:
        """Keys of cells given relative to ``lo`` (photon range: all inside)."""
        if self.exact:
            return (rel[..., 0] * self.dims[1] + rel[..., 1]) * self.dims[2] + rel[..., 2]
        h = (rel[..., 0] * 73856093) ^ (rel[..., 1] * 19349663) ^ (rel[..., 2] * 83492791)
        return h

    def ranges(self, queries: np.ndarray):
        """(start, count) of shape (m, 8): the sorted photons of each query's 8 cells."""
        q = np.asarray(queries, np.float64).reshape(-1, 3)
        m = len(q)
        if not self.n or not m:
            return np.zeros((m, 8), np.int64), np.zeros((m, 8), np.int64)
        base = np.floor((q - self.radius) * self.inv_cell).astype(np.int64) - self.lo
        rel = base[:, None, :] + _OFFSETS[None, :, :]                   # (m, 8, 3)
        # cell (base + o) is inside the photons' range iff every axis is:
        # per axis and offset 0 / 1 one comparison, ANDed over the 8 corners
        # (no reduction along the short last axis)
        ok = [(base >= -o) & (base < self.dims - o) for o in (0, 1)]     # (m, 3) each
        inside = np.empty((m, 8), bool)
        for c, (i, j, k) in enumerate(_OFFSETS):
            inside[:, c] = ok[i][:, 0] & ok[j][:, 1] & ok[k][:, 2]
        rel[~inside] = 0
        keys = self._keys(rel)
        start = np.searchsorted(self.keys, keys, side="left")
        stop = np.searchsorted(self.keys, keys, side="right")
        count = np.where(inside, stop - start, 0)
        return start, count

    def pairs(self, queries: np.ndarray, max_pairs: int = 1 << 18):
        """Yield (query index, photon index) arrays of the pairs within the
        radius, in batches of at most ``max_pairs`` candidates (photon
        indices refer to the caller's order of ``points``)."""
        q = np.asarray(queries, np.float64).reshape(-1, 3)
        start, count = self.ranges(q)
        start, count = start.reshape(-1), count.reshape(-1)
        nz = np.nonzero(count)[0]
        if not len(nz):
            return
        start, count = start[nz], count[nz]
        qid = nz // 8
        cum = np.cumsum(count)
        max_pairs = max(int(max_pairs), 1)
        lo_range = 0
        while lo_range < len(count):
            # ranges [lo_range, hi_range) hold at most max_pairs candidates
            # (a single range larger than that is split below)
            before = int(cum[lo_range - 1]) if lo_range else 0
            hi_range = int(np.searchsorted(cum, before + max_pairs, side="right"))
            if hi_range == lo_range:                       # one huge range: split it
                s, c, qi = int(start[lo_range]), int(count[lo_range]), int(qid[lo_range])
                for a in range(0, c, max_pairs):
                    j = np.arange(s + a, s + min(c, a + max_pairs))
                    yield from self._keep(q, np.full(len(j), qi), j)
                lo_range += 1
                continue
            c = count[lo_range:hi_range]
            s = start[lo_range:hi_range]
            qi = np.repeat(qid[lo_range:hi_range], c)
            # photon j = start of its range + position inside it
            first = np.repeat(np.cumsum(c) - c, c)
            j = np.repeat(s, c) + (np.arange(int(c.sum())) - first)
            yield from self._keep(q, qi, j)
            lo_range = hi_range

    def _keep(self, q, qi, j):
        d2 = _d2(np.take(self.points, j, axis=0), np.take(q, qi, axis=0))
        ok = np.nonzero(d2 <= self.r2)[0]
        if len(ok):
            yield np.take(qi, ok), np.take(self.order, np.take(j, ok))


def _d2(a, b):
    """Squared distances of the rows of a and b (the grid and the brute
    force share it, so pairs at exactly the radius agree)."""
    v = np.subtract(a, b, out=a)
    v *= v
    return sum_rows(v)                 # (no BLAS: smallmat.py)


def brute_force_pairs(points, queries, radius):
    """All (query, photon) pairs with |q - p|^2 <= r^2 (the tests' reference)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    q = np.asarray(queries, np.float64).reshape(-1, 3)
    qi, j = (a.reshape(-1) for a in np.meshgrid(np.arange(len(q)), np.arange(len(p)), indexing="ij"))
    d2 = _d2(p[j], q[qi])                              # the same arithmetic as HashGrid._keep
    ok = d2 <= float(radius) * float(radius)
    return qi[ok], j[ok]
