"""Piecewise-constant distribution over a 2D table, with a matching pdf."""
from __future__ import annotations

import hashlib
import threading

import numpy as np

_BELOW_ONE = np.nextafter(1.0, 0.0)
GUIDE_CELLS = 1024          # cells of u per row of the column guide (a power of two: exact)
ROW_GUIDE_CELLS = 4096      # cells of u of the row guide
_GUIDES = {}                # the last guide tables built, by their table's hash
_GUIDES_LOCK = threading.Lock()


def _guide_code(a, b):
    """A guide table's cells from the index the search gives at each cell's
    two ends, ``a <= b`` (the search is monotone): ``a`` where they agree;
    ``-2 - a`` where they differ by one, so one comparison with index
    ``a``'s upper end decides; -1 where the cell spans more (search it)."""
    return np.where(a == b, a, np.where(b == a + 1, -2 - a, -1))


def _guide_resolve(code, x, pad, base, search):
    """The search's index for lanes whose guide cells hold a boundary
    (``code < 0`` from ``_guide_code``), exactly as the search gives it: for
    a cell between ``a`` and ``a + 1``, ``a + 1`` iff ``x`` is at or above
    entry ``base + a`` of ``pad`` (its ``side="right"`` comparison; ``base``
    a scalar or one per lane); the other lanes through ``search(rows)`` of
    those lanes."""
    out = np.negative(code)
    out -= 2                                       # a (or -1 for a wide cell)
    one = np.nonzero(code < -1)[0]
    if len(one):
        a = out.take(one)
        a += base if np.isscalar(base) else base.take(one)
        out[one] += x.take(one) >= pad.take(a)
    wide = np.nonzero(code == -1)[0]
    if len(wide):
        out[wide] = search(wide)
    return out


def _cumulative_counts(x, K):
    """(m, K + 2) per row of the (m, n) integer-valued floats ``x`` (in
    [0, K + 1]): how many of the row's values are at most i, for i = 0 ..
    K + 1 (one ``bincount`` over the rows, offset, and a cumulative sum)."""
    m = x.shape[0]
    idx = x.astype(np.int64)
    idx += (np.arange(m, dtype=np.int64) * (K + 2))[:, None]
    return np.bincount(idx.reshape(-1), minlength=m * (K + 2)).reshape(m, K + 2).cumsum(axis=1)


class Distribution2D:
    """Sample (u, v) in [0,1)^2 proportionally to a nonnegative (rows, cols) table.

    Row index runs along v, column along u.  A texel is chosen by the row
    marginal, then the column conditional on the row, then a point uniformly
    inside it, so ``pdf(u, v)`` (density per unit (u, v) area) is exactly
    what ``sample`` and ``sample_2d`` draw.  An all-zero or non-finite table
    falls back to uniform.
    """

    def __init__(self, weights: np.ndarray):
        w = np.asarray(weights, np.float64)
        w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
        if not w.sum() > 0:
            w = np.ones_like(w)
        self.rows, self.cols = w.shape
        self.total = w.sum()
        self.texel_pdf = w / self.total * (self.rows * self.cols)
        row_w = w.sum(axis=1)
        self.row_cdf = np.cumsum(row_w) / self.total
        self.row_cdf[-1] = 1.0
        # Column cdfs per row, shifted by the row index into one increasing
        # array (one searchsorted for all rows), each row with its lower end
        # (r + 0) in front: an entry k found by searchsorted has its texel's
        # bounds at k - 1 and k, and the column is k - r (cols + 1) - 1.
        # Built in place (4k maps).
        pad = np.empty((self.rows, self.cols + 1))
        cond = pad[:, 1:]
        np.cumsum(w, axis=1, out=cond)
        del w
        cond /= np.where(row_w > 0, row_w, 1.0)[:, None]
        empty = row_w <= 0
        if empty.any():
            cond[empty] = (np.arange(self.cols) + 1.0) / self.cols
        # the cumulative sums (sequential) may end a few ulps above the row
        # sums (pairwise): capped at 1, so every row ends at 1 and the padded
        # table increases across rows too (the search, the guide's counts)
        np.minimum(cond, 1.0, out=cond)
        cond[:, -1] = 1.0
        pad[:, 0] = 0.0
        pad += np.arange(self.rows, dtype=np.float64)[:, None]
        self._cond_pad = pad.reshape(-1)
        self._row_pad = np.concatenate([[0.0], self.row_cdf])
        self._texel_flat = self.texel_pdf.reshape(-1)

    def sample(self, u_select: np.ndarray, u_x: np.ndarray, u_y: np.ndarray):
        """Returns (u, v, pdf, row, col) for three arrays of uniforms in [0, 1):
        the texel by ``u_select`` (row, then what is left of it for the
        column: the row-major cumulative table), the point by (u_x, u_y)."""
        r, rest = self._row(u_select)
        c, _ = self._column(r, rest)
        u = (c + u_x) / self.cols
        v = (r + u_y) / self.rows
        return u, v, self.texel_pdf[r, c], r, c

    def _row(self, u_row):
        """Row chosen by ``u_row`` from the row marginal, and what is left of
        ``u_row`` inside it (uniform on [0, 1))."""
        u_row = np.asarray(u_row, np.float64)
        pad = self._row_pad
        g = getattr(self, "_row_guide", None)
        if g is None:
            j = np.arange(ROW_GUIDE_CELLS, dtype=np.float64)
            g = self._row_guide = _guide_code(
                self._row_search(j / ROW_GUIDE_CELLS),
                self._row_search(np.nextafter((j + 1.0) / ROW_GUIDE_CELLS, 0.0)))
        j = (u_row * ROW_GUIDE_CELLS).astype(np.int64)
        np.minimum(j, ROW_GUIDE_CELLS - 1, out=j)
        k = g.take(j)
        amb = np.nonzero(k < 0)[0]
        if len(amb):
            # entry a + 1 of the padded cdf is row a's upper end
            k[amb] = _guide_resolve(k.take(amb), u_row.take(amb), pad, 1,
                                    lambda sel: self._row_search(u_row.take(amb.take(sel))))
        lo = pad.take(k)
        hi = pad.take(k + 1)
        hi -= lo
        np.maximum(hi, 1e-300, out=hi)
        fy = u_row - lo
        fy /= hi
        np.maximum(fy, 0.0, out=fy)
        np.minimum(fy, _BELOW_ONE, out=fy)
        return k, fy

    def _row_search(self, u_row):
        k = self._row_pad.searchsorted(u_row, side="right")
        np.maximum(k, 1, out=k)
        np.minimum(k, self.rows, out=k)
        k -= 1
        return k

    def _column_entry(self, r, u_col):
        """Index into ``_cond_pad`` of the upper end of the texel of row ``r``
        that ``u_col`` falls in (searchsorted; the queries sorted first: each
        search then starts where the last ended, in cache: the same indices,
        2-2.5x faster for the guide's wide cells, ``bench/bench_guide_search.py``).
        (r, u_col) as given; only the order of the searches changes."""
        q = r.astype(np.float64)
        q += u_col
        if len(q) > 64:
            order = np.argsort(q)
            k = np.empty(len(q), np.int64)
            k[order] = self._cond_pad.searchsorted(q.take(order), side="right")
        else:
            k = self._cond_pad.searchsorted(q, side="right")
        base = r * (self.cols + 1)
        k -= base
        np.maximum(k, 1, out=k)
        np.minimum(k, self.cols, out=k)
        k += base
        return k

    def _guide(self):
        """Per row, GUIDE_CELLS cells of u_col: the column when every u_col of
        the cell picks the same one (the search is monotone in u_col, so
        checking both ends of the cell is exact), else -1.  Built on first use."""
        g = getattr(self, "_guide_table", None)
        if g is None:
            # the same table across renders of one map (the viewport, passes of
            # a worker): keyed by a hash of the cumulative table
            key = (self.rows, self.cols, hashlib.blake2b(self._cond_pad.view(np.uint8),
                                                         digest_size=16).digest())
            with _GUIDES_LOCK:
                g = _GUIDES.get(key)
            if g is None:
                g = self._build_guide()
                with _GUIDES_LOCK:
                    while len(_GUIDES) >= 8:       # a few tables at a time (memory: 1 MB per 1k map)
                        _GUIDES.pop(next(iter(_GUIDES)))
                    _GUIDES[key] = g
            self._guide_table = g
        return g

    def _build_guide(self, band_cells=1 << 16):
        """The guide table, counted from the cdf entries rather than searched
        for (the search's index at each cell end, bit for bit; a fresh
        worker's 1024x512 map: ``bench/bench_parent.py``'s tables part).

        Row r's padded entries are ``fl(r + c)``, so ``d = entry - r`` is
        exact (Sterbenz), and so is ``d K`` (K a power of two).  The search
        at a cell's low end ``r + j / K`` (exact) counts the row's entries
        with ``d <= j / K``, i.e. with ``ceil(d K) <= j``: a cumulative
        ``bincount`` of ``ceil(d K)``.  At the high end, the query is
        ``fl(r + nextafter((j + 1) / K, 0))``: either ``r + (j + 1) / K``
        itself (the same count at j + 1) or the double just below it, with
        no entry in between (entries are doubles too), which counts the
        entries with ``d < (j + 1) / K``, i.e. with ``floor(d K) <= j``.
        Entries of other rows are all below (earlier rows) or above (later
        rows) a query, or clamped away as the search's index is.  A band of
        rows at a time (temporaries the allocator reuses)."""
        K = GUIDE_CELLS
        C = self.cols
        out = np.empty(self.rows * K, np.int16 if C < 32766 else np.int32)
        pad = self._cond_pad.reshape(self.rows, C + 1)
        ends = np.arange(1, K + 1, dtype=np.float64) / K            # (j + 1) / K, exact
        below = np.nextafter(ends, 0.0)
        step = max(1, band_cells // max(C + 1, K))      # rows a band
        for r0 in range(0, self.rows, step):
            r1 = min(self.rows, r0 + step)
            rr = np.arange(r0, r1, dtype=np.float64)[:, None]
            d = pad[r0:r1] - rr                                    # exact
            d *= K
            le = _cumulative_counts(np.ceil(d), K)       # entries with ceil(d K) <= i
            a = le[:, :K]
            b = le[:, 1:K + 1].copy()
            # the high end's query is the cell's end itself, except where
            # adding r rounds it down: row 0 (no rounding), few others
            hit = (rr + below) == (rr + ends)
            low = np.flatnonzero(~hit.all(axis=1))
            if len(low):
                lt = _cumulative_counts(np.floor(d[low]), K)   # floor(d K) <= i
                b[low] = np.where(hit[low], b[low], lt[:, :K])
            np.clip(a, 1, C, out=a)
            np.clip(b, 1, C, out=b)
            a -= 1
            b -= 1
            out[r0 * K:r1 * K] = _guide_code(a, b).reshape(-1)
        return out

    def _column(self, r, u_col):
        """Column of row ``r`` chosen by ``u_col``, and what is left of
        ``u_col`` inside it (uniform on [0, 1)): the guide table's column
        where it has one, the search elsewhere (the same result)."""
        pad = self._cond_pad
        base = r * (self.cols + 1)
        j = (u_col * GUIDE_CELLS).astype(np.int64)
        np.minimum(j, GUIDE_CELLS - 1, out=j)
        j += r * GUIDE_CELLS
        k = self._guide().take(j).astype(np.int64)
        amb = np.nonzero(k < 0)[0]                 # a boundary in the cell
        rf = r.astype(np.float64)
        if len(amb):
            ra = r.take(amb)
            # the row's column a ends at entry base + a + 1 of the padded
            # table, and the search compares r + u_col with its entries
            k[amb] = _guide_resolve(
                k.take(amb), rf.take(amb) + u_col.take(amb), pad, ra * (self.cols + 1) + 1,
                lambda sel: self._column_entry(ra.take(sel), u_col.take(amb.take(sel)))
                - ra.take(sel) * (self.cols + 1) - 1)
        k += base
        k += 1
        lo = pad.take(k - 1)
        hi = pad.take(k)
        hi -= lo
        np.maximum(hi, 1e-300, out=hi)
        lo -= rf
        fx = u_col - lo
        fx /= hi
        np.maximum(fx, 0.0, out=fx)
        np.minimum(fx, _BELOW_ONE, out=fx)
        k -= base
        k -= 1
        return k, fx

    def sample_2d(self, u_row: np.ndarray, u_col: np.ndarray):
        """Returns (u, v, pdf, row, col) like ``sample`` from two uniforms by
        inversion of the row marginal (u_row) and the row's column
        conditional (u_col); the position inside the texel is what is left of
        each uniform.  The map is monotone in each coordinate, so a stratified
        pair stays stratified over the texels (randomized QMC), and the
        density is the same piecewise-constant ``pdf``."""
        r, fy = self._row(u_row)
        c, fx = self._column(r, np.asarray(u_col, np.float64))
        u = (c + fx) / self.cols
        v = (r + fy) / self.rows
        return u, v, self._texel_flat.take(r * self.cols + c), r, c

    def pdf32(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``pdf`` as float32, from a flat float32 table (the camera loop)."""
        if not hasattr(self, "_pdf32"):
            self._pdf32 = self.texel_pdf.astype(np.float32).reshape(-1)
        c = (u * np.float32(self.cols)).astype(np.int64)      # u, v in [0, 1]: no lower clip
        np.minimum(c, self.cols - 1, out=c)
        r = (v * np.float32(self.rows)).astype(np.int64)
        np.minimum(r, self.rows - 1, out=r)
        r *= self.cols
        r += c
        return self._pdf32.take(r)

    def pdf(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        c = np.clip((np.asarray(u) * self.cols).astype(np.int64), 0, self.cols - 1)
        r = np.clip((np.asarray(v) * self.rows).astype(np.int64), 0, self.rows - 1)
        return self.texel_pdf[r, c]
