"""The Embree scene: batched, thread-safe ray queries and surface records.

``embreex`` releases the GIL inside ``EmbreeScene.run``, so worker threads
query one committed scene concurrently.

Self-intersection (DESIGN.md sec. 5: embreex starts rays at tnear = 0) is
handled twice over:
- ``spawn`` moves the origin off the surface along the geometric normal, on
  the side the ray leaves towards, by a few float32 ulps of the position;
- queries take ``skip``, the triangle the ray leaves: a straight ray leaving
  a plane cannot meet that plane again, so a hit on it is round-off and the
  ray is continued past it.  This keeps offsets tiny even on huge
  triangles, where Embree's own round-off grows with the vertex magnitudes,
  so contact shadows survive in scenes with enormous bounds.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from .scene_data import SceneData

_MISS_T = 1e30
SKIP_ROUNDS = 2     # self-hits stepped over per query


def _aos32(x):
    """(n, 3) float32 C array of the (3, n) lanes x: row by row (a strided
    write per component is several times faster than a transposing copy)."""
    out = np.empty((x.shape[1], 3), np.float32)
    out[:, 0] = x[0]
    out[:, 1] = x[1]
    out[:, 2] = x[2]
    return out


class Hits:
    """Result of an intersection batch (only the hit lanes are meaningful)."""
    __slots__ = ("hit", "t", "prim", "u", "v")

    def __init__(self, hit, t, prim, u, v):
        self.hit, self.t, self.prim, self.u, self.v = hit, t, prim, u, v


_NORMAL_BLOCK = 1 << 16      # prims per block of the normal table's fill
# From this many triangles on, the hit tables are kept a triangle per row
# ((T, 9) positions, (T, 12) normals): a hit's gathers then read 2 + 1 cache
# lines, not one per table row (21), and the tables are far beyond the cache.
# Below, a table row per lane row gathers faster (the tables stay in cache
# and no transpose follows).  ``bench/bench_surface.py``.
AOS_PRIMS = 1 << 18


class Accel:
    def __init__(self, scene: SceneData):
        self.warnings = []
        V = np.asarray(scene.vertices, np.float64)
        F = np.asarray(scene.triangles, np.int64)
        T = len(F)
        # p0, e1, e2 of every triangle, straight into the (9, n) lane table
        # ((n, 3) views of it); one pass each, no (T, 3, 3) corner copies (1M
        # triangles, Accel() in a fresh process: 1.5 s, was 5.4 s, mostly the
        # first touches of the copies' fresh memory)
        # ``rows(table)``: the (rows, T) view of a table in either layout
        aos = T >= AOS_PRIMS
        rows = (lambda t: t.T) if aos else (lambda t: t)
        pos = np.empty((T, 9)) if aos else np.empty((9, T))
        p0, e1, e2 = (rows(pos)[k:k + 3].T for k in (0, 3, 6))
        if T:
            np.take(V, F[:, 0], axis=0, out=p0)
            np.subtract(np.take(V, F[:, 1], axis=0), p0, out=e1)
            np.subtract(np.take(V, F[:, 2], axis=0), p0, out=e2)
        with np.errstate(invalid="ignore", over="ignore"):   # non-finite input: dropped below
            ng = np.cross(e1, e2)
            sq = ng * ng
            area2 = np.sqrt(sq[:, 0] + sq[:, 1] + sq[:, 2])
        del sq
        # Guard the core against what the exporter should already have dropped.
        keep = (area2 > 0) & np.isfinite(area2)
        if T and not np.isfinite(V).all():                 # (area2 is then NaN or inf too)
            keep &= np.isfinite(V).all(axis=1)[F].all(axis=1)
        dropped = int(T - np.count_nonzero(keep))
        if dropped:
            self.warnings.append(f"{dropped} degenerate or non-finite triangles ignored.")
            F, ng, area2 = F[keep], ng[keep], area2[keep]
            pos = pos[keep] if aos else pos[:, keep]
            p0, e1, e2 = (rows(pos)[k:k + 3].T for k in (0, 3, 6))
        self.index = np.nonzero(keep)[0]                       # Embree prim -> scene triangle
        self._aos = aos
        self._pos_rows, self.p0, self.e1, self.e2 = pos, p0, e1, e2
        ng /= np.maximum(area2, 1e-300)[:, None]
        self.ng = ng
        # The corner normals: the scene's own array is kept (a worker keeps its
        # geometry copy anyway), the float64 (n, 3, 3) ``ns`` of ``surface``
        # built on first use; the lane kernels read the float32 table below,
        # filled a block at a time (1M triangles: no 72 MB float64 copy held,
        # nor its first-touch cost in a fresh worker).
        self._normals_in = np.asarray(scene.normals)
        self._normals_idx = self.index if dropped else None
        self._ns = None
        self.set_uvs(getattr(scene, "uvs", None), len(keep))
        self.material = np.asarray(scene.material, np.int64)[keep]
        self.object_id = np.asarray(scene.object_id, np.int64)[keep]
        self.num_prims = len(F)
        lo, hi = np.zeros(3), np.zeros(3)
        if len(F):                                   # the corners p0, p0 + e1, p0 + e2
            c = p0 + e1
            lo, hi = np.minimum(p0.min(axis=0), c.min(axis=0)), np.maximum(p0.max(axis=0), c.max(axis=0))
            np.add(p0, e2, out=c)
            lo, hi = np.minimum(lo, c.min(axis=0)), np.maximum(hi, c.max(axis=0))
            del c
        self.box = np.stack([lo, hi])
        self.extent = float(max(np.max(hi - lo), 1e-6))
        # Absolute floor of the spawn offset: float32 resolution of the scene's size.
        self.eps = 1e-7 * max(self.extent, float(np.max(np.abs(self.box))) if len(F) else 1.0)
        self._scene = None
        if len(F):
            from embreex import rtcore_scene, mesh_construction
            self._scene = rtcore_scene.EmbreeScene()
            verts = np.ascontiguousarray(scene.vertices, np.float32)    # (no copy if float32)
            mesh_construction.TriangleMesh(self._scene, verts, np.ascontiguousarray(F, np.int32))
        self._lock = threading.Lock()
        self.embree_seconds = 0.0
        self.rays = 0
        # Lane tables for the (3, n) kernels: one gather per hit for the
        # position (float64: p0, e1, e2 as 9 rows) and one for the normals
        # (float32: ng and the three corner normals as 12 rows).
        # (filled a block at a time, no float64 block)
        self._nrm_rows = np.empty((len(F), 12) if aos else (12, len(F)), np.float32)
        nrm = rows(self._nrm_rows)
        nrm[0:3] = self.ng.T
        for b0 in range(0, len(F), _NORMAL_BLOCK):
            b1 = min(len(F), b0 + _NORMAL_BLOCK)
            nrm[3:12, b0:b1] = self._shading_normals(b0, b1).reshape(-1, 9).T
        self._eps32 = float(self.eps)

    def _shading_normals(self, b0, b1):
        """float64 (m, 3, 3) corner normals of prims b0..b1: the scene's, with
        the geometric normal for a zero, tiny or non-finite one."""
        N, idx = self._normals_in, self._normals_idx
        if not len(N):
            return np.repeat(self.ng[b0:b1, None, :], 3, axis=1)
        ns = (N.take(idx[b0:b1], axis=0) if idx is not None else N[b0:b1]).astype(np.float64)
        n2 = np.einsum("ijk,ijk->ij", ns, ns)
        bad = ~np.isfinite(ns).all(axis=2) | ~(n2 >= 1e-24)
        if bad.any():
            ns[bad] = np.broadcast_to(self.ng[b0:b1, None, :], ns.shape)[bad]
        return ns

    @property
    def ns(self):
        """float64 (n, 3, 3) corner normals (``surface``; built on first use)."""
        if self._ns is None:
            self._ns = self._shading_normals(0, self.num_prims)
        return self._ns

    @ns.setter
    def ns(self, value):
        self._ns = value

    def commit(self):
        """Build the BVH now (embreex builds it lazily on the first query)."""
        if self._scene is not None:
            self.intersect(self.p0[:1] + 1.0, np.array([[0.0, 0.0, 1.0]]))

    def _account(self, dt, n):
        with self._lock:
            self.embree_seconds += dt
            self.rays += n

    def _run(self, o, d, **kw):
        t0 = time.perf_counter()
        r = self._scene.run(np.ascontiguousarray(o, np.float32),
                            np.ascontiguousarray(d, np.float32), **kw)
        self._account(time.perf_counter() - t0, len(o))
        return r

    def intersect(self, o: np.ndarray, d: np.ndarray, skip=None) -> Hits:
        """Closest hits; ``skip`` (n,) is the triangle each ray leaves, or None.

        ``t`` is measured from ``o`` also when a self-hit was stepped over.
        """
        n = len(o)
        if self._scene is None or n == 0:
            z = np.zeros(n)
            return Hits(np.zeros(n, bool), z + _MISS_T, np.zeros(n, np.int64), z, z)
        r = self._run(o, d, output=True)
        prim = r["primID"].astype(np.int64)
        t = r["tfar"].astype(np.float64)
        u = r["u"].astype(np.float64)
        v = r["v"].astype(np.float64)
        if skip is not None:
            for _ in range(SKIP_ROUNDS):
                again = np.nonzero((prim >= 0) & (prim == skip))[0]
                if not len(again):
                    break
                step = t[again] + self.eps + 1e-6 * np.abs(o[again]).max(axis=1)
                r2 = self._run(o[again] + d[again] * step[:, None], d[again], output=True)
                p2 = r2["primID"].astype(np.int64)
                prim[again] = p2
                t[again] = np.where(p2 >= 0, step + r2["tfar"], _MISS_T)
                u[again] = r2["u"]
                v[again] = r2["v"]
        hit = prim >= 0
        return Hits(hit, np.where(hit, t, _MISS_T), np.where(hit, prim, 0), u, v)

    def occluded(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray, skip=None) -> np.ndarray:
        """Is anything closer than ``tmax`` along each ray?  (``skip`` as in intersect.)"""
        n = len(o)
        if self._scene is None or n == 0:
            return np.zeros(n, bool)
        if skip is not None:
            h = self.intersect(o, d, skip)
            return h.hit & (h.t < tmax)
        r = self._run(o, d, dists=np.ascontiguousarray(np.minimum(tmax, 1e37), np.float32),
                      query="OCCLUDED")
        return r != -1

    def surface(self, h: Hits, idx=None):
        """Position, unit geometric normal, unit shading normal, material id."""
        # take(axis=0) gathers rows several times faster than fancy indexing, and the
        # products go into the gathered buffers (out=): fewer passes over memory.
        prim = h.prim if idx is None else np.take(h.prim, idx)
        u = (h.u if idx is None else np.take(h.u, idx))[:, None]
        v = (h.v if idx is None else np.take(h.v, idx))[:, None]
        p = np.take(self.p0, prim, axis=0)
        e = np.take(self.e1, prim, axis=0)
        p += np.multiply(e, u, out=e)
        e = np.take(self.e2, prim, axis=0)
        p += np.multiply(e, v, out=e)
        nc = np.take(self.ns, prim, axis=0)                   # (n, 3 corners, 3)
        ns = np.multiply(nc[:, 0], 1.0 - u - v)
        ns += np.multiply(nc[:, 1], u, out=nc[:, 1])
        ns += np.multiply(nc[:, 2], v, out=nc[:, 2])
        ln = np.sqrt(np.einsum("ij,ij->i", ns, ns))
        ng = np.take(self.ng, prim, axis=0)
        # normalized in place; the rare degenerate rows (zero or NaN length)
        # take the geometric normal afterwards (no (n, 3) where)
        ns /= np.maximum(ln, 1e-300)[:, None]
        bad = np.flatnonzero(~(ln > 1e-12))
        if len(bad):
            ns[bad] = ng[bad]
        return p, ng, ns, np.take(self.material, prim)

    # -- (3, n) lanes: positions float64, directions and normals float32 -------
    def intersect3(self, o: np.ndarray, d: np.ndarray, skip=None):
        """Closest hits of rays o (3, n) float64 (or (3,) for a shared origin)
        along d (3, n) float32: (prim (n,) int64, -1 on a miss; u, v (n,)
        float32 barycentrics).  ``skip`` as in ``intersect``."""
        n = d.shape[1]
        if self._scene is None or n == 0:
            return np.full(n, -1, np.int64), np.zeros(n, np.float32), np.zeros(n, np.float32)
        if type(self).intersect is not _PLAIN_INTERSECT:      # replaced (a test's probe): use it
            oo = np.broadcast_to(o[:, None], (3, n)) if o.ndim == 1 else o
            h = self.intersect(np.ascontiguousarray(oo.T), d.T.astype(np.float64), skip)
            return (np.where(h.hit, h.prim, -1), h.u.astype(np.float32),
                    h.v.astype(np.float32))
        d32 = _aos32(d)
        o32 = np.repeat(o.astype(np.float32)[None, :], n, axis=0) if o.ndim == 1 else _aos32(o)
        t0 = time.perf_counter()
        r = self._scene.run(o32, d32, output=True)
        self._account(time.perf_counter() - t0, n)
        prim = r["primID"].astype(np.int64)
        u, v = r["u"], r["v"]
        if skip is not None:
            t = None
            for _ in range(SKIP_ROUNDS):
                again = np.nonzero(prim == skip)[0]
                if not len(again):
                    break
                if t is None:
                    t = r["tfar"].astype(np.float64)
                oa = (np.broadcast_to(o[:, None], (3, n)) if o.ndim == 1 else o).take(again, axis=1).T
                da = d32.take(again, axis=0).astype(np.float64)
                step = t[again] + self.eps + 1e-6 * np.abs(oa).max(axis=1)
                r2 = self._run(oa + da * step[:, None], da, output=True)
                p2 = r2["primID"].astype(np.int64)
                prim[again] = p2
                u[again] = r2["u"]
                v[again] = r2["v"]
                t[again] = step + r2["tfar"]
        return prim, u, v                  # Embree's primID is -1 on a miss

    def occluded3(self, o: np.ndarray, d: np.ndarray, skip) -> np.ndarray:
        """Is anything along each ray (to infinity)?  o (3, n) float64, d (3, n)
        float32, ``skip`` the triangle each ray leaves (as ``occluded``): an
        occlusion query first, then the closest hit with the skip only for the
        rays it reports blocked (a hit on the skipped triangle is round-off)."""
        n = d.shape[1]
        if self._scene is None or n == 0:
            return np.zeros(n, bool)
        if type(self).intersect is not _PLAIN_INTERSECT:      # replaced (a test's probe): use it
            return self.occluded(np.ascontiguousarray(o.T), d.T.astype(np.float64),
                                 np.full(n, np.inf), skip)
        o32 = _aos32(o)
        d32 = _aos32(d)
        t0 = time.perf_counter()
        blocked = self._scene.run(o32, d32, dists=np.full(n, 1e37, np.float32),
                                  query="OCCLUDED") != -1
        self._account(time.perf_counter() - t0, n)
        b = np.nonzero(blocked)[0]
        if len(b) and skip is not None:
            prim, _, _ = self.intersect3(o.take(b, axis=1), d.take(b, axis=1), skip.take(b))
            blocked[b] = prim >= 0
        return blocked

    def occluded3_tmax(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray, skip) -> np.ndarray:
        """``occluded`` (anything closer than ``tmax``) for lanes: o (3, n)
        float64, d (3, n) float32, ``skip`` the triangle each ray leaves.  An
        occlusion query up to ``tmax`` first; only the rays it reports blocked
        are traced again, to their closest hit past the skipped triangle."""
        n = d.shape[1]
        if self._scene is None or n == 0:
            return np.zeros(n, bool)
        if type(self).intersect is not _PLAIN_INTERSECT:      # replaced (a test's probe): use it
            return self.occluded(np.ascontiguousarray(o.T), d.T.astype(np.float64), tmax, skip)
        o32 = _aos32(o)
        d32 = _aos32(d)
        t0 = time.perf_counter()
        blocked = self._scene.run(o32, d32, dists=np.minimum(tmax, 1e37).astype(np.float32),
                                  query="OCCLUDED") != -1
        self._account(time.perf_counter() - t0, n)
        b = np.nonzero(blocked)[0]
        if len(b) and skip is not None:
            h = self.intersect(np.ascontiguousarray(o.take(b, axis=1).T),
                               d32.take(b, axis=0).astype(np.float64), skip.take(b))
            blocked[b] = h.hit & (h.t < tmax.take(b))
        return blocked

    def surface3(self, prim: np.ndarray, u: np.ndarray, v: np.ndarray):
        """Hit records as lanes: position (3, n) float64, unit geometric and
        shading normals (3, n) float32, material id (n,).  Gathered three
        table rows at a time into reused buffers (``take(out=)``), so no
        (9, n) or (12, n) block is alive at once: a smaller working set; on
        a large mesh (``AOS_PRIMS``) a table row per hit, transposed into
        lanes once."""
        n = len(prim)
        if self._aos:
            # a row per hit, transposed into lanes once; every part below is
            # a view of those lanes (the same sums, bit for bit)
            g = np.ascontiguousarray(self._pos_rows.take(prim, axis=0, mode="clip").T)
            h = np.ascontiguousarray(self._nrm_rows.take(prim, axis=0, mode="clip").T)

            def pos(k, out):
                return g[k:k + 3]

            def nrm(k, out):
                return h[k:k + 3]
        else:
            def pos(k, out):
                return self._pos_rows[k:k + 3].take(prim, axis=1, out=out, mode="clip")

            def nrm(k, out):
                return self._nrm_rows[k:k + 3].take(prim, axis=1, out=out, mode="clip")
        p = pos(0, np.empty((3, n)))
        e = pos(3, np.empty((3, n)))
        e *= u
        p += e
        e = pos(6, e)
        e *= v
        p += e
        ng = nrm(0, np.empty((3, n), np.float32))
        w = np.float32(1.0) - u
        w -= v
        ns = nrm(3, np.empty((3, n), np.float32))
        ns *= w
        c = nrm(6, np.empty((3, n), np.float32))
        c *= u
        ns += c
        c = nrm(9, c)
        c *= v
        ns += c
        ln = ns[0] * ns[0]
        ln += ns[1] * ns[1]
        ln += ns[2] * ns[2]
        np.sqrt(ln, out=ln)
        good = ln > 1e-12
        ns /= np.where(good, ln, np.float32(1.0))
        if not good.all():
            bad = np.nonzero(~good)[0]
            ns[:, bad] = ng[:, bad]
        return p, ng, ns, self.material.take(prim)

    def uv3(self, prim, u, v):
        """(2, n) float64 UV at the hits (zeros without UVs)."""
        if self.uvs is None:
            return np.zeros((2, len(prim)))
        c = self.uvs.take(prim, axis=0)                       # (n, 3, 2)
        u = u.astype(np.float64)[:, None]
        v = v.astype(np.float64)[:, None]
        return ((1.0 - u - v) * c[:, 0] + u * c[:, 1] + v * c[:, 2]).T

    def spawn3(self, p: np.ndarray, ng: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``spawn`` for lanes: p (3, n) float64, ng and d (3, n) float32."""
        c = d[0] * ng[0]
        c += d[1] * ng[1]
        c += d[2] * ng[2]
        a = np.abs(p)
        scale = np.maximum(np.maximum(a[0], a[1]), a[2])
        scale *= 4e-7
        scale += self.eps
        scale *= 1.0 - 2.0 * (c < 0)      # -scale where d leaves below ng (not np.where,
        o = ng * scale                     # which branches per element: bsdf._sign3)
        o += p
        return o

    def set_uvs(self, uvs, num_triangles):
        """Per-corner UVs (T, 3, 2) of the scene's triangles, or None.  Not part
        of the BVH: a worker that keeps its BVH across renders sets each
        render's UVs here."""
        self.uvs = (np.asarray(uvs, np.float64)[self.index]
                    if uvs is not None and len(uvs) == num_triangles else None)

    def uv(self, h: Hits, idx=None) -> np.ndarray:
        """(n, 2) UV at the hits, interpolated from the corners by the barycentrics
        (zeros when the scene has no UVs)."""
        prim = h.prim if idx is None else h.prim[idx]
        if self.uvs is None:
            return np.zeros((len(prim), 2))
        u = (h.u if idx is None else h.u[idx])[:, None]
        v = (h.v if idx is None else h.v[idx])[:, None]
        c = self.uvs[prim]
        return (1.0 - u - v) * c[:, 0] + u * c[:, 1] + v * c[:, 2]

    def spawn(self, p: np.ndarray, ng: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray origin just off the surface on the side that d leaves towards:
        p + ng side (eps + 4e-7 max |p_k|), side = sign(d.ng) with 0 -> +1.
        The side's zeros are fixed by adding the mask (no ``where``), the
        row maximum is two ``maximum`` of columns (no short-axis reduction)."""
        x = d[:, 0] * ng[:, 0]
        x += d[:, 1] * ng[:, 1]
        x += d[:, 2] * ng[:, 2]
        side = np.sign(x)
        side += side == 0                      # sign 0 -> 1 (NaN stays NaN)
        a = np.abs(p)
        m = np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])
        m *= 4e-7
        m += self.eps
        side *= m
        out = np.multiply(ng, side[:, None])
        out += p
        return out


_PLAIN_INTERSECT = Accel.intersect
