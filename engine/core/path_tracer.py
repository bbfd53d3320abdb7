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

Fresnel splitting (``SPLIT_VERTICES``, ``RenderSettings.glass_split``): on
the camera's chain of delta vertices both lobes of a glass vertex are
traced, each weighted by its probability; the other lobe is a further lane
of the same camera sample, so lanes may repeat (``environment.add_lanes``).

Lean lanes (issue 11): the loop state is stored one row per component,
(3, n) float32 for directions, throughputs, colours and radiance, float64
for positions only (``accel.surface3``/``spawn3``), so every numpy call runs
over contiguous rows and a per-lane factor broadcasts along them.  After
each intersection the hit lanes are sorted by material kind
(``bsdf.KIND_ORDER``: DIFFUSE, GLOSSY, MIRROR, GLASS), so every kind is a
slice: NEE runs on the non-delta prefix, the BSDF kernels on slices, and no
mask gathers or scatters are needed.  A lane's specular flag is its BSDF pdf
being 0 (delta lobes and the camera).  Every uniform is still drawn by lane,
so the image does not depend on the batch or on the order of the lanes.
"""
from __future__ import annotations

import numpy as np

from . import bsdf
from . import sampler as smp
from .environment import (add_cols, add_lanes, eval_and_pdf3, lanes_env, lanes_sampler,
                          sampled_radiance3)
from .texture import surface_color3
from .scene_data import DIFFUSE, GLASS, GLOSSY, MIRROR

RR_START = 3        # vertices before Russian roulette may end a path
# Fresnel splitting: at a GLASS vertex among the first SPLIT_VERTICES of a
# camera path whose earlier vertices are all delta (the chain a pinhole
# camera sees through glass, E S+), both lobes are traced, each weighted by
# its probability, in place of drawing one.  Light seen through such a chain
# (E S+ L: a sun reflected in glass, or seen through a ball after internal
# reflections) has no other strategy in any method, and drawing the lobe
# makes it a rare, very bright sample.  Every strategy on such a path samples
# the chain from the camera side, so its pdfs cancel in the MIS weights.
# The other lobe joins the loop's lanes as a lane of the same camera sample
# (the same row of the sample stream), so lanes repeat from then on.
SPLIT_VERTICES = 4
F32 = np.float32


def sample_split(ctx, v, bounds, color, ior, alpha, wo, ng, ns, u, beta, chain, share):
    """``bsdf.sample3`` at the camera vertices of depth ``v`` (lanes sorted by
    kind, ``bounds``), with Fresnel splitting at the GLASS lanes still on the
    delta chain (``chain``) up to SPLIT_VERTICES, when ``glass_split`` is on.

    ``share``: each lane's product of split lobe probabilities (None until a
    lane of the batch splits; then created, and the split lanes' entries
    times their drawn lobe's).  Returns (wi, weight, pdf, valid, share,
    other): ``other`` is None or the other lobes (rows, wi, weight times the
    lane's throughput ``beta``, share) of the lanes that split.  The chain
    ends at the non-delta lanes [0, b2)."""
    b0, b1, b2, b3, b4 = bounds
    split_vertices = SPLIT_VERTICES if ctx.settings.glass_split else 0
    split = chain[b3:b4] if b4 > b3 and v <= split_vertices else None
    res = bsdf.sample3(bounds, color, ior, alpha, wo, ng, ns, u, split=split,
                       split_flaw=getattr(ctx, "split_flaw", None))
    wi, weight, pdf, valid = res[:4]
    other = None
    if split is not None and res[4] is not None:
        rows, wi_o, w_o, ok, p_drawn = res[4]
        if share is None:
            share = np.ones(wo.shape[1], F32)
        share_o = share.take(rows) * (F32(1.0) - p_drawn)
        share[rows] *= p_drawn
        if not ok.all():
            rows, wi_o, w_o, share_o = rows[ok], wi_o[:, ok], w_o[:, ok], share_o[ok]
        if len(rows):
            w_o *= beta.take(rows, axis=1)
            other = rows, wi_o, w_o, share_o
    chain[:b2] = False                           # a non-delta vertex ends the chain
    return wi, weight, pdf, valid, share, other


def _survival(v, bmax, share):
    """Russian roulette's survival probability per lane (None: every lane goes on).

    From RR_START on: min(max throughput, 0.95), the throughput taken
    without ``share``: a split lane's throughput carries the product of its
    lobes' probabilities (``share`` < 1), which is not light lost, and a
    roulette on it would draw the lobes again.  A split lane keeps its share
    past the delta chain: it is not rouletted where it leaves the chain.  Until 2026-12-16 it survived there
    with probability ``share`` (reset to 1), so that past the chain it cost
    what a drawn lobe would; but the light a split lane finds past the chain
    through glass again (E S D S L: a caustic, or its reflection in the
    ball) then came as rare samples 1 / share times brighter.  Keeping the
    lanes, the relMSE at equal time (8 seeds at 4 s, 80x60, the tree before
    and this one back to back: ``bench/bench_equal_time.py --time 4 --seeds
    8 --seed0 201 --methods BIDIR,LIGHT,LIGHT:DISK:LUMINANCE,PATH caustic
    caustic_glass``) went on caustic from 0.0025 to 0.0014 (BIDIR), 0.0025
    to 0.0012 (LIGHT), 0.0021 to 0.0014 (LIGHT DISK+LUMINANCE) and 0.019 to
    0.017 (PATH), on caustic_glass from 0.031 to 0.022, 0.027 to 0.024,
    0.022 to 0.019 and 0.028 to 0.026.  PATH's error through glass on
    caustic rose (0.0007 to 0.0009: its split lanes cost more, and there
    they find little).  Scenes without glass render as before."""
    if v < RR_START:
        return None
    if share is None:
        return np.minimum(bmax, F32(0.95))
    return np.minimum(bmax / share, F32(0.95))


def _power32(a, b):
    """Power heuristic a^2 / (a^2 + b^2) on float32 lanes (0 where both are 0)."""
    a2 = a * a
    s = b * b
    s += a2
    ok = s > 0                  # a2 / s, 0 where s = 0 (s >= 0); products, not np.where,
    a2 /= s + ~ok               # which branches per element (bsdf._sign3)
    a2 *= ok
    return a2


class _Tables:
    """Per-render constants of the loop, made once per context: each
    triangle's material kind as its rank in ``bsdf.KIND_ORDER``, and the
    material parameters as float32."""

    def __init__(self, ctx):
        rank = np.zeros(max(int(ctx.mat_kind.max(initial=0)) + 1, 4), np.int8)
        for r, k in enumerate(bsdf.KIND_ORDER):
            rank[k] = r
        mat_rank = rank[ctx.mat_kind]
        self.tri_rank = mat_rank[ctx.accel.material] if len(ctx.accel.material) \
            else np.zeros(1, np.int8)
        self.ranks = [r for r in range(4) if (mat_rank == r).any()]
        self.alpha = ctx.mat_alpha.astype(F32)
        self.ior = ctx.mat_ior.astype(F32)
        self.key = (id(ctx.mat_kind), id(ctx.accel))


def _tables(ctx):
    t = getattr(ctx, "_lane_tables", None)
    if t is None or t.key != (id(ctx.mat_kind), id(ctx.accel)):
        t = _Tables(ctx)
        ctx._lane_tables = t
    return t


def _sort_by_kind(hit, prim, T):
    """Indices of the hit lanes grouped by kind rank, and the bounds
    (b0 .. b4) of each rank's slice."""
    rank = T.tri_rank.take(np.maximum(prim, 0))          # prim is -1 on a miss
    np.copyto(rank, 4, where=~hit)                       # misses after every kind
    # a stable sort keeps each rank's lanes in increasing order (the order
    # of one nonzero per rank); int8 keys sort by radix: half the time
    idx = np.argsort(rank, kind="stable")
    bounds = [0]
    for c in np.bincount(rank, minlength=5)[:4].tolist():
        bounds.append(bounds[-1] + c)
    return idx[:bounds[4]], bounds


def trace_camera_paths(ctx, pixels, rng, first_diffuse_ends=False):
    """Radiance estimates (n, 3) for one jittered camera ray per entry of ``pixels``.

    ``rng``: a ``sampler.Stream`` over the batch's lanes (dimensions laid out
    as in ``sampler``: film, then per vertex NEE and BSDF), or a
    ``numpy.random.Generator``.
    """
    cam, accel = ctx.camera, ctx.accel
    env = lanes_env(ctx.env)
    env_sampler = lanes_sampler(ctx.env_sampler)
    lights = getattr(ctx, "lights", None)
    suns = lights is not None and lights.has_suns
    max_vertices = ctx.settings.max_bounces + 1
    n = len(pixels)
    rng = smp.as_stream(rng, n)
    T = _tables(ctx)
    # radiance lanes: float32 unless a light is beyond its range (or the
    # world is not the core's own Environment: a test's wrapper)
    dt = np.result_type(getattr(env, "lanes_dtype", np.float64),
                        lights.lanes_dtype if suns else np.float32)
    L = np.zeros((3, n), dt)

    # Loop state, one column per live lane.
    lane = np.arange(n)                          # index into L (and the stream's rows)
    jitter = rng.draw32(smp.CAMERA_FILM, 2, lane)
    px = (pixels % cam.width) + jitter[0].astype(np.float64)
    py = (pixels // cam.width) + jitter[1].astype(np.float64)
    o, d = cam.generate_rays3(px, py)            # ray origin(s), directions (3, n)
    beta = np.ones((3, n), F32)                  # path throughput
    pdf_prev = np.zeros(n, F32)                  # pdf of the last BSDF sample, 0: delta or camera
    prim = None                                  # triangle each ray leaves (None: the camera)
    v = 0                                        # surface vertices so far (the same on every lane)
    # One gather per bounce: the rays (o, d, prim) are compacted to the
    # survivors of the last bounce for intersect3, the rest of the state
    # (lane, beta, pdf_prev) is gathered once, by the survivor index ``sel``
    # (None: every lane) composed with this bounce's miss or kind-sort index.
    sel = None
    chain = np.ones(n, bool)                     # every vertex so far delta (E S*)
    share = None                                 # split lanes' lobe probabilities (_survival)
    add = add_cols                               # add_lanes once lanes repeat (splitting)

    while d.shape[1]:
        ctx.check_cancel()
        hp, hu, hv = accel.intersect3(o, d, prim)
        hit = hp >= 0

        # 1. Escaped rays see the environment, MIS-weighted after a non-delta bounce.
        mi = np.nonzero(~hit)[0]
        if len(mi):
            dm = d.take(mi, axis=1)
            gm = mi if sel is None else sel.take(mi)
            pp = pdf_prev.take(gm)
            mis = v > 0 and bool((pp > 0).any())           # any lane after a non-delta bounce
            if suns:                             # the world and the suns' cones (lights.py)
                Le, p_env = lights.eval_escape3(dm, pdf=mis)
            elif mis:
                Le, p_env = eval_and_pdf3(ctx.env, ctx.env_sampler, dm)
            else:
                Le = env.eval3(dm)
            Le *= beta.take(gm, axis=1)
            if mis:
                nd = pp > 0                      # MIS after a non-delta bounce, else 1
                w = _power32(pp, p_env)
                w *= nd
                w += ~nd
                Le *= w
            add(L, lane.take(gm), Le)

        if v >= max_vertices:
            break
        idx, bounds = _sort_by_kind(hit, hp, T)
        if first_diffuse_ends and v == 0 and bounds[2] > 0:
            # 2. E D... paths are the light tracer's: end them here, before
            # their hit records are made (the non-delta lanes are the prefix
            # [0, b2) of the sorted hits).
            k = bounds[2]
            idx = idx[k:]
            bounds = [0, 0, 0, bounds[3] - k, bounds[4] - k]
        if not len(idx):
            break
        g = idx if sel is None else sel.take(idx)
        lane = lane.take(g)
        beta = beta.take(g, axis=1)
        chain = chain.take(g)
        if share is not None:
            share = share.take(g)
        d = d.take(idx, axis=1)
        prim = hp.take(idx)
        hu = hu.take(idx)
        hv = hv.take(idx)
        v += 1
        p, ng, ns, mid = accel.surface3(prim, hu, hv)
        color = surface_color3(ctx, mid, lambda rows: accel.uv3(prim.take(rows), hu.take(rows),
                                                                 hv.take(rows)))
        wo = np.negative(d)

        b0, b1, b2, b3, b4 = bounds
        alpha = T.alpha.take(mid) if b2 > b1 else None

        # 3. Next event estimation at the non-delta vertices (the prefix [0, b2)).
        if b2 > 0:
            if suns:
                _nee_lights(ctx, rng, v, b1, b2, lane, p, ng, ns, wo, color, alpha, beta, prim, L,
                            add)
            else:
                _nee_world(ctx, env, env_sampler, rng, v, b1, b2, lane, p, ng, ns, wo, color,
                           alpha, beta, prim, L, add)

        # 4. Sample the BSDF for the next direction (direction pair, lobe
        # choice, roulette: only the columns this vertex uses).
        # (the roulette column from RR_START on)
        cols = 4 if v >= RR_START else (3 if b4 > b3 else 2)
        u = rng.draw32(smp.bsdf_dims(v), cols, lane)
        ior = T.ior.take(mid) if b4 > b3 else None
        wi, weight, pdf, valid, share, other = sample_split(
            ctx, v, bounds, color, ior, alpha, wo, ng, ns, u, beta, chain, share)
        beta *= weight
        bmax = beta.max(axis=0)
        survive = valid & (bmax > 0)
        q = _survival(v, bmax, share)
        if q is not None:
            # 5. Russian roulette (the BSDF draw's fourth column).
            survive &= u[3] < q
            beta /= np.where(q > 0, q, F32(1.0))
        sel = np.nonzero(survive)[0]
        pdf_prev = pdf                           # lane, beta, pdf_prev: gathered by sel next bounce
        if other is not None:
            # the split lanes' other lobes join the survivors (all gathered now)
            rows, wi_o, w_o, share_o = other
            lane = np.concatenate([lane.take(sel), lane.take(rows)])
            share = np.concatenate([share.take(sel), share_o])
            beta = np.concatenate([beta.take(sel, axis=1), w_o], axis=1)
            pdf_prev = np.concatenate([pdf.take(sel), np.zeros(len(rows), F32)])
            chain = np.concatenate([chain.take(sel), np.ones(len(rows), bool)])
            d = np.concatenate([wi.take(sel, axis=1), wi_o], axis=1)
            prim = np.concatenate([prim.take(sel), prim.take(rows)])
            p = np.concatenate([p.take(sel, axis=1), p.take(rows, axis=1)], axis=1)
            ng = np.concatenate([ng.take(sel, axis=1), ng.take(rows, axis=1)], axis=1)
            sel = None
            # (the wrong variant "distinct": repeated lanes added as if distinct)
            add = add_cols if getattr(ctx, "split_flaw", None) == "distinct" else add_lanes
        elif len(sel) == len(lane):              # every lane goes on: no compaction
            sel, d = None, wi
        else:
            d = wi.take(sel, axis=1)
            prim = prim.take(sel)
            p = p.take(sel, axis=1)
            ng = ng.take(sel, axis=1)
        o = accel.spawn3(p, ng, d)
    return np.ascontiguousarray(L.T, np.float64)


def _unoccluded(accel, live, m, p, ng, wl, prim):
    """The lanes of ``live`` (indices into [0, m)) whose shadow ray along the
    (3, m) directions ``wl`` reaches the light; no gathers when every lane
    of [0, m) is live."""
    if not len(live):
        return live
    if len(live) == m:
        wv = wl
        origin = accel.spawn3(p[:, :m], ng[:, :m], wv)
        vis = ~accel.occluded3(origin, wv, prim[:m])
    else:
        wv = wl.take(live, axis=1)
        origin = accel.spawn3(p.take(live, axis=1), ng.take(live, axis=1), wv)
        vis = ~accel.occluded3(origin, wv, prim.take(live))
    return live[vis]


def _nee_world(ctx, env, env_sampler, rng, v, b1, m, lane, p, ng, ns, wo, color, alpha, beta,
               prim, L, add=add_cols):
    """NEE to the environment at the lanes [0, m) (DIFFUSE [0, b1), GLOSSY
    [b1, m)): a direction by luminance, MIS against the BSDF."""
    u = rng.draw32(smp.camera_nee(v), 2, lane[:m])          # the direction pair
    wl, pe, uu, tt = env_sampler.sample3(u[0], u[1])
    f, pb = bsdf.eval3(color[:, :m], alpha, wo[:, :m], wl, ng[:, :m], ns[:, :m], b1)
    # f > 0 exactly where the BSDF pdf is (and the colour is not black:
    # such lanes add 0 either way)
    sel = _unoccluded(ctx.accel, np.nonzero((pe > 0) & (pb > 0))[0], m, p, ng, wl, prim)
    if not len(sel):
        return
    pe = pe.take(sel)
    Le = sampled_radiance3(env, wl, uu, tt, sel)
    Le *= f.take(sel, axis=1)
    Le *= beta.take(sel, axis=1)
    Le *= _power32(pe, pb.take(sel)) / pe
    add(L, lane.take(sel), Le)


def _nee_lights(ctx, rng, v, b1, m, lane, p, ng, ns, wo, color, alpha, beta, prim, L,
                add=add_cols):
    """NEE at the lanes [0, m) with the world and the suns
    (``lights.LightSet``): the light by the draw's third row, MIS against
    the mixture pdf, a delta sun unweighted."""
    u = rng.draw32(smp.camera_nee(v), 3, lane[:m])          # direction pair, light choice
    wl, weight, p_mix, delta = ctx.lights.sample_nee3(u)
    f, pb = bsdf.eval3(color[:, :m], alpha, wo[:, :m], wl, ng[:, :m], ns[:, :m], b1)
    live = np.nonzero((weight.max(axis=0) > 0) & (f.max(axis=0) > 0))[0]
    sel = _unoccluded(ctx.accel, live, m, p, ng, wl, prim)
    if not len(sel):
        return
    mis = np.where(delta.take(sel), F32(1.0), _power32(p_mix.take(sel), pb.take(sel)))
    c = weight.take(sel, axis=1)
    c *= f.take(sel, axis=1)
    c *= beta.take(sel, axis=1)
    c *= mis
    add(L, lane.take(sel), c)
