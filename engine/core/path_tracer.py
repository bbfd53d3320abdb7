"""Camera paths: the PATH integrator, and the camera half of LIGHT mode.

A wavefront loop (intersect, shade, compact) over the live lanes.  Next event
estimation (at DIFFUSE and GLOSSY vertices) samples the environment by luminance; BSDF sampling catches it
when a ray escapes; both are weighted by the power heuristic (Veach 1997,
sec. 9.2).  Russian roulette from the fourth vertex on.

``first_diffuse_ends`` implements DESIGN.md sec. 6 for LIGHT mode: a path whose
first camera vertex is diffuse belongs to the light tracer, so it ends there;
paths that meet a specular vertex first are traced on as usual.

Sun lamps (``lights.py``): with suns in the scene, NEE picks the world or a
sun (``LightSet.sample_nee``, the light choice in the NEE draw's third column)
and escaping rays see the world plus the suns' cones, MIS-weighted against the
lights' mixture pdf; without suns the loop is exactly the world-only one.
"""
from __future__ import annotations

import numpy as np

from . import bsdf
from . import sampler as smp
from .texture import surface_color
from .scene_data import NON_DELTA

RR_START = 3        # vertices before Russian roulette may end a path


def _keep(idx, *arrays):
    """Compact lanes: each array's rows at ``idx`` (take(axis=0): a few times
    faster than fancy indexing on these (n,) and (n, 3) arrays, DESIGN.md sec. 13)."""
    return tuple(np.take(a, idx, axis=0) for a in arrays)


def power_heuristic(a, b):
    a2, b2 = a * a, b * b
    return np.where(a2 + b2 > 0, a2 / np.maximum(a2 + b2, 1e-300), 0.0)


def trace_camera_paths(ctx, pixels, rng, first_diffuse_ends=False):
    """Radiance estimates (n, 3) for one jittered camera ray per entry of ``pixels``.

    ``rng``: a ``sampler.Stream`` over the batch's lanes (dimensions laid out
    as in ``sampler``: film, then per vertex NEE and BSDF), or a
    ``numpy.random.Generator``.
    """
    cam, accel, env = ctx.camera, ctx.accel, ctx.env
    lights = getattr(ctx, "lights", None)
    suns = lights is not None and lights.has_suns
    max_vertices = ctx.settings.max_bounces + 1
    n = len(pixels)
    L = np.zeros((n, 3))
    rng = smp.as_stream(rng, n)

    # Loop state, one entry per live lane.
    lane = np.arange(n)                          # index into L (and the stream's rows)
    jitter = rng.draw(smp.CAMERA_FILM, 2, lane)
    px = (pixels % cam.width) + jitter[:, 0]
    py = (pixels // cam.width) + jitter[:, 1]
    o, d = cam.generate_rays(px, py)             # ray origin, direction
    beta = np.ones((n, 3))                       # path throughput
    depth = np.zeros(n, np.int64)                # surface vertices so far
    specular = np.ones(n, bool)                  # last scattering was delta (or the camera)
    pdf_prev = np.zeros(n)                       # solid-angle pdf of the last BSDF sample
    prim = None                                  # triangle each ray leaves (None: the camera)

    while len(lane):
        ctx.check_cancel()
        h = accel.intersect(o, d, prim)

        # 1. Escaped rays see the environment, MIS-weighted after a diffuse bounce.
        miss = ~h.hit
        if miss.any():
            if suns:                             # the world and the suns' cones (lights.py)
                Le, p_mix = lights.eval_escape(d[miss])
            else:
                Le = env.eval(d[miss])
            w = np.ones(int(miss.sum()))
            ns_ = ~specular[miss]
            if ns_.any():
                p_env = p_mix[ns_] if suns else ctx.env_sampler.pdf(d[miss][ns_])
                w[ns_] = power_heuristic(pdf_prev[miss][ns_], p_env)
            L[lane[miss]] += beta[miss] * Le * w[:, None]     # lanes are distinct

        keep = h.hit & (depth < max_vertices)
        idx = np.nonzero(keep)[0]
        if not len(idx):
            break
        lane, o, d, beta, depth, specular, pdf_prev, prim = _keep(
            idx, lane, o, d, beta, depth, specular, pdf_prev, h.prim)
        depth += 1
        p, ng, ns, mid = accel.surface(h, idx)
        prim = h.prim[idx]
        kind = np.take(ctx.mat_kind, mid)
        color = surface_color(ctx, mid, accel.uv(h, idx))
        wo = -d

        if first_diffuse_ends:
            # 2. E D... paths are the light tracer's: end them here.
            ok = ~((depth == 1) & np.isin(kind, NON_DELTA))
            if not ok.all():
                sel = np.nonzero(ok)[0]
                lane, beta, depth, specular, pdf_prev, p, ng, ns, kind, color, wo, mid, prim = \
                    _keep(sel, lane, beta, depth, specular, pdf_prev, p, ng, ns, kind, color, wo,
                          mid, prim)
                if not len(lane):
                    break

        # 3. Next event estimation to the environment at non-delta vertices.
        v = int(depth[0])                        # vertex number, the same on every lane
        alpha = ctx.mat_alpha[mid]
        m = np.nonzero(np.isin(kind, NON_DELTA))[0]
        if len(m) and suns:
            _nee_lights(ctx, rng, v, m, lane, p, ng, ns, wo, kind, color, alpha, beta, prim, L)
        elif len(m):
            u_light = rng.draw(smp.camera_nee(v), 2, lane[m])     # the direction pair
            wl, p_env = ctx.env_sampler.sample(u_light)
            f, p_bsdf_all, _ = bsdf.eval_terms(kind[m], color[m], alpha[m], wo[m], wl, ng[m], ns[m])
            live = (p_env > 0) & (f.max(axis=1) > 0)
            if live.any():
                mm = m[live]
                origin = accel.spawn(p[mm], ng[mm], wl[live])
                blocked = accel.occluded(origin, wl[live], np.full(len(mm), np.inf), prim[mm])
                vis = ~blocked
                if vis.any():
                    sel = mm[vis]
                    wv, pe = wl[live][vis], p_env[live][vis]
                    p_bsdf = p_bsdf_all[live][vis]
                    w = power_heuristic(pe, p_bsdf)
                    contrib = beta[sel] * f[live][vis] * env.eval(wv) * (w / pe)[:, None]
                    L[lane[sel]] += contrib

        # 4. Sample the BSDF for the next direction (direction pair, lobe choice).
        u = rng.draw(smp.bsdf_dims(v), 4, lane)
        wi, weight, pdf, delta, valid = bsdf.sample(kind, color, ctx.mat_ior[mid], wo, ng, ns, u,
                                                   bsdf.RADIANCE, alpha=alpha)
        beta = beta * weight
        # 5. Russian roulette (the BSDF draw's fourth column).
        u_rr = u[:, 3]
        q = np.where(depth >= RR_START, np.minimum(beta.max(axis=1), 0.95), 1.0)
        survive = valid & (beta.max(axis=1) > 0) & (u_rr < q)
        beta = beta / np.where(q > 0, q, 1.0)[:, None]
        sel = np.nonzero(survive)[0]
        lane, beta, depth, specular, pdf_prev, d, p_, ng_, prim = _keep(
            sel, lane, beta, depth, delta, pdf, wi, p, ng, prim)
        o = accel.spawn(p_, ng_, d)
    return L


def _nee_lights(ctx, rng, v, m, lane, p, ng, ns, wo, kind, color, alpha, beta, prim, L):
    """NEE at the non-delta vertices ``m`` with the world and the suns
    (``lights.LightSet``): the light by the draw's third column, MIS against
    the mixture pdf, a delta sun unweighted."""
    accel = ctx.accel
    u_light = rng.draw(smp.camera_nee(v), 3, lane[m])     # direction pair, light choice
    wl, weight, p_mix, delta = ctx.lights.sample_nee(u_light)
    f, p_bsdf_all, _ = bsdf.eval_terms(kind[m], color[m], alpha[m], wo[m], wl, ng[m], ns[m])
    live = (weight.max(axis=1) > 0) & (f.max(axis=1) > 0)
    if not live.any():
        return
    mm = m[live]
    origin = accel.spawn(p[mm], ng[mm], wl[live])
    vis = ~accel.occluded(origin, wl[live], np.full(len(mm), np.inf), prim[mm])
    if not vis.any():
        return
    sel = mm[vis]
    wv = wl[live][vis]
    mis = np.ones(len(sel))
    nd = ~delta[live][vis]
    if nd.any():
        p_bsdf = p_bsdf_all[live][vis][nd]
        mis[nd] = power_heuristic(p_mix[live][vis][nd], p_bsdf)
    L[lane[sel]] += beta[sel] * f[live][vis] * weight[live][vis] * mis[:, None]
