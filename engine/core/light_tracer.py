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
from .texture import surface_color
from .path_tracer import RR_START
from .lights import EmissionSplit
from .scene_data import NON_DELTA


LOW_SHARE = 1e-3    # warn when fewer light paths than this share reach the camera ...
LOW_SHARE_MIN_PATHS = 4096     # ... out of at least this many
VIEW_PROBE = 64     # at most VIEW_PROBE^2 pixel-centre rays find what the light tracer covers
MAX_BOXES = 32      # BOXES tests every photon's line against each box: keep K small
EMISSION_LAYOUT = "4D"   # "4D": point and direction from one Sobol draw; "PAIRS": padded pairs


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


LUMA = np.array([0.2126, 0.7152, 0.0722])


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


def hit_colors(ctx, mid, h, idx):
    """BSDF colours at the hits ``idx`` of ``h`` (materials ``mid``): the
    material constants, with ``texture.surface_color`` (UVs and a lookup)
    on the textured hits only."""
    color = np.take(ctx.mat_color, mid, axis=0)
    if ctx.textures:
        tx = np.nonzero(np.take(ctx.mat_texture, mid) >= 0)[0]
        if len(tx):
            color[tx] = surface_color(ctx, np.take(mid, tx), ctx.accel.uv(h, np.take(idx, tx)))
    return color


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
        return np.isfinite(a @ _ONES3)


def dot3(a, b):
    """Row dot products of two (n, 3) arrays: one multiply and a matrix-vector
    product (about 3x faster than ``einsum('ij,ij->i')`` at n = 10^4)."""
    return np.multiply(a, b) @ _ONES3


_ONES3 = np.ones(3)


def bin_rgb(px, val, npix):
    """(npix, 3) sums of the (m, 3) values ``val`` by pixel ``px``: one
    bincount over the flat (pixel, channel) index."""
    key = (px[:, None] * 3 + np.arange(3)).ravel()
    return np.bincount(key, weights=val.ravel(), minlength=3 * npix).reshape(npix, 3)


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
    def trace(self, n: int, rng) -> LightBatch:
        """Trace ``n`` light paths; ``rng`` is a ``sampler.Stream`` over the
        photons (lane 0, index = photon number in the render) or a Generator.

        Lean lanes (issue 11): every live path has made the same number of
        bounces, so the depth is one Python int (no per-lane depth array,
        roulette and the bounce limit are scalar decisions); dead lanes are
        compacted with ``take`` once per bounce; camera connections evaluate
        only f (``connection_f``: no pdfs, LIGHT has no MIS); splats are
        binned once at the end, in one ``bincount`` over (pixel, channel)."""
        ctx = self.ctx
        rng = smp.as_stream(rng, n)
        accel, cam = ctx.accel, ctx.camera
        npix = cam.num_pixels
        max_vertices = ctx.settings.max_bounces + 1
        non_delta = self._non_delta
        splat_pix, splat_val = [], []                # splats of all bounces, binned at the end

        # 1.-2. Emission: direction, then a point on the plane region.
        w, p_w, Le, y, p_y = self._emit(rng, n)
        ok = (p_w > 0) & (p_y > 0) & (max3(Le) > 0)
        lane = np.nonzero(ok)[0]                     # emitted path index
        # Loop state, one entry per live light path.
        o = np.take(y, lane, axis=0)                 # ray origin
        d = np.negative(np.take(w, lane, axis=0))    # ray direction (photon travels along -w)
        beta = np.take(Le, lane, axis=0)
        beta /= (np.take(p_w, lane) * np.take(p_y, lane))[:, None]   # flux carried
        beta_ref = max3(beta)                        # emitted flux, for roulette
        depth = 0                                    # surface vertices so far (all lanes)
        prim = None                                  # triangle each ray leaves (None: the plane)
        reached = np.zeros(n, bool)
        hit_scene = 0
        nonfinite = 0                                # NaN/Inf splats, dropped before binning

        while len(lane):
            ctx.check_cancel()
            h = accel.intersect(o, d, prim)
            idx = np.nonzero(h.hit)[0]
            if depth == 0:
                hit_scene = len(idx)
            if not len(idx):
                break
            depth += 1
            if len(idx) < len(lane):
                lane, d = np.take(lane, idx), np.take(d, idx, axis=0)
                beta, beta_ref = np.take(beta, idx, axis=0), np.take(beta_ref, idx)
            p, ng, ns, mid = accel.surface(h, idx)
            prim = np.take(h.prim, idx)
            kind = np.take(ctx.mat_kind, mid)
            color = hit_colors(ctx, mid, h, idx)
            alpha = np.take(ctx.mat_alpha, mid)
            wo = np.negative(d, out=d)               # towards the light (d is not used again)

            # 3. Connect non-delta (diffuse, glossy) vertices to the camera:
            # project first, so the BSDF is evaluated only where the point is
            # in the image and in front of the camera.
            m = np.nonzero(np.take(non_delta, mid))[0]
            if len(m):
                pm = p if len(m) == len(lane) else np.take(p, m, axis=0)
                pix, inside, cos_c, dist, wc = cam.project(pm)
                front = np.nonzero(inside & (cos_c > 0))[0]
                mf = np.take(m, front)
                t = lambda a: np.take(a, mf, axis=0)          # noqa: E731
                wcf = np.take(wc, front, axis=0)
                f, _, _ = self.bsdf_eval(t(kind), t(color), t(alpha), t(wo), wcf, t(ng), t(ns),
                                         bsdf.IMPORTANCE)
                live = np.nonzero(max3(f) > 0)[0]
                if len(live):
                    mm = np.take(mf, live)
                    wcl = np.take(wcf, live, axis=0)
                    lv = np.take(front, live)                    # into the projected arrays
                    origin = accel.spawn(np.take(pm, lv, axis=0), np.take(ng, mm, axis=0), wcl)
                    tmax = cam.connection_tmax(origin, np.take(dist, lv))
                    vis = np.nonzero(~accel.occluded(origin, wcl, tmax, np.take(prim, mm)))[0]
                    if len(vis):
                        fl = np.take(live, vis)                  # into f
                        lv = np.take(lv, vis)
                        sel = np.take(mm, vis)
                        scale = cam.importance(np.take(dist, lv), np.take(cos_c, lv))
                        contrib = np.take(beta, sel, axis=0)
                        contrib *= np.take(f, fl, axis=0)
                        contrib *= scale[:, None]
                        spix = np.take(pix, lv)
                        fin = finite_rows(contrib)
                        if not fin.all():                 # dropped, counted (film.py)
                            nonfinite += int((~fin).sum())
                            sel, spix, contrib = sel[fin], spix[fin], contrib[fin]
                        splat_pix.append(spix)
                        splat_val.append(contrib)
                        reached[np.take(lane, sel)] = True

            # 4. Continue the light path (adjoint BSDF sampling).
            if depth >= max_vertices:
                break
            u = rng.draw(smp.bsdf_dims(depth), 4, lane)
            wi, weight, _, _, valid = self.bsdf_sample(kind, color, ctx.mat_ior[mid], wo, ng, ns, u,
                                                      bsdf.IMPORTANCE, alpha=alpha)
            beta *= weight
            # 5. Russian roulette relative to the emitted flux.
            rel = max3(beta)
            rel /= np.maximum(beta_ref, 1e-300)
            survive = valid & (rel > 0)
            if depth >= RR_START:
                q = np.minimum(rel, 0.95)
                survive &= u[:, 3] < q
                beta /= np.where(q > 0, q, 1.0)[:, None]
            sel = np.nonzero(survive)[0]
            if len(sel) < len(lane):
                lane, beta, beta_ref = np.take(lane, sel), np.take(beta, sel, axis=0), np.take(beta_ref, sel)
                d = np.take(wi, sel, axis=0)
                o = accel.spawn(np.take(p, sel, axis=0), np.take(ng, sel, axis=0), d)
                prim = np.take(prim, sel)
            else:
                d = wi
                o = accel.spawn(p, ng, d)

        image = np.zeros((npix, 3))
        splats, splat_sum, splat_max = 0, 0.0, 0.0
        if splat_pix:
            px, val = np.concatenate(splat_pix), np.concatenate(splat_val)
            image = bin_rgb(px, val, npix)
            lum = val @ LUMA
            splats, splat_sum, splat_max = len(lum), float(lum.sum()), float(lum.max(initial=0.0))
        return LightBatch(image=image, paths=n, hit_scene=hit_scene,
                          reached_camera=int(reached.sum()), splats=splats,
                          splat_sum=splat_sum, splat_max=splat_max, nonfinite=nonfinite)

    def _emit(self, rng, n):
        """(w, p_w, Le, y, p_y) of ``n`` photons: one 4D draw per photon, so
        the photons of a pass (and of all passes so far) are stratified
        jointly over the plane point and the direction (sampler.py): columns
        0-1 are the plane point, with the BOXES box / HULL face chosen by
        column 0 and what is left of it reused in the face
        (plane._FaceRegion); columns 2-3 the direction.  Sun lamps: the
        split picks each photon's light first (``EMISSION_LIGHT``), so the
        world's direction sampler runs on the world's photons only and the
        region is sampled once, for every photon, in its own direction
        (p_w includes the split's probability).  A delta sun: p_w = P_sun
        and Le its irradiance."""
        rows = np.arange(n)
        if self.emission == "4D":
            u = rng.draw(smp.EMISSION, 4, rows)
            u_pos, u_dir = u[:, 0:2], u[:, 2:4]
        else:                                      # two padded pairs
            u_dir = rng.draw(smp.EMISSION, 2, rows)
            u_pos = rng.draw(smp.EMISSION + 4, 2, rows)
        if self.split is None:
            w, p_w = self.directions.sample(u_dir)
            Le = self.ctx.env.eval(w)
        else:
            w, p_w, Le = self._sun_directions(rng, rows, u_dir)
        y, p_y = self.region.sample(w, u_pos)
        return w, p_w, Le, y, p_y

    def _sun_directions(self, rng, rows, u_dir):
        """Directions of the photons the split gives to the world (its
        direction sampler) and to each sun (a direction in its cone, or its
        one direction): (w, p_w = P_light p_light(w), Le)."""
        ctx = self.ctx
        n = len(rows)
        which = self.split.choose(rng.draw(smp.EMISSION_LIGHT, 1, rows)[:, 0])
        w = np.zeros((n, 3))
        p_w = np.zeros(n)
        Le = np.zeros((n, 3))
        world = np.nonzero(which == 0)[0]
        if len(world):
            ww, pw = self.directions.sample(np.take(u_dir, world, axis=0))
            w[world], p_w[world], Le[world] = ww, pw, ctx.env.eval(ww)
        for k, sun in enumerate(ctx.suns):
            m = np.nonzero(which == k + 1)[0]
            if not len(m):
                continue
            wk, pk = sun.sample(np.take(u_dir, m, axis=0))
            w[m], p_w[m] = wk, pk
            Le[m] = sun.irradiance if sun.delta else sun.eval(wk)
        if self.split_in_pdf:
            p_w *= self.split.probs[which]
        return w, p_w, Le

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
