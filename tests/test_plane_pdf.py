"""p(y|w) at arbitrary world points, as BIDIR's s = 0 and s = 1 weights need it.

BIDIR evaluates ``region.pdf(w, x)`` at a camera vertex x, i.e. at the
projection of x along w, not at a point on the origin plane.  For every
region (DISK, RECT, HULL, BOXES):
- exact: the pdf at a sample moved back along -w to any depth (through the
  scene) equals the pdf ``sample`` returned;
- statistical: on a plane perpendicular to w through the scene (not the
  origin plane) the pdf integrates to 1 (Monte Carlo, 4 standard errors);
- a region whose pdf ignores the projection (distance measured in 3D) fails
  both.
"""
import numpy as np
import pytest

from engine.core import plane

BOX = np.array([[-1.0, -0.5, 0.0], [1.5, 0.5, 0.8]])
OBJ = np.array([[[-1.0, -0.5, 0.0], [-0.2, 0.3, 0.8]], [[0.4, -0.2, 0.0], [1.5, 0.5, 0.5]],
                [[0.0, -0.5, 0.1], [0.6, 0.1, 0.4]]])
KINDS = ("DISK", "RECT", "HULL", "BOXES")


def _dirs(m, seed):
    v = np.random.default_rng(seed).normal(size=(m, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _region(kind):
    return plane.make_region(kind, BOX, OBJ if kind == "BOXES" else None)


class DiskWithout3DProjection(plane.DiskRegion):
    """Wrong: measures |x - c| in 3D instead of in the plane."""

    def pdf(self, w, y):
        w, y = self._args(w, y)
        d = y - self.center
        inside = np.einsum("ij,ij->i", d, d) <= self.radius ** 2
        return np.where(inside, 1.0 / self.area(w), 0.0)


def _wrong_disk():
    r = _region("DISK")
    r.__class__ = DiskWithout3DProjection
    return r


def check_along_lines(region, n=4000, seed=0):
    """pdf(w, y - s w) == sampled pdf for depths s from the origin plane to
    beyond the far side of the box."""
    rng = np.random.default_rng(seed)
    w = _dirs(n, seed)
    y, p = region.sample(w, rng.random((n, 3)))
    depth = rng.uniform(0.0, 3.0 * np.linalg.norm(BOX[1] - BOX[0]), n)
    x = y - depth[:, None] * w
    return np.allclose(region.pdf(w, x), p, rtol=1e-9, atol=0)


def mc_integral_through_scene(region, w, m=40000, seed=1):
    """Integral of pdf(w, .) over a square of the plane perpendicular to w
    through a point inside the box, off its centre along w; the square holds
    the whole region."""
    rng = np.random.default_rng(seed)
    t, b = plane.frame(w)
    R = 1.2 * np.linalg.norm(region.box[1] - region.box[0])
    half = 0.5 * (BOX[1] - BOX[0])
    c = region.center + 0.9 * (np.abs(w) @ half) * w     # near the box's front, still inside
    st, sb = rng.uniform(-R, R, (2, m))
    x = c + st[:, None] * t + sb[:, None] * b
    f = region.pdf(np.broadcast_to(w, (m, 3)), x) * (2 * R) ** 2
    return f.mean(), f.std(ddof=1) / np.sqrt(m)


@pytest.mark.parametrize("kind", KINDS)
def test_pdf_at_points_along_sampled_lines(kind):
    assert check_along_lines(_region(kind))


@pytest.mark.parametrize("kind", KINDS)
def test_pdf_integrates_to_one_on_a_plane_through_the_scene(kind):
    region = _region(kind)
    for i, w in enumerate(_dirs(4, 10)):
        est, se = mc_integral_through_scene(region, w, seed=20 + i)
        assert abs(est - 1.0) < 4 * se + 1e-9, (w, est, se)


@pytest.mark.parametrize("kind", KINDS)
def test_points_in_the_scene_have_positive_pdf(kind):
    region = _region(kind)
    rng = np.random.default_rng(3)
    boxes = OBJ if kind == "BOXES" else BOX[None]
    k = rng.integers(0, len(boxes), 5000)
    x = boxes[k, 0] + rng.random((5000, 3)) * (boxes[k, 1] - boxes[k, 0])
    assert np.all(region.pdf(_dirs(5000, 4), x) > 0)


def test_checks_reject_a_pdf_that_does_not_project():
    wrong = _wrong_disk()
    assert not check_along_lines(wrong)
    zs = []
    for i, w in enumerate(_dirs(4, 10)):
        est, se = mc_integral_through_scene(wrong, w, seed=20 + i)
        zs.append(abs(est - 1.0) / se)
    print(f"3D-distance DISK pdf: |integral - 1| / se = {np.round(zs, 1)}")
    assert min(zs) > 4
