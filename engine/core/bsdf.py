"""Vectorized BSDFs: DIFFUSE (two-sided Lambert), MIRROR, GLASS, GLOSSY.

GLOSSY is a rough conductor: single-scattering GGX (Trowbridge-Reitz) with
the height-correlated Smith masking-shadowing term, alpha = roughness^2
(Blender's convention) and the colour as a plain multiplier with no Fresnel
(Cycles' Glossy BSDF).  It is sampled by visible normals (Heitz 2018), so
the solid-angle pdf of wi given wo is G1(wo) D(h) / (4 |wo.n|) and the
sample weight is G2 / G1(wo).  All microfacet terms use the shading normal.

All functions take per-lane arrays: outgoing direction ``wo`` (towards where
the path came from), unit geometric normal ``ng`` and shading normal ``ns``.
``sample`` returns the new direction, the throughput factor f |cos| / pdf
(with the adjoint correction in importance mode), the solid-angle pdf (0 for
delta lobes), a delta flag and a validity mask.

Transport modes (Veach 1997, sec. 5.2-5.3):
- RADIANCE (camera paths): refraction scales radiance by 1/eta^2;
- IMPORTANCE (light paths): flux is not scaled, and shading normals need
  the adjoint factor |wo.ns| |wi.ng| / (|wo.ng| |wi.ns|).
"""
from __future__ import annotations

import numpy as np

from .scene_data import DIFFUSE, MIRROR, GLASS, GLOSSY, NON_DELTA

RADIANCE = 0
IMPORTANCE = 1
INV_PI = 1.0 / np.pi


def dot(a, b):
    """Row dot products of (n, 3) arrays (three column products: about twice
    as fast as einsum on these sizes, measured)."""
    r = a[:, 0] * b[:, 0]
    r += a[:, 1] * b[:, 1]
    r += a[:, 2] * b[:, 2]
    return r


def sign(c):
    """``np.where(c >= 0, 1.0, -1.0)`` (the same values, NaN included: -1) by
    arithmetic on the mask: numpy 1.26's where is several times slower on
    a random mask."""
    s = np.greater_equal(c, 0.0).astype(np.float64)
    s *= 2.0
    s -= 1.0
    return s


def frame(n):
    """Orthonormal (t, b) perpendicular to unit n (Duff et al. 2017)."""
    s = sign(n[:, 2])
    a = -1.0 / (s + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + s * n[:, 0] ** 2 * a, s * b, -s * n[:, 0]], axis=-1)
    bb = np.stack([b, s + n[:, 1] ** 2 * a, -n[:, 1]], axis=-1)
    return t, bb


def cosine_hemisphere(n, u1, u2):
    """Cosine-weighted directions about unit n: t x + b y + n z in ``frame``'s
    basis, written column by column into one output (no stacked (n, 3) frame
    vectors, no broadcast products)."""
    r = np.sqrt(u1)
    phi = 2.0 * np.pi * u2
    x, y = r * np.cos(phi), r * np.sin(phi)
    z = np.sqrt(np.maximum(0.0, 1.0 - u1))
    n0, n1, n2 = n[:, 0], n[:, 1], n[:, 2]
    s = sign(n2)
    a = -1.0 / (s + n2)
    b = n0 * n1 * a
    out = np.empty((len(n), 3))
    # t = (1 + s n0^2 a, s b, -s n0), bb = (b, s + n1^2 a, -n1) as in frame()
    for i, (t_i, b_i) in enumerate(((1.0 + s * n0 ** 2 * a, b), (s * b, s + n1 ** 2 * a),
                                    (-s * n0, -n1))):
        c = t_i * x
        c += b_i * y
        c += n[:, i] * z
        out[:, i] = c
    return out


def facing(wo, ng, ns):
    """Geometric and shading normals flipped to the side of wo."""
    ngf = ng * sign(dot(wo, ng))[:, None]
    nsf = ns * sign(dot(ns, ngf))[:, None]
    return ngf, nsf


def adjoint_factor(wo, wi, ng, ns):
    """|wo.ns| |wi.ng| / (|wo.ng| |wi.ns|), guarded against grazing angles."""
    num = np.abs(dot(wo, ns)) * np.abs(dot(wi, ng))
    den = np.abs(dot(wo, ng)) * np.abs(dot(wi, ns))
    return np.where(den > 1e-12, num / np.maximum(den, 1e-300), 0.0)


def fresnel_dielectric(cos_i, eta):
    """Unpolarised Fresnel reflectance; eta = eta_t / eta_i; returns (F, cos_t)."""
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    tir = sin2_t >= 1.0
    cos_t = np.sqrt(np.maximum(0.0, 1.0 - sin2_t))
    den_par = np.maximum(eta * cos_i + cos_t, 1e-300)
    den_perp = np.maximum(cos_i + eta * cos_t, 1e-300)
    r_par = (eta * cos_i - cos_t) / den_par
    r_perp = (cos_i - eta * cos_t) / den_perp
    F = np.where(tir, 1.0, 0.5 * (r_par ** 2 + r_perp ** 2))
    return F, cos_t


def diffuse_eval(color, wo, wi, ng, ns, mode=RADIANCE):
    """f |cos| for a fixed pair (used by NEE and camera connections).

    RADIANCE: f |wi.ns|.  IMPORTANCE (wo = towards light, wi = towards camera):
    f |wo.ns| |wi.ng| / |wo.ng|.  Zero unless wi is on wo's geometric side.
    The light direction must lie in the shading hemisphere in both modes: in
    RADIANCE it is wi (max(wi.ns, 0)); in IMPORTANCE it is wo, zeroed below
    ns just as the radiance form zeroes it (without this, the adjoint form
    lets light in from below the shading hemisphere: LIGHT was 2.6% brighter
    than PATH on tests/scenes.py's shading-normals ball).
    """
    ngf, nsf = facing(wo, ng, ns)
    same = dot(wi, ngf) > 0
    if mode == RADIANCE:
        c = np.maximum(dot(wi, nsf), 0.0)
    else:
        den = np.abs(dot(wo, ng))
        c = np.where((den > 1e-12) & (dot(wo, nsf) > 0),
                     np.abs(dot(wo, ns)) * np.abs(dot(wi, ng)) / np.maximum(den, 1e-300), 0.0)
    return color * INV_PI * np.where(same, c, 0.0)[:, None]


def diffuse_pdf(wo, wi, ng, ns):
    ngf, nsf = facing(wo, ng, ns)
    return np.where(dot(wi, ngf) > 0, np.maximum(dot(wi, nsf), 0.0) * INV_PI, 0.0)


# -- GGX (GLOSSY) ---------------------------------------------------------------

def ggx_lambda(cos_t, alpha):
    """Smith Lambda for GGX at a direction with cos theta = cos_t > 0."""
    c2 = np.clip(cos_t * cos_t, 1e-300, 1.0)
    tan2 = np.maximum(1.0 - c2, 0.0) / c2
    return 0.5 * (np.sqrt(1.0 + alpha * alpha * tan2) - 1.0)


def ggx_d(cos_h, alpha):
    """GGX normal distribution D(h), normalised so that int D cos_h dh = 1."""
    a2 = alpha * alpha
    c2 = cos_h * cos_h
    den = c2 * (a2 - 1.0) + 1.0
    return np.where(cos_h > 0, a2 / (np.pi * np.maximum(den * den, 1e-300)), 0.0)


def glossy_terms(color, alpha, wo, wi, ng, ns, mode=RADIANCE):
    """GGX f |wi.ns| (with the adjoint factor in IMPORTANCE mode), the pdf of
    sampling wi from wo and the reverse pdf of wo from wi (visible normals).
    Zero unless both directions are above the shading and geometric surface
    on wo's side."""
    ngf, nsf = facing(wo, ng, ns)
    co = dot(wo, nsf)
    ci = dot(wi, nsf)
    ok = (dot(wi, ngf) > 0) & (co > 1e-9) & (ci > 1e-9)
    h = wo + wi
    h = h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
    D = ggx_d(dot(h, nsf), alpha)
    lo = ggx_lambda(np.maximum(co, 1e-9), alpha)
    li = ggx_lambda(np.maximum(ci, 1e-9), alpha)
    co_s, ci_s = np.maximum(co, 1e-9), np.maximum(ci, 1e-9)
    fc = np.where(ok, D / (1.0 + lo + li) / (4.0 * co_s), 0.0)
    pdf_fwd = np.where(ok, D / (1.0 + lo) / (4.0 * co_s), 0.0)
    pdf_rev = np.where(ok, D / (1.0 + li) / (4.0 * ci_s), 0.0)
    if mode == IMPORTANCE:
        fc = fc * adjoint_factor(wo, wi, ng, ns)
    return color * fc[:, None], pdf_fwd, pdf_rev


def ggx_sample_vndf(wo_l, alpha, u1, u2):
    """Visible normal in the local frame (z = normal) for local wo (Heitz 2018)."""
    vh = np.stack([alpha * wo_l[:, 0], alpha * wo_l[:, 1], wo_l[:, 2]], axis=-1)
    vh /= np.maximum(np.linalg.norm(vh, axis=1, keepdims=True), 1e-300)
    lensq = vh[:, 0] ** 2 + vh[:, 1] ** 2
    inv = np.where(lensq > 1e-20, 1.0 / np.sqrt(np.maximum(lensq, 1e-300)), 0.0)
    t1 = np.where((lensq > 1e-20)[:, None],
                  np.stack([-vh[:, 1] * inv, vh[:, 0] * inv, np.zeros_like(inv)], axis=-1),
                  np.array([1.0, 0.0, 0.0]))
    t2 = np.cross(vh, t1)
    r = np.sqrt(u1)
    phi = 2.0 * np.pi * u2
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1.0 + vh[:, 2])
    p2 = (1.0 - s) * np.sqrt(np.maximum(1.0 - p1 * p1, 0.0)) + s * p2
    p3 = np.sqrt(np.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))
    nh = p1[:, None] * t1 + p2[:, None] * t2 + p3[:, None] * vh
    ne = np.stack([alpha * nh[:, 0], alpha * nh[:, 1], np.maximum(nh[:, 2], 1e-9)], axis=-1)
    return ne / np.linalg.norm(ne, axis=1, keepdims=True)


def glossy_sample(alpha, wo, nsf, u1, u2):
    """Reflected direction wi about a visible GGX normal; the frame is nsf."""
    t, b = frame(nsf)
    wo_l = np.stack([dot(wo, t), dot(wo, b), dot(wo, nsf)], axis=-1)
    hl = ggx_sample_vndf(wo_l, alpha, u1, u2)
    h = t * hl[:, 0:1] + b * hl[:, 1:2] + nsf * hl[:, 2:3]
    return 2.0 * dot(wo, h)[:, None] * h - wo


def eval_terms(kind, color, alpha, wo, wi, ng, ns, mode=RADIANCE):
    """f |cos| and the forward and reverse pdfs for the non-delta kinds
    (DIFFUSE, GLOSSY) lane by lane; zero for delta kinds."""
    n = len(wo)
    f = np.zeros((n, 3))
    pf = np.zeros(n)
    pr = np.zeros(n)
    m = kind == DIFFUSE
    if m.any():
        f[m] = diffuse_eval(color[m], wo[m], wi[m], ng[m], ns[m], mode)
        pf[m] = diffuse_pdf(wo[m], wi[m], ng[m], ns[m])
        pr[m] = diffuse_pdf(wi[m], wo[m], ng[m], ns[m])
    m = kind == GLOSSY
    if m.any():
        f[m], pf[m], pr[m] = glossy_terms(color[m], alpha[m], wo[m], wi[m], ng[m], ns[m], mode)
    return f, pf, pr


def is_delta(kind):
    return ~np.isin(kind, NON_DELTA)


def sample(kind, color, ior, wo, ng, ns, u, mode=RADIANCE, alpha=None):
    """Sample all lanes by their material kind; returns (wi, weight, pdf, delta, valid).

    ``alpha`` (n,): GGX alpha of GLOSSY lanes (required when any lane is GLOSSY)."""
    n = len(wo)
    wi = np.zeros((n, 3))
    weight = np.zeros((n, 3))
    pdf = np.zeros(n)
    delta = is_delta(kind)
    ngf, nsf = facing(wo, ng, ns)

    m = kind == GLOSSY
    if m.any():
        a = alpha[m]
        d = glossy_sample(a, wo[m], nsf[m], u[m, 0], u[m, 1])
        wi[m] = d
        f, p, _ = glossy_terms(np.ones((len(d), 3)), a, wo[m], d, ng[m], ns[m], mode)
        pdf[m] = p
        weight[m] = color[m] * np.where(p > 0, f[:, 0] / np.maximum(p, 1e-300), 0.0)[:, None]

    m = kind == DIFFUSE
    if m.any():
        d = cosine_hemisphere(nsf[m], u[m, 0], u[m, 1])
        wi[m] = d
        pdf[m] = np.maximum(dot(d, nsf[m]), 0.0) * INV_PI
        w = color[m]
        if mode == IMPORTANCE:
            # light arriving from below the shading hemisphere carries nothing
            # (the radiance form's clamp, seen from the light side)
            below = dot(wo[m], nsf[m]) <= 0
            w = w * np.where(below, 0.0, adjoint_factor(wo[m], d, ng[m], ns[m]))[:, None]
        weight[m] = w

    m = kind == MIRROR
    if m.any():
        c = dot(wo[m], nsf[m])
        d = 2.0 * c[:, None] * nsf[m] - wo[m]
        wi[m] = d
        w = color[m]
        if mode == IMPORTANCE:
            w = w * adjoint_factor(wo[m], d, ng[m], ns[m])[:, None]
        weight[m] = w

    m = kind == GLASS
    if m.any():
        wom, ngm, nsm = wo[m], ng[m], ns[m]
        entering = dot(wom, ngm) > 0
        eta = np.where(entering, ior[m], 1.0 / ior[m])
        nf = nsf[m]
        cos_i = np.clip(dot(wom, nf), 0.0, 1.0)
        F, cos_t = fresnel_dielectric(cos_i, eta)
        refl = u[m, 2] < F
        d_r = 2.0 * cos_i[:, None] * nf - wom
        d_t = -wom / eta[:, None] + (cos_i / eta - cos_t)[:, None] * nf
        d = np.where(refl[:, None], d_r, d_t)
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        wi[m] = d
        w = color[m].copy()
        if mode == RADIANCE:
            w = w * np.where(refl, 1.0, 1.0 / (eta * eta))[:, None]
        else:
            w = w * adjoint_factor(wom, d, ngm, nsm)[:, None]
        weight[m] = w

    # A sampled direction must leave on the geometric side its lobe implies.
    side = dot(wi, ngf)
    transmit = (kind == GLASS) & (side < 0)
    valid = np.where(transmit, True, side > 0) & np.isfinite(weight).all(axis=1)
    valid &= delta | (pdf > 0)
    weight[~valid] = 0.0
    return wi, weight, pdf, delta, valid


# -- (3, n) float32 lanes (the camera loop) --------------------------------------
# The same models as above on lanes stored one row per component: every
# operation runs over contiguous rows, and a per-lane scalar broadcasts along
# them (an (n, 3) array times an (n, 1) one is several times slower).  The
# lanes come sorted by material kind (``KIND_ORDER``), so each kind is a slice
# and nothing is gathered or scattered by masks.  RADIANCE mode only.

F32 = np.float32
KIND_ORDER = (DIFFUSE, GLOSSY, MIRROR, GLASS)   # non-delta kinds first: NEE lanes are a prefix
_INV_PI32 = F32(INV_PI)
_TWO_PI32 = F32(2.0 * np.pi)
_TINY32 = F32(1e-30)
_ONE = F32(1.0)
_ZERO = F32(0.0)


def dot3(a, b):
    return np.einsum("ij,ij->j", a, b)


def _sign3(c):
    """1 where c >= 0, else -1 (NaN: -1), as float32.  Arithmetic, not
    ``np.where``: numpy 1.26's where branches per element and costs 5-10x
    more on a random mask (the facing of random lanes)."""
    s = (c >= 0).astype(F32)
    s *= F32(2.0)
    s -= _ONE
    return s


def facing3(wo, ng, ns):
    """``facing`` for (3, n) lanes."""
    ngf = ng * _sign3(dot3(wo, ng))
    nsf = ns * _sign3(dot3(ns, ngf))
    return ngf, nsf


def frame3(n):
    """``frame`` for (3, n) lanes."""
    s = _sign3(n[2])
    a = -_ONE / (s + n[2])
    b = n[0] * n[1] * a
    t = np.empty_like(n)
    bb = np.empty_like(n)
    t[0] = _ONE + s * n[0] * n[0] * a
    t[1] = s * b
    t[2] = -s * n[0]
    bb[0] = b
    bb[1] = s + n[1] * n[1] * a
    bb[2] = -n[1]
    return t, bb


def _normalize3(v):
    ln = np.sqrt(dot3(v, v))
    v /= np.maximum(ln, _TINY32)
    return v


def _ggx_lambda3(c, alpha):
    c2 = np.clip(c * c, _TINY32, _ONE)
    tan2 = np.maximum(_ONE - c2, _ZERO) / c2
    return F32(0.5) * (np.sqrt(_ONE + alpha * alpha * tan2) - _ONE)


def _ggx_d3(cos_h, alpha):
    a2 = alpha * alpha
    den = cos_h * cos_h * (a2 - _ONE) + _ONE
    d = a2 / (F32(np.pi) * np.maximum(den * den, _TINY32))     # finite: den^2 >= tiny
    d *= cos_h > 0                     # 0 below the surface (a product: see _sign3)
    return d


def _glossy3(alpha, wo, wi, ngf, nsf):
    """GGX f |wi.ns| / colour and the pdf of wi from wo (``glossy_terms``,
    RADIANCE), with the normals already facing wo."""
    co = dot3(wo, nsf)
    ci = dot3(wi, nsf)
    ok = (dot3(wi, ngf) > 0) & (co > F32(1e-9)) & (ci > F32(1e-9))
    h = _normalize3(wo + wi)
    D = _ggx_d3(dot3(h, nsf), alpha)
    co = np.maximum(co, F32(1e-9))
    lo = _ggx_lambda3(co, alpha)
    li = _ggx_lambda3(np.maximum(ci, F32(1e-9)), alpha)
    q = D / (F32(4.0) * co)            # finite (co >= 1e-9, D <= 1 / (pi alpha^2))
    q *= ok                            # 0 off the lobe (a product: see _sign3)
    fc = q / (_ONE + lo + li)
    pdf = q / (_ONE + lo)
    return fc, pdf


def eval3(color, alpha, wo, wi, ng, ns, n_diffuse):
    """f |cos| (3, m) and the solid-angle pdf (m,) of the non-delta lanes:
    DIFFUSE on [0, n_diffuse), GLOSSY on the rest (``eval_terms``, RADIANCE)."""
    m = wo.shape[1]
    ngf, nsf = facing3(wo, ng, ns)
    f = np.empty((3, m), F32)
    pdf = np.empty(m, F32)
    if n_diffuse:
        s = slice(0, n_diffuse)
        w = wi[:, s]
        c = np.maximum(dot3(w, nsf[:, s]), _ZERO)
        c *= _INV_PI32
        c[dot3(w, ngf[:, s]) <= 0] = 0
        pdf[s] = c
        np.multiply(color[:, s], c, out=f[:, s])
    if n_diffuse < m:
        s = slice(n_diffuse, m)
        fc, pdf[s] = _glossy3(alpha[s], wo[:, s], wi[:, s], ngf[:, s], nsf[:, s])
        np.multiply(color[:, s], fc, out=f[:, s])
    return f, pdf


def _vndf3(wo_l, alpha, u1, u2):
    """``ggx_sample_vndf`` for (3, n) lanes."""
    vh = np.stack([alpha * wo_l[0], alpha * wo_l[1], wo_l[2]])
    _normalize3(vh)
    lensq = vh[0] * vh[0] + vh[1] * vh[1]
    big = lensq > F32(1e-20)
    inv = np.where(big, _ONE / np.sqrt(np.maximum(lensq, _TINY32)), _ZERO)
    t1 = np.stack([np.where(big, -vh[1] * inv, _ONE), vh[0] * inv, np.zeros_like(inv)])
    t2 = np.stack([vh[1] * t1[2] - vh[2] * t1[1], vh[2] * t1[0] - vh[0] * t1[2],
                   vh[0] * t1[1] - vh[1] * t1[0]])
    r = np.sqrt(u1)
    phi = _TWO_PI32 * u2
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = F32(0.5) * (_ONE + vh[2])
    p2 = (_ONE - s) * np.sqrt(np.maximum(_ONE - p1 * p1, _ZERO)) + s * p2
    p3 = np.sqrt(np.maximum(_ONE - p1 * p1 - p2 * p2, _ZERO))
    nh = t1 * p1
    nh += t2 * p2
    nh += vh * p3
    ne = np.stack([alpha * nh[0], alpha * nh[1], np.maximum(nh[2], F32(1e-9))])
    return _normalize3(ne)


def sample3(bounds, color, ior, alpha, wo, ng, ns, u, split=None, split_flaw=None):
    """``sample`` (RADIANCE) for (3, n) lanes sorted by kind: ``bounds`` =
    (b0, b1, b2, b3, b4) with DIFFUSE on [b0, b1), GLOSSY [b1, b2), MIRROR
    [b2, b3), GLASS [b3, b4) (``KIND_ORDER``); ``u`` (>= 2 or 3, n) uniforms
    (direction pair, lobe choice).  Returns (wi (3, n), weight (3, n), pdf (n,),
    valid (n,)); the pdf is 0 exactly on the delta lanes (MIRROR, GLASS).

    ``split`` (bool over the GLASS lanes [b3, b4), or None): on those lanes
    both lobes are followed (Fresnel splitting).  The drawn lobe keeps its
    direction, its weight times the probability of drawing it (F or 1 - F);
    the other lobe comes back as a fifth result ``(rows, wi, weight, valid,
    p_drawn)`` (``rows`` index the lanes, where 0 < F < 1; ``p_drawn`` the
    drawn lobe's probability), its weight times its own probability, so the two weights sum to the BSDF's over both lobes and
    the estimate keeps its expectation without the draw's variance.
    ``split_flaw`` (tests only, ``RenderContext.split_flaw``): a deliberately
    wrong split, "drawn" (the drawn lobe keeps its whole weight) or "eta"
    (the other lobe's refraction without its 1/eta^2); the loops know a
    third, "distinct" (repeated lanes summed as if distinct)."""
    b0, b1, b2, b3, b4 = bounds
    branch = None
    n = wo.shape[1]
    ngf, nsf = facing3(wo, ng, ns)
    wi = np.empty((3, n), F32)
    weight = np.empty((3, n), F32)
    pdf = np.zeros(n, F32)
    if b1 > b0:                                       # DIFFUSE: cosine-weighted
        s = slice(b0, b1)
        nf = nsf[:, s]
        u0 = u[0, s]
        r = np.sqrt(u0)
        phi = _TWO_PI32 * u[1, s]
        z = np.sqrt(np.maximum(_ZERO, _ONE - u0))
        t, bb = frame3(nf)
        t *= r * np.cos(phi)
        bb *= r * np.sin(phi)
        t += bb
        t += nf * z
        wi[:, s] = t
        pdf[s] = np.maximum(dot3(t, nf), _ZERO) * _INV_PI32
        weight[:, s] = color[:, s]
    if b2 > b1:                                       # GLOSSY: visible normals
        s = slice(b1, b2)
        nf, w = nsf[:, s], wo[:, s]
        t, bb = frame3(nf)
        wo_l = np.stack([dot3(w, t), dot3(w, bb), dot3(w, nf)])
        hl = _vndf3(wo_l, alpha[s], u[0, s], u[1, s])
        h = t * hl[0]
        h += bb * hl[1]
        h += nf * hl[2]
        d = h * (F32(2.0) * dot3(w, h))
        d -= w
        wi[:, s] = d
        fc, p = _glossy3(alpha[s], w, d, ngf[:, s], nf)
        pdf[s] = p
        pos = p > 0                                   # fc / p, 0 where p = 0 (p >= 0)
        r = fc / (p + ~pos)
        r *= pos
        np.multiply(color[:, s], r, out=weight[:, s])
    if b3 > b2:                                       # MIRROR
        s = slice(b2, b3)
        nf, w = nsf[:, s], wo[:, s]
        d = nf * (F32(2.0) * dot3(w, nf))
        d -= w
        wi[:, s] = d
        weight[:, s] = color[:, s]
    if b4 > b3:                                       # GLASS
        s = slice(b3, b4)
        nf, w = nsf[:, s], wo[:, s]
        entering = dot3(w, ng[:, s]) > 0
        io = ior[s]
        eta = np.where(entering, io, _ONE / io)
        cos_i = np.clip(dot3(w, nf), _ZERO, _ONE)
        F, cos_t = fresnel_dielectric(cos_i.astype(np.float64), eta.astype(np.float64))
        cos_t = cos_t.astype(F32)
        refl = u[2, s] < F
        d_r = nf * (F32(2.0) * cos_i) - w
        d_t = nf * (cos_i / eta - cos_t) - w / eta
        d = np.where(refl, d_r, d_t)
        wi[:, s] = _normalize3(d)
        t_scale = _ONE / (eta * eta)                   # radiance through refraction
        np.multiply(color[:, s], np.where(refl, _ONE, t_scale), out=weight[:, s])
        if split is not None:
            k = np.flatnonzero(split & (F > 0) & (F < 1))     # total reflection: one lobe
            if len(k):
                rk = refl.take(k)
                fk = F.take(k).astype(F32)
                p_drawn = np.where(rk, fk, _ONE - fk)
                rows = k + b3
                if split_flaw != "drawn":
                    weight[:, rows] *= p_drawn
                other = np.where(rk, d_t.take(k, axis=1), d_r.take(k, axis=1))
                w_other = color[:, rows] * np.where(rk, t_scale.take(k) if split_flaw != "eta"
                                                    else _ONE, _ONE)
                w_other *= _ONE - p_drawn
                wi_o = _normalize3(other)
                side_o = dot3(wi_o, ngf[:, rows])
                valid_o = (side_o != 0) & np.isfinite(w_other).all(axis=0)
                branch = (rows, wi_o, w_other, valid_o, p_drawn)
    side = dot3(wi, ngf)
    valid = side > 0
    if b4 > b3:
        valid[b3:b4] |= side[b3:b4] < 0
    valid &= np.isfinite(weight).all(axis=0)
    valid[b0:b2] &= pdf[b0:b2] > 0
    if split is not None:
        return wi, weight, pdf, valid, branch
    return wi, weight, pdf, valid


# -- (3, n) float32 lanes in IMPORTANCE mode (the light paths of LIGHT) ------------
# ``sample`` and ``diffuse_eval`` / ``glossy_terms`` in IMPORTANCE mode, on
# lanes sorted by kind as above: the radiance kernels' directions and pdfs,
# the flux weights with the adjoint factor for shading normals, and no
# 1/eta^2 at refraction (Veach 1997, sec. 5.2-5.3).

_GRAZE32 = F32(1e-12)


def adjoint3(wo, wi, ng, ns):
    """``adjoint_factor`` for (3, n) lanes: |wo.ns| |wi.ng| / (|wo.ng| |wi.ns|),
    0 where the denominator is below 1e-12."""
    num = np.abs(dot3(wo, ns))
    num *= np.abs(dot3(wi, ng))
    den = np.abs(dot3(wo, ng))
    den *= np.abs(dot3(wi, ns))
    ok = den > _GRAZE32
    r = num / (den + ~ok)              # num / den, and 0 where den <= 1e-12 (products:
    r *= ok                            # see _sign3)
    return r


def sample3_importance(bounds, color, ior, alpha, wo, ng, ns, u):
    """``sample`` (IMPORTANCE) for (3, n) lanes sorted by kind (``sample3``'s
    arguments and results): the directions and pdfs of ``sample3``; the
    weights carry the adjoint factor, DIFFUSE lanes whose wo lies below the
    shading hemisphere carry nothing, and refraction does not scale flux."""
    b0, b1, b2, b3, b4 = bounds
    wi, weight, pdf, valid = sample3(bounds, color, ior, alpha, wo, ng, ns, u)
    if b4 > b3:
        weight[:, b3:b4] = color[:, b3:b4]            # flux is not scaled by 1/eta^2
    adj = adjoint3(wo, wi, ng, ns)
    if b1 > b0:
        s = slice(b0, b1)
        _, nsf = facing3(wo[:, s], ng[:, s], ns[:, s])
        adj[s][dot3(wo[:, s], nsf) <= 0] = 0          # light from below the shading side
    weight *= adj
    return wi, weight, pdf, valid


def connect3(color, alpha, wo, wi, ng, ns, n_diffuse):
    """f |cos| (3, m) in IMPORTANCE mode for a fixed pair (wo towards the
    light, wi towards the camera) at the non-delta lanes: DIFFUSE on
    [0, n_diffuse) (``diffuse_eval``), GLOSSY on the rest (``glossy_terms``'
    f with the adjoint factor); no pdfs (LIGHT's camera connections have no
    MIS weight)."""
    m = wo.shape[1]
    ngf, nsf = facing3(wo, ng, ns)
    f = np.empty((3, m), F32)
    if n_diffuse:
        s = slice(0, n_diffuse)
        w, v = wo[:, s], wi[:, s]
        den = np.abs(dot3(w, ng[:, s]))
        c = np.abs(dot3(w, ns[:, s]))
        c *= np.abs(dot3(v, ng[:, s]))
        ok = (den > _GRAZE32) & (dot3(w, nsf[:, s]) > 0) & (dot3(v, ngf[:, s]) > 0)
        c /= den + ~ok                    # c / den, 0 off ok (products: see _sign3)
        c *= ok
        c *= _INV_PI32
        np.multiply(color[:, s], c, out=f[:, s])
    if n_diffuse < m:
        s = slice(n_diffuse, m)
        fc, _ = _glossy3(alpha[s], wo[:, s], wi[:, s], ngf[:, s], nsf[:, s])
        fc *= adjoint3(wo[:, s], wi[:, s], ng[:, s], ns[:, s])
        np.multiply(color[:, s], fc, out=f[:, s])
    return f


def reverse3(alpha, wo, wi, ng, ns, n_diffuse):
    """The reverse pdf (of sampling wo given wi) of the non-delta lanes, as
    (m,) float32: DIFFUSE on [0, n_diffuse) (two-sided Lambert: |wo.ns| / pi
    on wo's facing side), GLOSSY on the rest (``glossy_terms``' ``pdf_rev``);
    0 where wi is not on wo's geometric side (and, Lambert, where wo grazes
    the geometric surface exactly), as BIDIR's (n, 3) forms.  ``_glossy3``
    with the two directions swapped is that pdf (its half vector, D and
    Smith term are symmetric), the side test added."""
    m = wo.shape[1]
    ngf, nsf = facing3(wo, ng, ns)
    rev = np.empty(m, F32)
    if n_diffuse:
        s = slice(0, n_diffuse)
        c = np.maximum(dot3(wo[:, s], nsf[:, s]), _ZERO)
        c *= _INV_PI32
        c *= dot3(wi[:, s], ngf[:, s]) > 0          # products, not np.where (see _sign3)
        c *= dot3(wo[:, s], ng[:, s]) != 0
        rev[s] = c
    if n_diffuse < m:
        s = slice(n_diffuse, m)
        _, p = _glossy3(alpha[s], wi[:, s], wo[:, s], ngf[:, s], nsf[:, s])
        p *= dot3(wi[:, s], ngf[:, s]) > 0
        rev[s] = p
    return rev


def terms3(color, alpha, wo, wi, ng, ns, glossy, mode=RADIANCE):
    """f |cos| (3, m), the pdf of sampling wi from wo and the reverse pdf of
    wo from wi ((m,) float32) of non-delta lanes, ``eval_terms``' values on
    lanes (one facing, the flips as sign products): two-sided
    Lambert on every lane but ``glossy`` (a slice or an index array of the
    GLOSSY lanes; ``alpha`` indexed like the lanes, or None without GLOSSY
    lanes), GGX there (``glossy_terms``: f, pdf_fwd, pdf_rev); IMPORTANCE
    mode: f with the adjoint shading-normal factor.  All three are 0 where
    wi is not on wo's geometric side."""
    d_o = dot3(wo, ng)
    s = _sign3(d_o)
    ngf = ng * s
    nsf = ns * _sign3(dot3(ns, ngf))
    wi_ng = dot3(wi, ng)
    same = s * wi_ng > 0                          # wi . ngf > 0
    ci = dot3(wi, nsf)
    co = dot3(wo, nsf)
    pf = np.maximum(ci, _ZERO)
    pf *= _INV_PI32
    pf *= same                                    # products, not np.where (see _sign3)
    pr = np.maximum(co, _ZERO)
    pr *= _INV_PI32
    pr *= same & (d_o != 0)
    if mode == RADIANCE:
        c = pf
    else:
        den = np.abs(d_o)
        ok = same & (den > _GRAZE32) & (co > 0)
        c = np.abs(co)
        c *= np.abs(wi_ng)
        c /= den + ~ok                            # c / den, 0 off ok
        c *= ok
        c *= _INV_PI32
    f = color * c
    g = glossy
    if alpha is not None and (len(g) if not isinstance(g, slice) else g.stop > g.start):
        a = alpha[g]
        fc, p = _glossy3(a, wo[:, g], wi[:, g], ngf[:, g], nsf[:, g])
        _, q = _glossy3(a, wi[:, g], wo[:, g], ngf[:, g], nsf[:, g])    # the swapped pdf
        q *= same[g]
        if mode != RADIANCE:
            fc *= adjoint3(wo[:, g], wi[:, g], ng[:, g], ns[:, g])
        f[:, g] = color[:, g] * fc
        pf[g] = p
        pr[g] = q
    return f, pf, pr
