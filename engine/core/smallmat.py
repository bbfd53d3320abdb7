"""Inverses of the few small matrices a render needs (the camera's ndc map,
an object's normal matrix, the viewport's pose), one column at a time.

``numpy.linalg.inv`` solves for all columns in one LAPACK call, and with
more than one right-hand side the OpenBLAS that numpy ships wakes its
helper threads, which then spin for about 0.1 s of CPU (measured here: a
2x2, 3x3 or 4x4 ``inv``, or ``solve`` against the identity, cost 0.10-0.11
CPU-seconds on the helper thread; ``solve`` with one vector, ``det``,
``svd`` and ``pinv`` none).  In the process that starts a render (Blender
itself, the workers' parent) that spin takes a core from the render's
workers at its start, every render.  ``numpy.linalg.solve`` with one
column at a time is the same LU factorisation and the same solves.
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
