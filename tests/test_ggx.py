"""GGX (GLOSSY) sampling by visible normals against its pdf (chi-square), and
the identities the integrators rely on (weight = f |cos| / pdf, reciprocity)."""
import numpy as np
import pytest

from engine.core import bsdf
from engine.core.scene_data import GLOSSY

N = 200_000
BINS = (32, 32)          # (z uniform on the upper hemisphere, phi)
SUB = 12                 # midpoint sub-grid per bin for the expected mass


def _wo(theta_deg):
    t = np.radians(theta_deg)
    return np.array([np.sin(t), 0.0, np.cos(t)])


def _ndf_pdf(alpha, wo, wi, ng, ns):
    """Wrong variant: the pdf of sampling the full NDF, D cos_h / (4 |wo.h|),
    i.e. the visible-normal Jacobian G1(wo) |wo.h| / (|wo.n| cos_h) left out."""
    h = wo + wi
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    ch = bsdf.dot(h, ns)
    ok = (bsdf.dot(wi, ns) > 0) & (bsdf.dot(wo, ns) > 0)
    return np.where(ok, bsdf.ggx_d(ch, alpha) * ch / (4 * np.abs(bsdf.dot(wo, h))), 0.0)


def _true_pdf(alpha, wo, wi, ng, ns):
    return bsdf.glossy_terms(np.ones((len(wo), 3)), alpha, wo, wi, ng, ns)[1]


def _chi2(roughness, theta_deg, pdf=_true_pdf, seed=0):
    """z of the chi-square statistic (normal approximation; p ~ 1e-4 at 3.7) of
    sampled directions against the pdf's mass per bin, plus one bin for the
    samples reflected below the horizon (mass 1 - integral over the hemisphere)."""
    alpha = roughness ** 2
    n3 = np.tile([0.0, 0.0, 1.0], (N, 1))
    wo = np.tile(_wo(theta_deg), (N, 1))
    u = np.random.default_rng(seed).random((N, 4))
    kind = np.full(N, GLOSSY)
    a = np.full(N, alpha)
    wi, weight, p, delta, valid = bsdf.sample(kind, np.ones((N, 3)), np.ones(N), wo, n3, n3, u,
                                             alpha=a)
    assert not delta.any()
    up = wi[:, 2] > 0
    assert np.allclose(p[valid], _true_pdf(a[valid], wo[valid], wi[valid], n3[valid], n3[valid]),
                       rtol=1e-6)
    phi = np.mod(np.arctan2(wi[up, 1], wi[up, 0]), 2 * np.pi)
    obs, _, _ = np.histogram2d(wi[up, 2], phi, bins=BINS, range=[[0, 1], [0, 2 * np.pi]])
    gz, gp = BINS[0] * SUB, BINS[1] * SUB
    Z, P = np.meshgrid((np.arange(gz) + 0.5) / gz, (np.arange(gp) + 0.5) / gp * 2 * np.pi,
                       indexing="ij")
    r = np.sqrt(1 - Z.ravel() ** 2)
    d = np.stack([r * np.cos(P.ravel()), r * np.sin(P.ravel()), Z.ravel()], -1)
    m = len(d)
    vals = pdf(np.full(m, alpha), np.tile(_wo(theta_deg), (m, 1)), d,
               np.tile([0.0, 0.0, 1.0], (m, 1)), np.tile([0.0, 0.0, 1.0], (m, 1)))
    mass = (vals * (2 * np.pi / (gz * gp))).reshape(BINS[0], SUB, BINS[1], SUB).sum(axis=(1, 3))
    exp = np.append(mass.ravel(), max(1.0 - mass.sum(), 0.0)) * N
    obs = np.append(obs.ravel(), (~up).sum())
    keep = exp > 5
    chi2 = ((obs[keep] - exp[keep]) ** 2 / exp[keep]).sum()
    # Expected mass that falls in bins too small to test counts as a bin of its own.
    rest_o, rest_e = obs[~keep].sum(), exp[~keep].sum()
    dof = keep.sum() - 1
    if rest_e > 5:
        chi2 += (rest_o - rest_e) ** 2 / rest_e
        dof += 1
    return (chi2 - dof) / np.sqrt(2 * dof)


CASES = [(r, t) for r in (0.3, 0.6, 1.0) for t in (0.0, 45.0, 80.0)]


@pytest.mark.parametrize("roughness,theta", CASES)
def test_ggx_vndf_chi_square(roughness, theta):
    assert _chi2(roughness, theta) < 3.7


@pytest.mark.parametrize("roughness,theta", [(0.3, 45.0), (0.6, 60.0), (0.6, 80.0), (1.0, 45.0)])
def test_chi_square_rejects_pdf_without_vndf_jacobian(roughness, theta):
    # (At normal incidence the two pdfs coincide: G1(n) = 1 and wo.h = cos_h.)
    assert _chi2(roughness, theta, pdf=_ndf_pdf) > 3.7


def _random_pairs(n, seed):
    rng = np.random.default_rng(seed)
    def hemi():
        v = rng.normal(size=(n, 3))
        v[:, 2] = np.abs(v[:, 2])
        return v / np.linalg.norm(v, axis=1, keepdims=True)
    return hemi(), hemi()


def test_glossy_reciprocity_and_weight_identity():
    n = 4000
    wo, wi = _random_pairs(n, 1)
    ng = np.tile([0.0, 0.0, 1.0], (n, 1))
    a = np.full(n, 0.2)
    f1, pf, pr = bsdf.glossy_terms(np.ones((n, 3)), a, wo, wi, ng, ng)
    f2, pf2, pr2 = bsdf.glossy_terms(np.ones((n, 3)), a, wi, wo, ng, ng)
    # f(wo, wi) = f(wi, wo): f|cos_i| / cos_i == f|cos_o| / cos_o
    assert np.allclose(f1[:, 0] / wi[:, 2], f2[:, 0] / wo[:, 2], rtol=1e-9)
    assert np.allclose(pf, pr2) and np.allclose(pr, pf2)
    # Sample weights are f |cos| / pdf at the sampled direction, in both modes.
    ns = wo * 0.0 + np.array([0.1, 0.0, 1.0]) / np.sqrt(1.01)        # a tilted shading normal
    u = np.random.default_rng(2).random((n, 4))
    for mode in (bsdf.RADIANCE, bsdf.IMPORTANCE):
        d, w, p, _, ok = bsdf.sample(np.full(n, GLOSSY), np.full((n, 3), 0.7), np.ones(n), wo, ng,
                                     ns, u, mode, alpha=a)
        f, p2, _ = bsdf.glossy_terms(np.full((n, 3), 0.7), a, wo, d, ng, ns, mode)
        assert ok.sum() > n // 2
        assert np.allclose(p[ok], p2[ok]) and np.allclose(w[ok], f[ok] / p2[ok, None])


def test_glossy_albedo_bounded():
    """The single-scattering albedo E[weight] is at most 1 and falls with roughness."""
    n = 100_000
    ng = np.tile([0.0, 0.0, 1.0], (n, 1))
    wo = np.tile(_wo(30.0), (n, 1))
    u = np.random.default_rng(5).random((n, 4))
    alb = []
    for r in (0.1, 0.5, 1.0):
        _, w, _, _, ok = bsdf.sample(np.full(n, GLOSSY), np.ones((n, 3)), np.ones(n), wo, ng, ng, u,
                                     alpha=np.full(n, r * r))
        alb.append(w[:, 0].mean())
    assert alb[0] <= 1.0 + 1e-9 and alb[0] > 0.98
    assert alb[0] > alb[1] > alb[2] > 0.25          # about 0.9995, 0.90, 0.335 at 30 degrees
