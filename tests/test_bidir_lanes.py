"""BIDIR's lane kernels ((3, n) float32, issue 11) against the (n, 3) float64
references they replace: ``bsdf.terms3`` (f |cos|, forward and reverse pdf
of a fixed pair, both transport modes: the connections and NEE) and
``bsdf.reverse3`` (the reverse pdf of a sampled direction: the MIS update
and the t = 1 splat) against ``bsdf.eval_terms``.

Deterministic checks: the same inputs through both, equal to float32
precision; each is shown to catch a deliberately wrong kernel call (the
other transport mode, the forward pdf for the reverse one).
"""
import numpy as np
import pytest

from engine.core import bsdf
from engine.core.scene_data import DIFFUSE, GLOSSY

from lane_inputs import lanes, pair_mix

F32 = np.float32
TOL = dict(rtol=2e-3, atol=1e-5)


def _unsorted(rng, n=1500):
    """Diffuse and glossy lanes interleaved (the light ends of connections
    come in any order): (kind, wo, wi, ng, ns, color, alpha)."""
    kind, wo, wi, ng, ns, color, alpha = pair_mix(rng, n // 2, n - n // 2)
    p = rng.permutation(n)
    return tuple(a[p] for a in (kind, wo, wi, ng, ns, color, alpha))


@pytest.mark.parametrize("layout", ["sorted", "unsorted"])
@pytest.mark.parametrize("mode", [bsdf.RADIANCE, bsdf.IMPORTANCE])
@pytest.mark.parametrize("wrong", [False, True])
def test_terms3_is_eval_terms(layout, mode, wrong):
    """``wrong``: the kernel called in the other transport mode."""
    rng = np.random.default_rng(21)
    if layout == "sorted":
        kind, wo, wi, ng, ns, color, alpha = pair_mix(rng, 900, 600)
        glossy = slice(900, len(kind))
    else:
        kind, wo, wi, ng, ns, color, alpha = _unsorted(rng)
        glossy = np.flatnonzero(kind == GLOSSY)
    f, pf, pr = bsdf.eval_terms(kind, color, alpha, wo, wi, ng, ns, mode)
    other = bsdf.IMPORTANCE if mode == bsdf.RADIANCE else bsdf.RADIANCE
    f3, pf3, pr3 = bsdf.terms3(lanes(color), alpha.astype(F32), lanes(wo), lanes(wi), lanes(ng),
                               lanes(ns), glossy, other if wrong else mode)
    assert pf3.dtype == F32 and f3.shape == (3, len(kind))
    # teeth: lanes of both kinds carry values, and forward and reverse pdfs differ
    for k in (DIFFUSE, GLOSSY):
        assert (pf[kind == k] > 0).mean() > 0.2
    assert not np.allclose(pf, pr, **TOL)
    assert np.allclose(pf3, pf, **TOL) and np.allclose(pr3, pr, **TOL)
    assert np.allclose(f3.T, f, **TOL) != wrong


@pytest.mark.parametrize("wrong", [False, True])
def test_reverse3_is_the_reverse_pdf(wrong):
    """``wrong``: the forward pdf (eval3's) taken for the reverse one."""
    nd = 900
    kind, wo, wi, ng, ns, color, alpha = pair_mix(np.random.default_rng(22), nd, 600)
    _, pf, pr = bsdf.eval_terms(kind, color, alpha, wo, wi, ng, ns, bsdf.RADIANCE)
    if wrong:
        _, r3 = bsdf.eval3(lanes(color), alpha.astype(F32), lanes(wo), lanes(wi), lanes(ng),
                           lanes(ns), nd)
    else:
        r3 = bsdf.reverse3(alpha.astype(F32), lanes(wo), lanes(wi), lanes(ng), lanes(ns), nd)
    assert (pr > 0).mean() > 0.2 and (pr[nd:] > 0).mean() > 0.2
    assert np.allclose(r3, pr, **TOL) != wrong
