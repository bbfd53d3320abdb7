"""Plane regions for starting light paths on the environment map.

Plane sampling (Dammertz & Hanika 2009, appendix Eq. 4; DESIGN.md sec. 4):
a light path starts with a direction ``w ~ p(w)`` and a point ``y ~ p(y|w)``
on a region ``P(w)`` of a plane perpendicular to ``w``; the ray is
``(y, -w)`` and carries the flux

    beta0 = L_env(w) / (p(w) * p(y|w))        p(y|w) per unit plane area.

The estimate is unbiased when ``P(w)`` covers the orthogonal projection
(along ``w``) of everything that can receive light from ``w``.  Only the
*line* through ``y`` matters for the density: a point may slide along ``w``
without changing ``p(y|w)``.  Every region here therefore picks a line and
then slides its start point onto the common origin plane

    w . (y - c) = h(w) + margin,     h(w) = sum_i |w_i| S_i / 2,

which lies in front of the whole (padded) scene box, centre ``c`` and sides
``S``: ``h(w)`` is the box's support distance along ``w``, so every point of
the box is strictly behind every origin and the ray ``(y, -w)`` meets every
occluder.  ``margin = margin_frac * |S|`` (the box diagonal).

This module is the single owner of the plane-region pdf: ``area(w)`` is the
normaliser the PRODUCT direction density multiplies in, ``sample`` and
``pdf`` agree with it (tests/test_plane.py proves it statistically).

All functions are vectorised over ``n`` directions, float64, numpy only.
Directions must be unit vectors (they are not renormalised here).

Departures from DESIGN.md sec. 4, written down as that file asks:
- HULL / BOXES: DESIGN moves the face point "outwards along +w by a margin".
  That is also outside the box, but only by ``margin * |w_i|`` along the face
  normal for a grazing face; here every region uses the one origin plane
  above, a fixed clearance in front of the whole scene box (for BOXES this is
  exactly DESIGN's "slide the origin past the whole scene's bounds").
- BOXES: ``area(w)`` returns the normaliser ``sum_k A_k(w)``, not the area of
  the union of the projections; ``1/pdf`` is ``sum_k A_k / c(y)``, which is
  not constant over the region.
- The origin plane and the BOXES exit plane use the union of the scene box and
  the object boxes, in case an object box sticks out of ``scene_box``.
- ``pdf`` treats the regions as closed and widened by ``1e-9`` times the
  scene size (``hit_tol``), so a sample on an edge never gets pdf 0 through
  rounding; the pdf then integrates to ``1 + O(1e-9)``.
- Degenerate boxes are padded: every side shorter than ``PAD_FRAC`` times the
  scene size is widened symmetrically to that length (DESIGN: "padding the box
  by a small epsilon").  A zero-size scene uses size ``max(1, max|coord|)``.
"""
from __future__ import annotations

import numpy as np

from .smallmat import dot_rows

KINDS = ("DISK", "RECT", "HULL", "BOXES")

PAD_FRAC = 1e-4          # min box side, relative to the scene size
_HIT_TOL = 1e-9          # slab tolerance, relative to the scene size
_CHUNK_ELEMS = 1 << 18   # bound on (rows x boxes) temporaries in BOXES' sampling
# ... and in its count: (3K, m) float64 temporaries of 256 KiB stay in a core's
# L2 cache (measured, K = 8 and 24 boxes, 25600 lines: 2^15 elements 1.6 and
# 5.8 ms, 2^18 3.6 and 13 ms; 2^13-2^16 within 1.5x of the best)
_COUNT_CHUNK_ELEMS = 1 << 15
_NEXT_AXIS = np.array([1, 2, 0], np.intp)      # the axis after each one, cyclically


def _select(m, a, b):
    """``np.where(m, a, b)`` for float64 arrays of one shape, exactly, by bit
    masks: numpy 1.26's where branches per element and costs 2-3x more on a
    random mask (the face choice of random photons)."""
    mask = m.astype(np.uint64)
    np.negative(mask, out=mask)                          # all ones where m
    r = np.ascontiguousarray(a, np.float64).view(np.uint64) & mask
    np.invert(mask, out=mask)
    mask &= np.ascontiguousarray(b, np.float64).view(np.uint64)
    r |= mask
    return r.view(np.float64)


# --------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------

def frame(w):
    """Orthonormal ``(t, b)`` perpendicular to unit ``w``; ``(t, b, w)`` is
    right-handed.  Branchless ONB of Duff et al. 2017 ("Building an
    orthonormal basis, revisited", JCGT 6(1)): continuous except across the
    plane ``w_z = 0`` where the sign flips, and exact at ``w = (0, 0, -1)``.

    ``w`` is (3,) or (n, 3); ``t`` and ``b`` have the same shape.
    """
    w = np.asarray(w, dtype=np.float64)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    s = np.copysign(1.0, z)
    a = -1.0 / (s + z)
    c = x * y * a
    t = np.stack([1.0 + s * x * x * a, s * c, -s * x], axis=-1)
    b = np.stack([c, s + y * y * a, -y], axis=-1)
    return t, b


def _dirs(w, n=None):
    """``w`` as (n, 3) float64; a single direction is broadcast to ``n``."""
    w = np.atleast_2d(np.asarray(w, dtype=np.float64))
    if w.ndim != 2 or w.shape[1] != 3:
        raise ValueError(f"directions must be (3,) or (n, 3), got {w.shape}")
    if n is not None and w.shape[0] != n:
        if w.shape[0] != 1:
            raise ValueError(f"{w.shape[0]} directions for {n} samples")
        w = np.broadcast_to(w, (n, 3))
    return w


def _check_box(box, name):
    box = np.asarray(box, dtype=np.float64)
    if not np.all(np.isfinite(box)):
        raise ValueError(f"{name} is not finite")
    if np.any(box[..., 0, :] > box[..., 1, :]):
        raise ValueError(f"{name} has min > max")
    return box


def _pad(boxes, pad):
    """Widen every side shorter than ``pad`` symmetrically to ``pad``."""
    lo, hi = boxes[..., 0, :], boxes[..., 1, :]
    grow = np.maximum(pad - (hi - lo), 0.0) * 0.5
    return np.stack([lo - grow, hi + grow], axis=-2)


def _face_areas(boxes):
    """(K, 3) areas of the faces with normal e_x, e_y, e_z: Sy Sz, Sx Sz, Sx Sy."""
    S = boxes[:, 1, :] - boxes[:, 0, :]
    return np.stack([S[:, 1] * S[:, 2], S[:, 0] * S[:, 2], S[:, 0] * S[:, 1]], axis=1)


# --------------------------------------------------------------------------
# regions
# --------------------------------------------------------------------------

class _Region:
    """Shared state: the padded outer box (centre, half sides), the origin
    plane, and the padded boxes whose projection the region must cover."""

    kind = None

    def __init__(self, box, boxes, scale, margin_frac):
        self.box = box                                   # (2, 3) padded outer box
        self.boxes = boxes                               # (K, 2, 3) padded boxes
        self.center = 0.5 * (box[0] + box[1])
        self.half = 0.5 * (box[1] - box[0])
        self.scale = scale                               # scene size (max side)
        self.margin = margin_frac * 2.0 * float(np.linalg.norm(self.half))
        self.hit_tol = _HIT_TOL * scale

    def signature(self) -> bytes:
        """Everything ``area(w)`` and the sampling depend on (the environment's
        PRODUCT sampler cache keys on it)."""
        return (str(self.kind).encode() + self.box.tobytes() + self.boxes.tobytes()
                + np.array([self.scale, self.margin]).tobytes())

    # -- the origin plane ---------------------------------------------------
    def _offset(self, w):
        """Distance of the origin plane from the centre: h(w) + margin."""
        out = dot_rows(np.abs(w), self.half)               # (no BLAS: smallmat.py)
        out += self.margin
        return out

    def _slide(self, w, x):
        """Slide points ``x`` along their lines ``x + s w`` onto the origin
        plane (the density per unit perpendicular area is unchanged).  On
        (3, n) rows (no copy for the face points, which are a view of rows):
        no strided (n, 3) passes; the (n, 3) view of the rows comes back."""
        wt = np.ascontiguousarray(w.T)
        xt = np.ascontiguousarray(x.T)
        c = self.center
        dot = np.subtract(xt[0], c[0])
        dot *= wt[0]
        d = np.empty_like(dot)
        for a in (1, 2):
            np.subtract(xt[a], c[a], out=d)
            d *= wt[a]
            dot += d
        s = self._offset(w)
        s -= dot
        y = np.multiply(wt, s, out=np.empty_like(xt))
        y += xt
        return y.T

    def _plane_coords(self, w, y):
        """(t, b) coordinates of the line through ``y``, relative to the centre."""
        t, b = frame(w)
        d = y - self.center
        return np.einsum("ij,ij->i", t, d), np.einsum("ij,ij->i", b, d)

    # -- API ----------------------------------------------------------------
    def area(self, w):
        raise NotImplementedError

    def sample(self, w, u):
        raise NotImplementedError

    def pdf(self, w, y):
        raise NotImplementedError

    @staticmethod
    def _args(w, u_or_y, pair_ok=False):
        a = np.atleast_2d(np.asarray(u_or_y, dtype=np.float64))
        if a.ndim != 2 or a.shape[1] not in ((2, 3) if pair_ok else (3,)):
            raise ValueError(f"expected (n, 3), got {a.shape}")
        return _dirs(w, a.shape[0]), a

    def __repr__(self):
        return f"<{type(self).__name__} {self.kind} K={len(self.boxes)}>"


class DiskRegion(_Region):
    """DISK: the disk of the bounding sphere's radius around the box centre,
    ``R = |S| / 2`` (half the padded box diagonal), the baseline of pbrt-v4
    and Mitsuba 3.  ``A(w) = pi R^2`` for every ``w``; uniform on the disk:
    ``r = R sqrt(u0)``, ``phi = 2 pi u1``, ``p(y|w) = 1 / (pi R^2)``.
    """

    kind = "DISK"

    def __init__(self, *args):
        super().__init__(*args)
        self.radius = float(np.linalg.norm(self.half))

    def area(self, w):
        w = _dirs(w)
        return np.full(w.shape[0], np.pi * self.radius ** 2)

    def sample(self, w, u):
        w, u = self._args(w, u, pair_ok=True)
        t, b = frame(w)
        r = self.radius * np.sqrt(u[:, 0])
        phi = 2.0 * np.pi * u[:, 1]
        x = self.center + (r * np.cos(phi))[:, None] * t + (r * np.sin(phi))[:, None] * b
        return self._slide(w, x), 1.0 / self.area(w)

    def pdf(self, w, y):
        w, y = self._args(w, y)
        d = y - self.center
        d = d - np.einsum("ij,ij->i", w, d)[:, None] * w       # perpendicular part
        inside = np.einsum("ij,ij->i", d, d) <= (self.radius + self.hit_tol) ** 2
        return np.where(inside, 1.0 / self.area(w), 0.0)


class RectRegion(_Region):
    """RECT: the bounding rectangle, in the frame ``(t, b) = frame(w)``, of
    the 8 projected corners of the scene box (the seed's virtual planes just
    outside the bounding box).  With the box centred at ``c`` its half
    extents are ``ht = sum_i |t_i| S_i / 2`` and ``hb = sum_i |b_i| S_i / 2``;
    ``A(w) = 4 ht hb``, uniform: ``p(y|w) = 1 / A(w)`` inside the rectangle.
    (The rectangle depends on the choice of frame, so ``pdf`` uses the same
    ``frame(w)`` as ``sample``.)
    """

    kind = "RECT"

    def _half_extents(self, w):
        t, b = frame(w)
        return dot_rows(np.abs(t), self.half), dot_rows(np.abs(b), self.half)

    def area(self, w):
        ht, hb = self._half_extents(_dirs(w))
        return 4.0 * ht * hb

    def sample(self, w, u):
        w, u = self._args(w, u, pair_ok=True)
        t, b = frame(w)
        ht, hb = self._half_extents(w)
        st = (2.0 * u[:, 0] - 1.0) * ht
        sb = (2.0 * u[:, 1] - 1.0) * hb
        x = self.center + st[:, None] * t + sb[:, None] * b
        return self._slide(w, x), 1.0 / (4.0 * ht * hb)

    def pdf(self, w, y):
        w, y = self._args(w, y)
        ht, hb = self._half_extents(w)
        st, sb = self._plane_coords(w, y)
        tol = self.hit_tol
        inside = (np.abs(st) <= ht + tol) & (np.abs(sb) <= hb + tol)
        return np.where(inside, 1.0 / (4.0 * ht * hb), 0.0)


class _FaceRegion(_Region):
    """Union of K boxes sampled through their front faces (HULL is K = 1).

    The three faces of a box that look at the environment (normals
    ``sign(w_i) e_i``) project along ``w`` onto areas ``|w_i| F_i``
    (``F = (Sy Sz, Sx Sz, Sx Sy)``) that tile the box's silhouette, a hexagon
    of area ``A(w) = sum_i |w_i| F_i``.  Choosing (box k, face i) with
    probability ``|w_i| F_ki / sum_j A_j(w)`` (one uniform ``u0``) and a
    uniform point on that face (``u1``, ``u2``) gives the line density
    ``c(y) / sum_j A_j(w)``, ``c(y)`` the number of boxes the line through
    ``y`` along ``w`` crosses (slab test).
    """

    def __init__(self, *args):
        super().__init__(*args)
        self.face_areas = _face_areas(self.boxes)        # (K, 3)
        self._face_sum = self.face_areas.sum(axis=0)     # (3,)
        # Separating axes of a line (direction w) and a box (centre c, half
        # sides h): n_i = w x e_i.  The line through y misses the box iff for
        # some i (j, k the other two axes, cyclic)
        #     |((y - c) x w)_i| > |w_k| h_j + |w_j| h_k.
        # Both sides are linear in w (resp. |w|): (c x w)_i = c_j w_k - c_k w_j.
        # V and H hold those linear maps for all boxes, so one matrix product
        # per side gives every (row, axis, box) term.
        K = len(self.boxes)
        c = 0.5 * (self.boxes[:, 0] + self.boxes[:, 1]) - self.center
        h = 0.5 * (self.boxes[:, 1] - self.boxes[:, 0]) + self.hit_tol
        V = np.zeros((3, 3, K))
        H = np.zeros((3, 3, K))
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            V[k, i], V[j, i] = c[:, j], -c[:, k]
            H[k, i], H[j, i] = h[:, j], h[:, k]
        self._sat_c = V.reshape(3, 3 * K)
        self._sat_h = H.reshape(3, 3 * K)
        # (3, K): column k is F_1 + .. + F_k, so |w| @ it is A_1(w) + .. + A_k(w)
        self._cum_face_t = np.ascontiguousarray(np.cumsum(self.face_areas, axis=0).T)
        self._lo_rows = np.ascontiguousarray(self.boxes[:, 0, :].T)     # (3, K)
        self._hi_rows = np.ascontiguousarray(self.boxes[:, 1, :].T)
        self._face_rows = np.ascontiguousarray(self.face_areas.T)          # (3, K)

    def area(self, w):
        """``sum_k A_k(w) = sum_i |w_i| sum_k F_ki``."""
        return dot_rows(np.abs(_dirs(w)), self._face_sum)  # (no BLAS: smallmat.py)

    def _face_weights(self, wt, k):
        """(3, n) rows of unnormalised probabilities ``|w_i| F_ki`` of the
        faces of the chosen boxes ``k`` (``None``: the only box), for the
        (3, n) rows ``wt`` of the directions."""
        wf = np.abs(wt)
        wf *= self.face_areas[0][:, None] if k is None else self._face_rows.take(k, axis=1)
        return wf

    def _face_points(self, w, u):
        """Uniform points on the chosen front faces (before sliding):
        box k with probability A_k / sum A_j (u0), then face i of box k with
        probability |w_i| F_ki / A_k (u0 rescaled), then the point (u1, u2);
        with two columns, the point is (u0 rescaled once more, u1).

        Lean (issue 11): the box choice reads the cumulative areas off one
        matrix product (``A_1 + .. + A_k = |w| . (F_1 + .. + F_k)``) and
        counts the intervals below the target with a float32 product, not
        with per-row reductions (``cumsum``/``count_nonzero`` along a short
        axis are an order of magnitude slower); the face choice among three
        is two comparisons."""
        n, K = w.shape[0], len(self.boxes)
        wt = np.ascontiguousarray(w.T)                   # (3, n) rows (no copy for w = rows.T)
        u0 = np.ascontiguousarray(u[:, 0])
        if K == 1:
            k = None
            lo = np.broadcast_to(self.boxes[0, 0][:, None], (3, n))
            hi = np.broadcast_to(self.boxes[0, 1][:, None], (3, n))
        else:
            aw = np.abs(wt)
            cum_rows = self._cum_face_t.T                 # (K, 3)
            k = np.empty(n, np.intp)
            u0 = np.empty(n)
            step = max(1, _CHUNK_ELEMS // K)
            for s in range(0, n, step):
                sl = slice(s, s + step)
                cum = cum_rows @ aw[:, sl]                # (K, m) A_1 + .. + A_k
                m = cum.shape[1]
                target = u[sl, 0] * cum[-1]
                ks = np.count_nonzero(cum[:-1] <= target, axis=0)
                flat = ks * m + np.arange(m)
                top = np.take(cum, flat)
                below = np.where(ks > 0, np.take(cum, np.maximum(flat - m, 0)), 0.0)
                chosen = top - below
                bad = np.flatnonzero(chosen <= 0.0)          # rounding at u -> 1
                if len(bad):
                    Ak = np.diff(cum[:, bad].T, axis=1, prepend=0.0)
                    ks[bad] = K - 1 - np.argmax(Ak[:, ::-1] > 0.0, axis=1)
                    fb = ks[bad] * m + bad
                    top[bad] = np.take(cum, fb)
                    below[bad] = np.where(ks[bad] > 0, np.take(cum, np.maximum(fb - m, 0)), 0.0)
                    chosen = top - below
                k[sl] = ks
                u0[sl] = (target - below) / chosen
            np.clip(u0, 0.0, np.nextafter(1.0, 0.0), out=u0)
            lo = self._lo_rows.take(k, axis=1)
            hi = self._hi_rows.take(k, axis=1)
        # (3, n) rows |w_i| F_ki of the chosen boxes' faces, and the face i
        # of each line by its cumulative weights (two comparisons)
        wf = self._face_weights(wt, k)
        c0 = wf[0]
        c1 = c0 + wf[1]
        ws = c1 + wf[2]
        target = u0 * ws
        i = (target >= c0).astype(np.intp)
        i += target >= c1
        lanes = np.arange(n)
        flat = i * n                                     # (face i, lane) in the rows
        flat += lanes
        chosen = wf.take(flat)
        bad = np.flatnonzero(chosen <= 0.0)              # rounding at u -> 1
        if len(bad):
            i[bad] = 2 - np.argmax(wf[::-1, bad] > 0.0, axis=0)
            flat = i * n
            flat += lanes
            chosen = wf.take(flat)
        if u.shape[1] == 2:
            # two columns: the choices are folded into u0, and what is left of
            # it (uniform on [0, 1), independent of the choice) is the first
            # in-face coordinate, so a stratified pair stays stratified
            below = _select(i == 1, c0, c1)
            below *= i != 0
            first = np.clip((target - below) / np.maximum(chosen, 1e-300), 0.0,
                            np.nextafter(1.0, 0.0))
            second = u[:, 1]
        else:
            first, second = u[:, 1], u[:, 2]
        # the in-face coordinates put in place (axis i + 1 the first, i + 2
        # the second, cyclically), the point lo + (hi - lo) u on all three
        # axes, and then axis i, the face normal, set to the face's own
        # coordinate (hi where w_i >= 0, else lo) exactly
        U = np.empty((3, n))
        nxt = _NEXT_AXIS.take(i)
        U.put(nxt * n + lanes, first)
        U.put(_NEXT_AXIS.take(nxt) * n + lanes, second)
        U.put(flat, 0.0)
        x = np.subtract(hi, lo)
        x *= U
        x += lo
        if k is None:
            hi_i, lo_i = self.boxes[0, 1].take(i), self.boxes[0, 0].take(i)
        else:
            hi_i, lo_i = hi.take(flat), lo.take(flat)
        x.put(flat, _select(wt.take(flat) >= 0.0, hi_i, lo_i))
        return x.T

    def count(self, w, y):
        """(n,) ``c(y)``: how many boxes the line through ``y`` along ``w``
        crosses (closed boxes widened by ``hit_tol``).  A slab test written
        as its separating axes (see ``__init__``): no division, so lines
        parallel to a face need no special case.  Lean (issue 11): computed
        on (3, n) rows, so every term is a (3K, m) matrix product and a
        per-line value broadcasts along contiguous rows; the three axes'
        tests of a box are ANDed as row blocks and the boxes summed along
        the outer axis (no per-row reductions)."""
        w, y = self._args(w, y)
        n, K = w.shape[0], len(self.boxes)
        wt = np.ascontiguousarray(w.T)
        d = np.subtract(y.T, self.center[:, None])
        P = np.empty((3, n))                              # (y - center) x w
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            np.multiply(d[j], wt[k], out=P[i])
            P[i] -= d[k] * wt[j]
        aw = np.abs(wt)
        sat_c, sat_h = self._sat_c.T, self._sat_h.T       # (3K, 3)
        out = np.empty(n, np.int64)
        step = max(1, _COUNT_CHUNK_ELEMS // (3 * K))
        for s0 in range(0, n, step):
            sl = slice(s0, s0 + step)
            G = sat_c @ wt[:, sl]                         # (3K, m): (c x w)_i per box
            B = sat_h @ aw[:, sl]                         # |w_k| h_j + |w_j| h_k
            m = G.shape[1]
            G3 = G.reshape(3, K, m)
            G3 -= P[:, None, sl]
            np.abs(G, out=G)
            le = G <= B
            inside = le[:K] & le[K:2 * K]
            inside &= le[2 * K:]
            out[sl] = (np.add.reduce(inside.view(np.uint8), axis=0, dtype=np.uint16) if K > 1
                       else inside[0])
        return out

    def sample(self, w, u):
        w, u = self._args(w, u, pair_ok=True)
        y = self._slide(w, self._face_points(w, u))
        return y, self.count(w, y) / self.area(w)

    def pdf(self, w, y):
        w, y = self._args(w, y)
        return self.count(w, y) / self.area(w)


class HullRegion(_FaceRegion):
    """HULL: the exact projection of the scene box, a hexagon of area
    ``A(w) = |wx| Sy Sz + |wy| Sx Sz + |wz| Sx Sy`` (DESIGN.md sec. 4).
    Sampled exactly: face ``i`` with probability ``|w_i| F_i / A(w)``, a
    uniform point on the face with normal ``sign(w_i) e_i``, slid onto the
    origin plane; ``p(y|w) = 1 / A(w)`` on the hexagon, 0 off it.
    """

    kind = "HULL"

    def sample(self, w, u):
        w, u = self._args(w, u, pair_ok=True)
        y = self._slide(w, self._face_points(w, u))
        return y, 1.0 / self.area(w)         # c(y) = 1 on the hexagon


class BoxesRegion(_FaceRegion):
    """BOXES: the union of the projections of K boxes (per object or per
    cluster).  Box k is chosen with probability ``A_k(w) / sum_j A_j(w)`` and
    sampled as HULL; ``p(y|w) = c(y) / sum_j A_j(w)`` with ``c(y)`` the number
    of boxes the line through ``y`` crosses (``count``).  The box only
    chooses the line: the origin is slid past the *whole* scene box, so
    occluders outside box k on the light's side are not skipped.
    ``area(w)`` is the normaliser ``sum_j A_j(w)`` (not the union's area).
    """

    kind = "BOXES"


_CLASSES = {"DISK": DiskRegion, "RECT": RectRegion, "HULL": HullRegion,
            "BOXES": BoxesRegion}


def make_region(kind, scene_box, object_boxes=None, margin_frac=1e-3):
    """Build the plane region ``kind`` ('DISK', 'RECT', 'HULL', 'BOXES').

    scene_box: (2, 3) [min, max] of the scene.  object_boxes: (K, 2, 3), used
    by BOXES only (a BOXES region without object boxes uses the scene box,
    i.e. it is HULL).  Boxes are padded so no side is shorter than
    ``PAD_FRAC`` times the scene size; ``margin_frac`` times the padded box
    diagonal is the clearance of the ray origins in front of the scene box.
    Raises ValueError for an unknown kind or a non-finite or inverted box.
    """
    if kind not in _CLASSES:
        raise ValueError(f"unknown plane region {kind!r}; expected one of {KINDS}")
    if not margin_frac > 0.0:
        raise ValueError("margin_frac must be > 0")
    scene = _check_box(scene_box, "scene_box").reshape(2, 3)
    objs = None
    if kind == "BOXES" and object_boxes is not None:
        objs = _check_box(object_boxes, "object_boxes").reshape(-1, 2, 3)
        if len(objs) == 0:
            objs = None
    allb = scene[None] if objs is None else np.concatenate([scene[None], objs])
    outer = np.stack([allb[:, 0].min(axis=0), allb[:, 1].max(axis=0)])
    scale = float(np.max(outer[1] - outer[0]))
    if not scale > 0.0:
        scale = max(1.0, float(np.max(np.abs(outer))))
    pad = max(PAD_FRAC * scale, 1e-12 * float(np.max(np.abs(outer))))
    if objs is None:
        outer = _pad(outer, pad)
        boxes = outer[None]
    else:
        # pad first, then take the union, so the outer box holds every
        # padded object box (a flat object on the scene's boundary grows)
        boxes = _pad(objs, pad)
        allb = np.concatenate([_pad(scene, pad)[None], boxes])
        outer = np.stack([allb[:, 0].min(axis=0), allb[:, 1].max(axis=0)])
    return _CLASSES[kind](outer, boxes, scale, margin_frac)
