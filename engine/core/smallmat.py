"""Small linear algebra without numpy's BLAS: the inverses of the few small
matrices a render needs (the camera's ndc map, an object's normal matrix,
the viewport's pose), one column at a time, and the dot products of many
3-vectors with one (``dot_rows``).

``numpy.linalg.inv`` solves for all columns in one LAPACK call, and with
more than one right-hand side the OpenBLAS that numpy ships wakes its
helper threads, which then spin for about 0.1 s of CPU (measured here: a
2x2, 3x3 or 4x4 ``inv``, or ``solve`` against the identity, cost 0.10-0.11
CPU-seconds on the helper thread; ``solve`` with one vector, ``det``,
``svd`` and ``pinv`` none).  In the process that starts a render (Blender
itself, the workers' parent) that spin takes a core from the render's
workers at its start, every render.  ``numpy.linalg.solve`` with one
column at a time is the same LU factorisation and the same solves.

The same spin follows an (n, 3) @ (3,) product for large n (a gemv: 0.10
CPU-s after one at n = 76,800, ``bench/bench_parent.py``), which the
kernels would run on every batch on threads (the fallback, the Rendered
viewport, in Blender's own process); ``dot_rows`` sums the three products
instead, in the workers too, so both give the same image.
"""
from __future__ import annotations

import numpy as np


def inverse(m) -> np.ndarray:
    """The inverse of a small square matrix (float64); raises
    ``numpy.linalg.LinAlgError`` for a singular one, as ``inv`` does."""
    m = np.asarray(m, np.float64)
    n = m.shape[0]
    if m.shape != (n, n):
        raise np.linalg.LinAlgError(f"expected a square matrix, got {m.shape}")
    out = np.empty((n, n))
    e = np.zeros(n)
    for j in range(n):
        e[:] = 0.0
        e[j] = 1.0
        out[:, j] = np.linalg.solve(m, e)
    return out


def dot_rows(a, v) -> np.ndarray:
    """``a @ v`` for ``a`` of shape (..., 3) and a 3-vector ``v``, as
    ``(a0 v0 + a1 v1) + a2 v2`` elementwise (no BLAS call: see above).  Fast
    where the last axis is the slow one (the (n, 3) views of (3, n) rows);
    for a C-order (n, 3) array it reads three strided columns."""
    a = np.asarray(a)
    out = a[..., 0] * v[0]
    out += a[..., 1] * v[1]
    out += a[..., 2] * v[2]
    return out


def sum_rows(a) -> np.ndarray:
    """``a @ (1, 1, 1)`` for (n, 3) ``a``: ``(a0 + a1) + a2`` (no BLAS, and
    no products by one)."""
    out = a[:, 0] + a[:, 1]
    out += a[:, 2]
    return out


def rotate_rows(m, x) -> np.ndarray:
    """``m @ x`` for a 3x3 ``m`` and (3, n) rows ``x`` (in ``x``'s dtype),
    row by row, without BLAS (a large gemm wakes OpenBLAS's threads too)."""
    m = np.asarray(m, x.dtype)
    out = np.empty_like(x)
    for i in range(3):
        np.multiply(x[0], m[i, 0], out=out[i])
        out[i] += x[1] * m[i, 1]
        out[i] += x[2] * m[i, 2]
    return out


def times_matrix(a, m) -> np.ndarray:
    """``a @ m`` for ``a`` of shape (..., 3) and a 3x3 ``m``, without BLAS:
    each column of the result by ``dot_rows``."""
    a = np.asarray(a)
    out = np.empty(a.shape[:-1] + (3,), np.result_type(a, m))
    for j in range(3):
        out[..., j] = dot_rows(a, m[:, j])
    return out
