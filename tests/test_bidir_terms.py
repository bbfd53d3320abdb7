"""BIDIR's fused BSDF terms (bidir._diffuse_terms) equal bsdf.eval_terms.

The lean version flips the normals once for Lambert lanes and routes GLOSSY
lanes to bsdf.glossy_terms; on random lanes of every kind, both transport
modes, with shading normals tilted away from the geometric ones (so the flips
and the adjoint factor matter), it must give the same f |cos|, forward and
reverse pdfs as the reference to rounding.  A deliberately wrong record (the
reverse pdf taken as the forward one) must not.
"""
import numpy as np
import pytest

from engine.core import bidir as bidir_mod
from engine.core import bsdf
from engine.core.light_tracer import connection_f, dot3, finite_rows, max3
from engine.core.scene_data import DIFFUSE, GLASS, GLOSSY, MIRROR


def _unit(v):
    return v / np.sqrt((v * v).sum(axis=1))[:, None]


def _lanes(n, kinds, seed=3):
    rng = np.random.default_rng(seed)
    ng = _unit(rng.normal(size=(n, 3)))
    ns = _unit(ng + 0.4 * rng.normal(size=(n, 3)))          # tilted shading normals
    wo = _unit(rng.normal(size=(n, 3)))
    wi = _unit(rng.normal(size=(n, 3)))
    kind = rng.choice(kinds, n)
    color = rng.uniform(0.1, 0.9, (n, 3))
    alpha = rng.uniform(0.05, 0.8, n)
    rec = np.column_stack([color, kind.astype(np.float64), alpha])
    return rec, kind, color, alpha, wo, wi, ng, ns


@pytest.mark.parametrize("kinds", [[DIFFUSE], [DIFFUSE, GLOSSY, MIRROR, GLASS], [GLOSSY]])
@pytest.mark.parametrize("mode", [bsdf.RADIANCE, bsdf.IMPORTANCE])
def test_fused_terms_equal_eval_terms(kinds, mode):
    rec, kind, color, alpha, wo, wi, ng, ns = _lanes(4000, kinds)
    f, pf, pr = bidir_mod._diffuse_terms(rec, wo, wi, ng, ns, mode)
    f0, pf0, pr0 = bsdf.eval_terms(kind, color, alpha, wo, wi, ng, ns, mode)
    assert np.allclose(f, f0, rtol=1e-12, atol=1e-15)
    assert np.allclose(pf, pf0, rtol=1e-12, atol=1e-15)
    assert np.allclose(pr, pr0, rtol=1e-12, atol=1e-15)
    # the comparison has teeth: the lanes are not trivially zero, and
    # forward and reverse pdfs differ (a swapped pdf would be caught)
    assert (pf0 > 0).mean() > 0.2 * (kind != MIRROR).mean() * (kind != GLASS).mean()
    assert not np.allclose(pr0, pf0)
    if mode == bsdf.IMPORTANCE:
        fc, _, _ = connection_f(kind, color, alpha, wo, wi, ng, ns, mode)
        assert np.allclose(fc, f0, rtol=1e-12, atol=1e-15)


def test_lane_helpers_equal_numpy_reductions():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(1000, 3)), rng.normal(size=(1000, 3))
    a[3, 1], a[7, 2], a[11, 0], a[12] = np.nan, np.inf, -np.inf, [np.inf, -np.inf, 0.0]
    fin = np.isfinite(a).all(axis=1)
    assert np.array_equal(finite_rows(a), fin)
    assert np.array_equal(max3(a[fin]), a[fin].max(axis=1))
    assert np.isnan(max3(a[3:4]))[0]
    assert np.allclose(dot3(a[fin], b[fin]), np.einsum("ij,ij->i", a[fin], b[fin]), rtol=1e-13)
