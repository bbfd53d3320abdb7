"""The merge's hash grid (engine/core/hashgrid.py) finds exactly the photons a
brute-force search finds: randomized point sets, photons and queries placed
on cell boundaries and at exactly the radius, clustered and flat sets, and
every batch size.  A wrong grid (cells of width r instead of 2r, so the
2 x 2 x 2 block no longer covers the ball) must miss pairs."""
import numpy as np
import pytest

from engine.core import hashgrid


def _pairs(grid, queries, max_pairs=1 << 18):
    out = [np.stack(b, axis=1) for b in grid.pairs(queries, max_pairs)]
    got = np.concatenate(out) if out else np.zeros((0, 2), np.int64)
    return set(map(tuple, got.tolist())), len(got)


def _brute(points, queries, r):
    qi, j = hashgrid.brute_force_pairs(points, queries, r)
    return set(zip(qi.tolist(), j.tolist()))


def _case(rng, kind, n=400, m=150):
    r = float(rng.uniform(0.02, 0.3))
    if kind == "uniform":
        p = rng.uniform(-1, 1, (n, 3))
        q = rng.uniform(-1.2, 1.2, (m, 3))
    elif kind == "boundaries":
        # coordinates on the lattice of cell walls (multiples of the cell
        # width and of r), queries at exactly r from photons along an axis
        cell = 2 * r * (1 + hashgrid.CELL_MARGIN)
        p = rng.integers(-4, 5, (n, 3)) * rng.choice([cell, r, 2 * r], (n, 1))
        axis = np.eye(3)[rng.integers(0, 3, m)]
        q = p[rng.integers(0, n, m)] + axis * r * rng.choice([-1.0, 1.0], (m, 1))
    elif kind == "flat":
        p = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n)]
        q = np.c_[rng.uniform(-1, 1, (m, 2)), rng.choice([0.0, r, -r], m)]
    else:                                                  # clustered, far from the origin
        c = rng.uniform(-50, 50, (5, 3)) + 1000.0
        p = c[rng.integers(0, 5, n)] + rng.normal(0, r, (n, 3))
        q = c[rng.integers(0, 5, m)] + rng.normal(0, r, (m, 3))
    return p, q, r


@pytest.mark.parametrize("kind", ["uniform", "boundaries", "flat", "clustered"])
@pytest.mark.parametrize("seed", range(6))
def test_grid_finds_exactly_the_brute_force_pairs(kind, seed):
    rng = np.random.default_rng(1000 * seed + hash(kind) % 997)
    p, q, r = _case(rng, kind)
    ref = _brute(p, q, r)
    grid = hashgrid.HashGrid(p, r)
    for max_pairs in (1 << 18, 37, 1):
        got, n = _pairs(grid, q, max_pairs)
        assert n == len(got), "a pair was produced twice"
        assert got == ref, (max_pairs, len(got), len(ref))
    if kind == "boundaries":
        assert len(ref) >= len(q) // 2     # most queries have a photon at (rounded) r


def test_hashed_keys_when_the_cell_range_is_huge():
    rng = np.random.default_rng(5)
    p = np.r_[rng.uniform(0, 1, (300, 3)), [[1e13, -1e13, 1e13]]]
    q = np.r_[rng.uniform(0, 1, (100, 3)), [[1e13, -1e13, 1e13]]]
    grid = hashgrid.HashGrid(p, 0.05)
    assert not grid.exact
    assert _pairs(grid, q)[0] == _brute(p, q, 0.05)


def test_empty_inputs_and_bad_radius():
    grid = hashgrid.HashGrid(np.zeros((0, 3)), 0.1)
    assert _pairs(grid, np.zeros((4, 3)))[1] == 0
    grid = hashgrid.HashGrid(np.zeros((4, 3)), 0.1)
    assert _pairs(grid, np.zeros((0, 3)))[1] == 0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="radius"):
            hashgrid.HashGrid(np.zeros((4, 3)), bad)


class CellsOfWidthR(hashgrid.HashGrid):
    """Wrong: cells as wide as the radius, so 2 x 2 x 2 cells cover only
    [q - r, q] along each axis."""

    def __init__(self, points, radius):
        super().__init__(points, radius / 2)
        self.radius, self.r2 = radius, radius * radius


def test_the_check_rejects_cells_that_are_too_small():
    rng = np.random.default_rng(3)
    p, q, r = _case(rng, "uniform")
    ref = _brute(p, q, r)
    got, _ = _pairs(CellsOfWidthR(p, r), q)
    print(f"cells of width r: {len(got)} of {len(ref)} pairs found")
    assert got != ref and got < ref
