"""Shared inputs of the lane-kernel tests (tests/test_lanes.py for the camera
side, tests/test_light_lanes.py for the light side): (n, 3) float64 arrays
as the reference implementations take them, and their (3, n) float32 lanes."""
import numpy as np

from engine.core import bsdf
from engine.core.scene_data import DIFFUSE, GLOSSY

F32 = np.float32


def lanes(a):
    """(n, k) -> (k, n) float32, contiguous: a lane kernel's layout."""
    return np.ascontiguousarray(a.T, F32)


def unit_rows(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def frame_inputs(n, rng):
    """(wo, ng, ns): random unit directions, shading normals tilted off ng."""
    ng = unit_rows(rng, n)
    ns = ng + 0.3 * rng.normal(size=(n, 3))
    ns /= np.linalg.norm(ns, axis=1, keepdims=True)
    return unit_rows(rng, n), ng, ns


def kind_mix(rng, counts=(700, 500, 300, 400)):
    """Lanes sorted by kind (KIND_ORDER: diffuse, glossy, mirror, glass) with
    their frames, colours, IORs, GGX alphas and float32-exact uniforms; ``b``
    the kinds' block bounds, as a sorted batch hands them to ``sample3``."""
    kind = np.repeat(np.array(bsdf.KIND_ORDER), counts)
    n = len(kind)
    wo, ng, ns = frame_inputs(n, rng)
    color = rng.random((n, 3)) * 0.9 + 0.05
    ior = np.full(n, 1.5)
    alpha = np.full(n, 0.2)
    u = rng.random((n, 4)).astype(F32).astype(np.float64)
    b = np.concatenate([[0], np.cumsum(counts)])
    return kind, wo, ng, ns, color, ior, alpha, u, b


def pair_mix(rng, nd=900, ngl=600):
    """Diffuse then glossy lanes with a second direction wi, for the BSDF
    evaluation kernels: (kind, wo, wi, ng, ns, color, alpha)."""
    kind = np.repeat(np.array([DIFFUSE, GLOSSY]), [nd, ngl])
    n = len(kind)
    wo, ng, ns = frame_inputs(n, rng)
    wi = unit_rows(rng, n)
    color = rng.random((n, 3))
    alpha = np.full(n, 0.3)
    return kind, wo, wi, ng, ns, color, alpha
