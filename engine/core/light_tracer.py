"""LIGHT mode: light paths from the environment by plane sampling (t = 1).

1. Sample a direction w ~ p(w) (UNIFORM, LUMINANCE or PRODUCT).
2. Sample a start point y on the plane region P(w) (DISK, RECT, HULL, BOXES),
   p(y|w) per unit perpendicular area; the ray is (y, -w) and its flux is
   beta0 = L_env(w) / (p(w) p(y|w))               (seed, Eq. 4).
3. Trace through the scene with Russian roulette; at every non-delta vertex
   connect to the pinhole (DESIGN.md sec. 5; glossy vertices connect too):
   I_j += beta f* |wc.n| / (d^2 A_pix cos^3 theta_c) / N,
   with the adjoint BSDF f* for shading normals (Veach 1997, sec. 5.3).

Sun lamps (``lights.py``): photons are split between the world and the suns
by the power each sends through the region; a sun's photon takes a direction
in its cone (or its one direction), then y ~ p(y|w) on the same region, and
the split's probability multiplies its pdf.

The camera half of the image (E S* L and E S+ D...) is traced by
``path_tracer.trace_camera_paths(first_diffuse_ends=True)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import bsdf, plane
from . import sampler as smp
from .texture import surface_color3
from .path_tracer import RR_START, _sort_by_kind, _tables
from .environment import lanes_env, lanes_sampler, luminance, sampled_radiance3
from .lights import EmissionSplit
from .scene_data import NON_DELTA
from .smallmat import sum_rows


LOW_SHARE = 1e-3    # warn when fewer light paths than this share reach the camera ...
LOW_SHARE_MIN_PATHS = 4096     # ... out of at least this many
VIEW_PROBE = 64     # at most VIEW_PROBE^2 pixel-centre rays find what the light tracer covers
MAX_BOXES = 32      # BOXES tests every photon's line against each box: keep K small
EMISSION_LAYOUT = "4D"   # "4D": point and direction from one Sobol draw; "PAIRS": padded pairs
F32 = np.float32
FLUX32_MAX = 1e30    # float32 flux lanes below this emitted flux (room for the BSDF weights)


def cluster_boxes(boxes: np.ndarray, k: int) -> np.ndarray:
    """Merge (K, 2, 3) boxes into at most k by median splits of their centres.

    The cluster box is the union of its members, so the union of the result
    still covers every object (BOXES stays unbiased); only looser.
    """
    groups = [np.arange(len(boxes))]
    while len(groups) < k:
        i = max(range(len(groups)), key=lambda j: len(groups[j]))
        if len(groups[i]) < 2:
            break
        g = groups.pop(i)
        c = boxes[g].mean(axis=1)
        axis = int(np.argmax(np.ptp(c, axis=0)))
        order = g[np.argsort(c[:, axis], kind="stable")]
        half = len(order) // 2
        groups += [order[:half], order[half:]]
    return np.stack([np.stack([boxes[g, 0].min(axis=0), boxes[g, 1].max(axis=0)]) for g in groups])


def connection_f(kind, color, alpha, wo, wi, ng, ns, mode=bsdf.IMPORTANCE):
    """``bsdf.eval_terms``' f |cos| for the non-delta kinds, without its two
    pdfs (a camera connection of LIGHT has no MIS weight); returns
    (f, None, None) so it stands in for eval_terms (tests wrap either).
    Lanes of one kind (the common case) skip the masks."""
    diffuse = kind == bsdf.DIFFUSE
    nd = int(np.count_nonzero(diffuse))
    if nd == len(kind):
        return bsdf.diffuse_eval(color, wo, wi, ng, ns, mode), None, None
    f = np.zeros((len(kind), 3))
    if nd:
        m = np.nonzero(diffuse)[0]
        f[m] = bsdf.diffuse_eval(*(np.take(a, m, axis=0) for a in (color, wo, wi, ng, ns)), mode)
    m = np.nonzero(kind == bsdf.GLOSSY)[0]
    if len(m):
        f[m] = bsdf.glossy_terms(*(np.take(a, m, axis=0) for a in (color, alpha, wo, wi, ng, ns)),
                                 mode)[0]
    return f, None, None


def max3(a):
    """Row maxima of an (n, 3) array.  ``a.max(axis=1)`` reduces each short
    row on its own (about 60x slower for n = 10^4 on numpy 1.26); two
    ``np.maximum`` over the columns give the same values (NaN propagates)."""
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def finite_rows(a):
    """Rows of an (n, 3) array with no NaN or Inf (a row sum is non-finite
    when any entry is; finite rows whose sum overflows, beyond 1e308, count
    as non-finite too).  Replaces ``isfinite(a).all(axis=1)``."""
    with np.errstate(invalid="ignore", over="ignore"):      # inf - inf: NaN, as wanted
        return np.isfinite(sum_rows(a))                      # (no BLAS: smallmat.py)


def dot3(a, b):
    """Row dot products of two (n, 3) arrays: one multiply and the three
    columns summed (``smallmat.sum_rows``: no BLAS)."""
    return sum_rows(np.multiply(a, b))


def bin_rgb(px, val, npix):
    """(npix, C) sums of the (m, C) values ``val`` (C = 3: RGB) by pixel
    ``px``: one bincount over the flat (pixel, column) index."""
    C = val.shape[1]
    key = (px[:, None] * C + np.arange(C)).ravel()
    return np.bincount(key, weights=val.ravel(), minlength=C * npix).reshape(npix, C)


# add_rgb bins through the distinct lanes when there are this many times fewer
# values than lanes (bench/bench_binning.py, 76.8k lanes: 500 values 0.04
# against 0.20 ms, 2000 0.11 against 0.23 ms, 5000 even)
ADD_UNIQUE_BELOW = 16


def _add_bins(idx, n):
    """(u, bins, k) for adding values at lanes ``idx`` of n: the lanes
    themselves (u None, k = n), or, when the values are few, the distinct
    lanes u and each value's place among them (k = len(u))."""
    if len(idx) * ADD_UNIQUE_BELOW >= n:
        return None, idx, n
    u, inv = np.unique(idx, return_inverse=True)
    return u, inv.reshape(-1), len(u)


def add_rgb(out, idx, val):
    """``out += bin_rgb(idx, val, len(out))`` with the same sums (each
    lane's values added in their order, then to ``out``): through the
    distinct lanes when the values are few, not a bincount as long as out.
    (n, C) ``out`` and (m, C) ``val``, any C (RGB, the pilot's candidates)."""
    u, bins, k = _add_bins(idx, len(out))
    if u is None:
        out += bin_rgb(bins, val, k)
    else:
        out[u] += bin_rgb(bins, val, k)


def add_rgb3(out, idx, val):
    """``add_rgb`` on channel rows: (C, n) ``out``, (C, m) ``val``; each
    (channel, lane) cell sums the same values in the same order as
    ``add_rgb`` on the transposed arrays (one bincount over the flat
    (channel, lane) index)."""
    C, n = out.shape
    u, bins, k = _add_bins(idx, n)
    key = (np.arange(C)[:, None] * k + bins).ravel()
    sums = np.bincount(key, weights=np.asarray(val, np.float64).ravel(),
                       minlength=C * k).reshape(C, k)
    if u is None:
        out += sums
    else:
        out[:, u] += sums


# Splats binned straight to rows when they are this many times fewer than the
# frame's pixels: a sort of the splats' pixels against a frame-sized image
# (1920x1080: 3-18 ms against 86-118 ms for 50-200k splats; 320x240: the image
# costs 3 ms, the sort of 200k splats 17 ms)
ROWS_BELOW = 4


def splat_rows(px, val, npix):
    """``(pixels, rows)`` where the (m, 3) values ``val`` sum by pixel ``px``
    to a nonzero row, ascending, or None where the frame-sized image is the
    cheaper way (many splats on a small image).  The rows are the image's
    rows bit for bit: bincount adds each pixel's values in the same order."""
    if len(px) * ROWS_BELOW >= npix:
        return None
    pix, inv = np.unique(px, return_inverse=True)
    rows = bin_rgb(inv.reshape(-1), val, len(pix))
    keep = np.flatnonzero(rows.any(axis=1))
    if len(keep) < len(pix):
        pix, rows = pix.take(keep), rows.take(keep, axis=0)
    return pix, rows


def splat_fields(px, val, npix, rows=False):
    """A batch's summed splats as the fields of its result (``LightBatch``,
    ``bidir.BidirBatch``): ``image``, the (npix, 3) sums of the (m, 3) values
    ``val`` by pixel ``px``; or, asked for ``rows`` where ``splat_rows`` finds
    them cheaper, ``image_pix`` and ``image_rows`` (``image`` None).  ``px``
    None: the batch has no splats."""
    if px is None:
        if rows:
            return dict(image=None, image_pix=np.zeros(0, np.int64), image_rows=np.zeros((0, 3)))
        return dict(image=np.zeros((npix, 3)))
    sparse = splat_rows(px, val, npix) if rows else None
    if sparse is None:
        return dict(image=bin_rgb(px, val, npix))
    return dict(image=None, image_pix=sparse[0], image_rows=sparse[1])


@dataclass
class LightBatch:
    image: np.ndarray          # (pixels, 3) summed splats (divide by N later)
    paths: int                 # light paths emitted
    hit_scene: int             # paths whose first ray hit a surface
    reached_camera: int        # paths with at least one unoccluded splat
    splats: int
    splat_sum: float           # sum of splat luminances (before / N)
    splat_max: float
    nonfinite: int = 0         # splats dropped because they were NaN or Inf (not in splats)
    image_pix: np.ndarray = None           # the image as rows (renderer.sparse_splats)
    image_rows: np.ndarray = None


class LightTracer:
    def __init__(self, ctx):
        self.ctx = ctx
        s = ctx.settings
        accel = ctx.accel
        obj_boxes = self._object_boxes(accel)
        self.region = plane.make_region(s.plane_domain, accel.box, obj_boxes)
        self.directions = ctx.env.sampler(s.direction_sampling, area=self.region.area)
        self.emission = EMISSION_LAYOUT
        # The BSDF as this tracer calls it; tests replace these on one instance
        # to build a deliberately wrong light tracer without touching PATH.
        self.bsdf_eval = connection_f               # camera connections (f; pdfs not needed)
        self.bsdf_sample = bsdf.sample              # path continuation
        # Sun lamps: photons split between the world and the suns by the power
        # each sends through the region (lights.EmissionSplit).  split_in_pdf:
        # the split's probability in the emission pdf (False only in the tests'
        # deliberately wrong variant).
        self.split = EmissionSplit(ctx.env, ctx.suns, self.region.area) if ctx.suns else None
        self.split_in_pdf = True
        self._non_delta = np.isin(ctx.mat_kind, NON_DELTA)     # per material
        self._totals = dict(paths=0, hit_scene=0, reached_camera=0, splats=0,
                            splat_sum=0.0, splat_max=0.0)
        self.diffuse_view_share = self._diffuse_view_share(ctx)

    @staticmethod
    def _diffuse_view_share(ctx) -> float:
        """Share of the image whose first camera vertex is diffuse: the part only
        the light tracer renders (DESIGN.md sec. 6), from pixel-centre rays on a
        grid of at most VIEW_PROBE x VIEW_PROBE pixels."""
        cam, accel = ctx.camera, ctx.accel
        if not accel.num_prims:
            return 0.0
        xs = np.unique(np.linspace(0, cam.width - 1, min(cam.width, VIEW_PROBE)).astype(int))
        ys = np.unique(np.linspace(0, cam.height - 1, min(cam.height, VIEW_PROBE)).astype(int))
        X, Y = np.meshgrid(xs + 0.5, ys + 0.5)
        o, d = cam.generate_rays(X.ravel(), Y.ravel())
        h = accel.intersect(o, d)
        if not h.hit.any():
            return 0.0
        kind = ctx.mat_kind[accel.material[h.prim[h.hit]]]
        return float(np.isin(kind, NON_DELTA).sum()) / len(d)

    @staticmethod
    def _object_boxes(accel):
        if not accel.num_prims:
            return accel.box[None]
        pts = np.stack([accel.p0, accel.p0 + accel.e1, accel.p0 + accel.e2], axis=1)
        lo, hi = pts.min(axis=1), pts.max(axis=1)
        ids, inv = np.unique(accel.object_id, return_inverse=True)
        K = len(ids)
        blo = np.full((K, 3), np.inf)
        bhi = np.full((K, 3), -np.inf)
        for a in range(3):
            np.minimum.at(blo[:, a], inv, lo[:, a])
            np.maximum.at(bhi[:, a], inv, hi[:, a])
        return cluster_boxes(np.stack([blo, bhi], axis=1), MAX_BOXES)

    # -- one batch ----------------------------------------------------------
    def trace(self, n: int, rng, rows: bool = False) -> LightBatch:
        """Trace ``n`` light paths; ``rng`` is a ``sampler.Stream`` over the
        photons (lane 0, index = photon number in the render) or a Generator.

        Lean lanes (issue 11), as the camera loop (path_tracer.py): the loop
        state is stored one row per component, (3, n) float32 for directions,
        normals, colours and the flux, float64 for positions only; after each
        intersection the hit lanes are sorted by material kind
        (``bsdf.KIND_ORDER``), so the non-delta vertices that connect to the
        camera are a prefix and the BSDF kernels run on slices.  Every live
        path has made the same number of bounces, so the depth is one Python
        int; camera connections evaluate only f (``bsdf.connect3``: LIGHT has
        no MIS); splats are binned once at the end, one ``bincount`` per
        channel.  A test's replacement of ``bsdf_eval`` / ``bsdf_sample``
        (the (n, 3) interface of ``connection_f`` / ``bsdf.sample``) is
        called through a converting view."""
        ctx = self.ctx
        rng = smp.as_stream(rng, n)
        accel, cam = ctx.accel, ctx.camera
        npix = cam.num_pixels
        max_vertices = ctx.settings.max_bounces + 1
        T = _tables(ctx)
        splat_pix, splat_val = [], []                # splats of all bounces, binned at the end

        # 1.-2. Emission: direction, then a point on the plane region.
        w3, p_w, Le, y, p_y = self._emit(rng, n)
        scale = p_w.astype(np.float64)
        scale *= p_y
        ok = (scale > 0) & (Le.max(axis=0) > 0)
        np.divide(1.0, scale, out=scale, where=ok)
        lane = np.nonzero(ok)[0]                     # emitted path index
        # Loop state, one column per live light path.
        beta = Le.take(lane, axis=1).astype(np.float64)
        beta *= scale.take(lane)                      # flux carried
        # float32 lanes unless the flux is beyond their range
        dt = F32 if not len(lane) or float(beta.max()) < FLUX32_MAX else np.float64
        beta = beta.astype(dt)
        tiny = np.finfo(dt).tiny
        o = y.take(lane, axis=1)                     # ray origin (3, m) float64
        d = np.negative(w3.take(lane, axis=1))       # ray direction (photon travels along -w)
        beta_ref = beta.max(axis=0)                  # emitted flux, for roulette
        np.maximum(beta_ref, tiny, out=beta_ref)
        depth = 0                                    # surface vertices so far (all lanes)
        prim = None                                  # triangle each ray leaves (None: the plane)
        reached = np.zeros(n, bool)
        hit_scene = 0
        nonfinite = 0                                # NaN/Inf splats, dropped before binning

        while len(lane):
            ctx.check_cancel()
            hp, hu, hv = accel.intersect3(o, d, prim)
            hit = hp >= 0
            idx, bounds = _sort_by_kind(hit, hp, T)
            if depth == 0:
                hit_scene = len(idx)
            if not len(idx):
                break
            depth += 1
            lane = lane.take(idx)
            d = d.take(idx, axis=1)
            beta = beta.take(idx, axis=1)
            beta_ref = beta_ref.take(idx)
            prim = hp.take(idx)
            hu = hu.take(idx)
            hv = hv.take(idx)
            p, ng, ns, mid = accel.surface3(prim, hu, hv)
            color = surface_color3(ctx, mid, lambda rows: accel.uv3(prim.take(rows), hu.take(rows),
                                                                     hv.take(rows)))
            wo = np.negative(d, out=d)               # towards the light (d is not used again)
            b0, b1, b2, b3, b4 = bounds
            alpha = T.alpha.take(mid) if b2 > b1 else None

            # 3. Connect the non-delta (diffuse, glossy) vertices, the prefix
            # [0, b2), to the camera: project first, so the BSDF is evaluated
            # only where the point is in the image and in front of the camera.
            if b2 > 0:
                pm = p[:, :b2] if b2 < len(lane) else p
                pix, inside, cos_c, dist, wc = cam.project3(pm)
                front = np.nonzero(inside & (cos_c > 0))[0]
                if len(front):
                    nd = int(np.searchsorted(front, b1))         # DIFFUSE lanes of front
                    t = lambda a: a.take(front, axis=1)          # noqa: E731
                    wcf = t(wc)
                    f = self._connect(mid.take(front), t(color),
                                      alpha.take(front) if alpha is not None else None,
                                      t(wo), wcf, t(ng), t(ns), nd)
                    live = np.nonzero(f.max(axis=0) > 0)[0]
                    if len(live):
                        mm = front.take(live)                    # into the lanes
                        wcl = wcf.take(live, axis=1)
                        origin = accel.spawn3(p.take(mm, axis=1), ng.take(mm, axis=1), wcl)
                        dm = dist.take(mm)
                        tmax = cam.connection_tmax3(origin, dm)
                        vis = np.nonzero(~accel.occluded3_tmax(origin, wcl, tmax,
                                                               prim.take(mm)))[0]
                        if len(vis):
                            fl = live.take(vis)                  # into f
                            sel = mm.take(vis)                   # into the lanes
                            # float64: the camera factor is unbounded near the lens
                            contrib = beta.take(sel, axis=1).astype(np.float64)
                            contrib *= f.take(fl, axis=1)
                            contrib *= cam.importance(dist.take(sel), cos_c.take(sel))
                            spix = pix.take(sel)
                            c = contrib[0] + contrib[1]
                            c += contrib[2]
                            fin = np.isfinite(c)
                            if not fin.all():                 # dropped, counted (film.py)
                                nonfinite += int(len(fin) - np.count_nonzero(fin))
                                keep = np.nonzero(fin)[0]
                                sel, spix = sel.take(keep), spix.take(keep)
                                contrib = contrib.take(keep, axis=1)
                            splat_pix.append(spix)
                            splat_val.append(contrib)
                            reached[lane.take(sel)] = True

            # 4. Continue the light path (adjoint BSDF sampling: direction
            # pair, lobe choice, roulette; only the columns this vertex uses).
            if depth >= max_vertices:
                break
            cols = 4 if depth >= RR_START else (3 if b4 > b3 else 2)
            u = rng.draw32(smp.bsdf_dims(depth), cols, lane)
            wi, weight, valid = self._sample(bounds, mid, color, alpha, wo, ng, ns, u)
            beta *= weight
            # 5. Russian roulette relative to the emitted flux.
            rel = beta.max(axis=0)
            survive = valid & (rel > 0)
            if depth >= RR_START:
                rel /= beta_ref
                q = np.minimum(rel, 0.95)
                survive &= u[3] < q
                beta /= np.where(q > 0, q, 1.0).astype(dt)
            sel = np.nonzero(survive)[0]
            if len(sel) < len(lane):
                lane, beta, beta_ref = lane.take(sel), beta.take(sel, axis=1), beta_ref.take(sel)
                d = wi.take(sel, axis=1)
                p, ng = p.take(sel, axis=1), ng.take(sel, axis=1)
                prim = prim.take(sel)
            else:
                d = wi
            o = accel.spawn3(p, ng, d)

        splats, splat_sum, splat_max = 0, 0.0, 0.0
        px = val = None
        if splat_pix:
            px = np.concatenate(splat_pix)
            val = np.concatenate(splat_val, axis=1)
            lum = luminance(val.T)                   # (no BLAS: smallmat.py)
            splats, splat_sum, splat_max = len(lum), float(lum.sum()), float(lum.max(initial=0.0))
            val = val.T
        return LightBatch(**splat_fields(px, val, npix, rows), paths=n, hit_scene=hit_scene,
                          reached_camera=int(reached.sum()), splats=splats,
                          splat_sum=splat_sum, splat_max=splat_max, nonfinite=nonfinite)

    # The BSDF of the light paths on lanes: the lane kernels, or a test's
    # replacement of the (n, 3) hooks through a converting view.
    def _connect(self, mid, color, alpha, wo, wi, ng, ns, nd):
        if self.bsdf_eval is connection_f:
            return bsdf.connect3(color, alpha, wo, wi, ng, ns, nd)
        a = [np.ascontiguousarray(x.T, np.float64) for x in (color, wo, wi, ng, ns)]
        f, _, _ = self.bsdf_eval(np.take(self.ctx.mat_kind, mid), a[0],
                                 np.take(self.ctx.mat_alpha, mid), *a[1:], bsdf.IMPORTANCE)
        return np.ascontiguousarray(f.T)

    def _sample(self, bounds, mid, color, alpha, wo, ng, ns, u):
        T = _tables(self.ctx)
        if self.bsdf_sample is bsdf.sample:
            ior = T.ior.take(mid) if bounds[4] > bounds[3] else None
            wi, weight, _, valid = bsdf.sample3_importance(bounds, color, ior, alpha, wo, ng, ns, u)
            return wi, weight, valid
        ctx = self.ctx
        u4 = np.zeros((u.shape[1], 4))
        u4[:, :u.shape[0]] = u.T
        a = [np.ascontiguousarray(x.T, np.float64) for x in (color, wo, ng, ns)]
        wi, weight, _, _, valid = self.bsdf_sample(np.take(ctx.mat_kind, mid), a[0],
                                                   np.take(ctx.mat_ior, mid), *a[1:], u4,
                                                   bsdf.IMPORTANCE,
                                                   alpha=np.take(ctx.mat_alpha, mid))
        return np.ascontiguousarray(wi.T, F32), np.ascontiguousarray(weight.T), valid

    def _emit(self, rng, n):
        """(w (3, n) float32, p_w (n,), Le (3, n), y (3, n) float64, p_y (n,))
        of ``n`` photons: one 4D draw per photon, so the photons of a pass
        (and of all passes so far) are stratified jointly over the plane
        point and the direction (sampler.py): rows 0-1 are the plane point,
        with the BOXES box / HULL face chosen by row 0 and what is left of
        it reused in the face (plane._FaceRegion); rows 2-3 the direction.
        Sun lamps: the split picks each photon's light first
        (``EMISSION_LIGHT``), so the world's direction sampler runs on the
        world's photons only and the region is sampled once, for every
        photon, in its own direction (p_w includes the split's
        probability).  A delta sun: p_w = P_sun and Le its irradiance.
        The world's directions and radiance come from the lane kernels
        (``TableSampler.sample3`` and ``Environment.eval_ut3`` from the
        sampled (u, t)), with suns too; the region samples in float64."""
        rows = np.arange(n)
        if self.emission == "4D":
            u = rng.draw32(smp.EMISSION, 4, rows)
            u_pos, u_dir = u[0:2], u[2:4]
        else:                                      # two padded pairs
            u_dir = rng.draw32(smp.EMISSION, 2, rows)
            u_pos = rng.draw32(smp.EMISSION + 4, 2, rows)
        if self.split is None:
            w3, p_w, Le = self._world_directions(u_dir)
        else:
            w3, p_w, Le = self._sun_directions(rng, rows, u_dir)
        y, p_y = self.region.sample(w3.T.astype(np.float64), u_pos.T.astype(np.float64))
        return w3, p_w, Le, np.ascontiguousarray(y.T), p_y

    def _world_directions(self, u_dir):
        """(w (3, n) float32, p_w, Le (3, n)) of the world's photons from the
        (2, n) uniforms ``u_dir``."""
        env = self.ctx.env
        w3, p_w, uu, tt = lanes_sampler(self.directions).sample3(u_dir[0], u_dir[1])
        return w3, p_w, sampled_radiance3(lanes_env(env), w3, uu, tt)

    def _sun_directions(self, rng, rows, u_dir):
        """Directions of the photons the split gives to the world (its
        direction sampler's lane kernels, as without suns) and to each sun (a
        direction in its cone, or its one direction), from the (2, n)
        uniforms ``u_dir``: (w (3, n) float32, p_w = P_light p_light(w),
        Le (3, n))."""
        ctx = self.ctx
        n = len(rows)
        which = self.split.choose(rng.draw(smp.EMISSION_LIGHT, 1, rows)[:, 0])
        world = np.nonzero(which == 0)[0]
        w3 = np.zeros((3, n), F32)
        p_w = np.zeros(n)
        Le = np.zeros((3, n))              # float64: a sun's radiance may pass float32's range
        if len(world):
            ww, pw, Lw = self._world_directions(u_dir.take(world, axis=1))
            w3[:, world], p_w[world], Le[:, world] = ww, pw, Lw
        for k, sun in enumerate(ctx.suns):
            m = np.nonzero(which == k + 1)[0]
            if not len(m):
                continue
            wk, pk = sun.sample(u_dir.take(m, axis=1).T.astype(np.float64))
            w3[:, m], p_w[m] = wk.T, pk
            Le[:, m] = (np.asarray(sun.irradiance, np.float64)[:, None] if sun.delta
                        else sun.eval(wk).T)
        if self.split_in_pdf:
            p_w *= self.split.probs[which]
        return w3, p_w, Le

    # -- statistics ----------------------------------------------------------
    def record(self, b: LightBatch):
        t = self._totals
        t["paths"] += b.paths
        t["hit_scene"] += b.hit_scene
        t["reached_camera"] += b.reached_camera
        t["splats"] += b.splats
        t["splat_sum"] += b.splat_sum
        t["splat_max"] = max(t["splat_max"], b.splat_max)

    def warnings(self) -> list:
        """Say so when plane sampling wastes nearly every light path."""
        t = self._totals
        if t["hit_scene"] and not t["reached_camera"] and self.diffuse_view_share > 0:
            # However few paths were traced: this part of the image is black, not noisy.
            # (Paths that carried light hit the scene; a black world is reported apart.)
            return [f"None of the {t['paths']} light paths reached the camera, so the surfaces "
                    f"it sees directly ({self.diffuse_view_share:.0%} of the image, rendered by "
                    f"the light tracer alone) are black. If the scene bounds "
                    f"({self._bounds_size():.3g} across) are much larger than what the camera "
                    f"sees, render with the PATH method (BOXES helps only when the bounds come "
                    f"from many separate objects)."]
        if t["paths"] >= LOW_SHARE_MIN_PATHS and t["reached_camera"] < LOW_SHARE * t["paths"]:
            size = self._bounds_size()
            return [f"Only {t['reached_camera']} of {t['paths']} light paths reached the camera "
                    f"({t['reached_camera'] / t['paths']:.1e}), so the light-traced part of the "
                    f"image is very noisy. If the scene bounds ({size:.3g} across) are much "
                    f"larger than what the camera sees, try the BOXES plane region or the "
                    f"PATH method."]
        return []

    def _bounds_size(self) -> float:
        return float(np.max(self.region.box[1] - self.region.box[0]))

    def summary(self) -> dict:
        t = self._totals
        n = max(t["paths"], 1)
        return {
            "light_paths": t["paths"],
            "photon_hit_share": t["hit_scene"] / n,
            "photon_camera_share": t["reached_camera"] / n,
            "diffuse_view_share": self.diffuse_view_share,
            "splat_weight_mean": t["splat_sum"] / max(t["splats"], 1),
            "splat_weight_max": t["splat_max"],
            "plane_domain": self.ctx.settings.plane_domain,
            "direction_sampling": self.ctx.settings.direction_sampling,
        }
