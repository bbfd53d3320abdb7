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
        self.bsdf_eval = bsdf.eval_terms            # camera connections (f, pdfs)
        self.bsdf_sample = bsdf.sample              # path continuation
        # Sun lamps: photons split between the world and the suns by the power
        # each sends through the region (lights.EmissionSplit).  split_in_pdf:
        # the split's probability in the emission pdf (False only in the tests'
        # deliberately wrong variant).
        self.split = EmissionSplit(ctx.env, ctx.suns, self.region.area) if ctx.suns else None
        self.split_in_pdf = True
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
        photons (lane 0, index = photon number in the render) or a Generator."""
        ctx = self.ctx
        rng = smp.as_stream(rng, n)
        accel, cam, env = ctx.accel, ctx.camera, ctx.env
        npix = cam.num_pixels
        max_vertices = ctx.settings.max_bounces + 1
        splat_pix, splat_val = [], []                # splats of all bounces, binned at the end

        # 1.-2. Emission: direction, then a point on the plane region.
        # One 4D draw per photon, so the photons of a pass (and of all
        # passes so far) are stratified jointly over the plane point and the
        # direction (sampler.py): columns 0-1 are the plane point, with the
        # BOXES box / HULL face chosen by column 0 and what is left of it
        # reused in the face (plane._FaceRegion); columns 2-3 the direction.
        rows = np.arange(n)
        if self.emission == "4D":
            u = rng.draw(smp.EMISSION, 4, rows)
            w, p_w = self.directions.sample(u[:, 2:4])
            y, p_y = self.region.sample(w, u[:, 0:2])
        else:                                      # two padded pairs
            w, p_w = self.directions.sample(rng.draw(smp.EMISSION, 2, rows))
            y, p_y = self.region.sample(w, rng.draw(smp.EMISSION + 4, 2, rows))
        if self.split is not None:
            w, p_w, Le, y, p_y = self._sun_emission(rng, rows, u if self.emission == "4D" else None,
                                                    w, p_w, y, p_y)
        else:
            Le = env.eval(w)
        ok = (p_w > 0) & (p_y > 0) & (Le.max(axis=1) > 0)
        beta0 = np.where(ok[:, None], Le / np.where(ok, p_w * p_y, 1.0)[:, None], 0.0)

        # Loop state, one entry per live light path.
        lane = np.nonzero(ok)[0]                     # emitted path index
        o = y[lane]                                  # ray origin
        d = -w[lane]                                 # ray direction (photon travels along -w)
        beta = beta0[lane]                           # flux carried
        beta_ref = beta.max(axis=1)                  # emitted flux, for roulette
        depth = np.zeros(len(lane), np.int64)        # surface vertices so far
        prim = None                                  # triangle each ray leaves (None: the plane)
        reached = np.zeros(n, bool)
        hit_scene = 0
        splats, splat_sum, splat_max = 0, 0.0, 0.0
        nonfinite = 0                                # NaN/Inf splats, dropped before binning

        while len(lane):
            ctx.check_cancel()
            h = accel.intersect(o, d, prim)
            if not depth.any():
                hit_scene = int(h.hit.sum())
            idx = np.nonzero(h.hit)[0]
            if not len(idx):
                break
            lane, d, beta, beta_ref, depth = lane[idx], d[idx], beta[idx], beta_ref[idx], depth[idx] + 1
            p, ng, ns, mid = accel.surface(h, idx)
            prim = h.prim[idx]
            kind = ctx.mat_kind[mid]
            color = surface_color(ctx, mid, accel.uv(h, idx))
            wo = -d                                   # towards the light

            # 3. Connect non-delta (diffuse, glossy) vertices to the camera.
            alpha = ctx.mat_alpha[mid]
            m = np.nonzero(np.isin(kind, NON_DELTA))[0]
            if len(m):
                pix, inside, cos_c, dist, wc = cam.project(p[m])
                f, _, _ = self.bsdf_eval(kind[m], color[m], alpha[m], wo[m], wc, ng[m], ns[m],
                                         bsdf.IMPORTANCE)
                live = inside & (f.max(axis=1) > 0) & (cos_c > 0)
                if live.any():
                    mm = m[live]
                    origin = accel.spawn(p[mm], ng[mm], wc[live])
                    tmax = cam.connection_tmax(origin, dist[live])
                    vis = ~accel.occluded(origin, wc[live], tmax, prim[mm])
                    if vis.any():
                        sel = mm[vis]
                        dd, cc = dist[live][vis], cos_c[live][vis]
                        scale = cam.importance(dd, cc)
                        contrib = beta[sel] * f[live][vis] * scale[:, None]
                        spix = pix[live][vis]
                        fin = np.isfinite(contrib).all(axis=1)
                        if not fin.all():                 # dropped, counted (film.py)
                            nonfinite += int((~fin).sum())
                            sel, spix, contrib = sel[fin], spix[fin], contrib[fin]
                        splat_pix.append(spix)
                        splat_val.append(contrib)
                        reached[lane[sel]] = True
                        lum = contrib @ np.array([0.2126, 0.7152, 0.0722])
                        splats += len(lum)
                        splat_sum += float(lum.sum())
                        splat_max = max(splat_max, float(lum.max(initial=0.0)))

            # 4. Continue the light path (adjoint BSDF sampling).
            go = depth < max_vertices
            u = rng.draw(smp.bsdf_dims(int(depth[0])), 4, lane)
            wi, weight, _, _, valid = self.bsdf_sample(kind, color, ctx.mat_ior[mid], wo, ng, ns, u,
                                                      bsdf.IMPORTANCE, alpha=alpha)
            beta = beta * weight
            # 5. Russian roulette relative to the emitted flux.
            u_rr = u[:, 3]
            rel = beta.max(axis=1) / np.maximum(beta_ref, 1e-300)
            q = np.where(depth >= RR_START, np.minimum(rel, 0.95), 1.0)
            survive = go & valid & (rel > 0) & (u_rr < q)
            beta = beta / np.where(q > 0, q, 1.0)[:, None]
            sel = np.nonzero(survive)[0]
            lane, beta, beta_ref, depth = lane[sel], beta[sel], beta_ref[sel], depth[sel]
            d = wi[sel]
            o = accel.spawn(p[sel], ng[sel], d)
            prim = prim[sel]

        image = np.zeros((npix, 3))
        if splat_pix:
            px, val = np.concatenate(splat_pix), np.concatenate(splat_val)
            for c in range(3):
                image[:, c] = np.bincount(px, weights=val[:, c], minlength=npix)
        return LightBatch(image=image, paths=n, hit_scene=hit_scene,
                          reached_camera=int(reached.sum()), splats=splats,
                          splat_sum=splat_sum, splat_max=splat_max, nonfinite=nonfinite)

    def _sun_emission(self, rng, rows, u, w, p_w, y, p_y):
        """Re-draw the photons the split gives to a sun: a direction in its cone
        (the direction pair of the emission draw), then y ~ p(y|w) on the same
        region.  Returns (w, p_w, Le, y, p_y) with p_w = P_light p_light(w)
        (a delta sun: P_sun, and Le its irradiance)."""
        ctx = self.ctx
        which = self.split.choose(rng.draw(smp.EMISSION_LIGHT, 1, rows)[:, 0])
        Le = np.zeros((len(w), 3))
        world = which == 0
        if world.any():
            Le[world] = ctx.env.eval(w[world])
        if u is None:
            u = np.concatenate([rng.draw(smp.EMISSION + 4, 2, rows), rng.draw(smp.EMISSION, 2, rows)], axis=1)
        for k, sun in enumerate(ctx.suns):
            m = np.nonzero(which == k + 1)[0]
            if not len(m):
                continue
            wk, pk = sun.sample(u[m, 2:4])
            w[m], p_w[m] = wk, pk
            Le[m] = sun.irradiance if sun.delta else sun.eval(wk)
            y[m], p_y[m] = self.region.sample(wk, u[m, 0:2])
        if self.split_in_pdf:
            p_w = p_w * self.split.probs[which]
        return w, p_w, Le, y, p_y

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
