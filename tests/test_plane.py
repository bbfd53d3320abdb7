"""Statistical tests of the plane regions (engine/core/plane.py, DESIGN.md sec. 4, 8).

Each property is checked on the real regions and on a deliberately wrong
variant built here (a subclass swapped in with ``_wrong``), and the same
check must reject the wrong variant:

- samples lie in the region (independent geometry) and the sampled pdf is
  ``region.pdf`` at the sample;  ray origins lie in front of the whole scene
  box                                  <- RECT sampling 5 % too wide,
                                          BOXES starting at the chosen box
- the region covers the projection of every box (pdf > 0 at random points of
  the boxes)                           <- RECT too small, DISK too small,
                                          BOXES missing a box
- histogram of the samples on the plane vs the integral of pdf over each bin
  (fine midpoint grid), chi-square     <- pdf x 1.3, HULL forgetting a face,
                                          BOXES without the overlap count,
                                          DISK with r = R u
- the pdf integrates to 1 (MC over a bounding rectangle, 4 standard errors)
                                       <- pdf x 1.3, BOXES without the count
- areas: HULL = formula = shoelace area of the projected corners' convex hull
  = MC area;  RECT, DISK, BOXES likewise
                                       <- HULL area forgetting a face
- BOXES' c(y) equals an independent polygon count, 2 in an overlap
                                       <- BOXES without the overlap count
- flat and point boxes: finite, area > 0, no floating point warnings
                                       <- the same boxes without padding

All seeds are fixed, so a run is reproducible; thresholds are p > 1e-3 for
the chi-square tests and 4 standard errors for MC integrals.
"""
import copy
import math

import numpy as np
import pytest

from engine.core import plane

P_MIN = 1e-3

# --------------------------------------------------------------------------
# scenes and directions
# --------------------------------------------------------------------------

BOX = np.array([[-1.0, -0.5, 0.0], [2.0, 1.5, 0.7]])
FLAT = np.array([[-1.0, -1.0, 0.3], [1.0, 2.0, 0.3]])          # Sz = 0

SPARSE_SCENE = np.array([[-3.0, -3.0, 0.0], [3.0, 3.0, 2.0]])
SPARSE_OBJS = np.array([
    [[-3.0, -3.0, 0.0], [-1.0, -1.0, 1.0]],
    [[-1.5, -1.5, 0.5], [0.0, 0.0, 2.0]],     # overlaps the first one
    [[2.0, 2.0, 0.0], [3.0, 3.0, 0.0]],       # flat
    [[1.0, -3.0, 0.0], [1.2, -2.8, 0.2]],     # small, apart
])

OVERLAP_SCENE = np.array([[0.0, 0.0, 0.0], [3.0, 3.0, 3.0]])
OVERLAP_OBJS = np.array([[[0.0, 0.0, 0.0], [2.0, 2.0, 2.0]],
                         [[1.0, 1.0, 1.0], [3.0, 3.0, 3.0]]])


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


_rng = np.random.default_rng(20090601)
DIRS = [_unit(d) for d in [
    (0, 0, 1), (0, 0, -1), (1, 0, 0), (0, -1, 0),      # axis-aligned
    (1e-7, -2e-7, 1), (1, 3e-9, -2e-8), (0.6, 0, -0.8),  # near-axis, one zero
    (-0.3, 0.5, 0.81),
]] + [_unit(d) for d in _rng.normal(size=(3, 3))]
DIR_IDS = [f"w{i}" for i in range(len(DIRS))]


def region_for(kind, scene):
    if scene == "box":
        return plane.make_region(kind, BOX)
    if scene == "flat":
        return plane.make_region(kind, FLAT)
    if scene == "sparse":
        return plane.make_region(kind, SPARSE_SCENE, SPARSE_OBJS)
    if scene == "overlap":
        return plane.make_region(kind, OVERLAP_SCENE, OVERLAP_OBJS)
    raise KeyError(scene)


def raw_boxes(region, scene):
    """The unpadded boxes whose projection the region must cover."""
    if region.kind == "BOXES":
        return {"sparse": SPARSE_OBJS, "overlap": OVERLAP_OBJS,
                "box": BOX[None], "flat": FLAT[None]}[scene]
    return {"box": BOX, "flat": FLAT, "sparse": SPARSE_SCENE,
            "overlap": OVERLAP_SCENE}[scene][None]


def raw_scene_box(scene):
    return {"box": BOX, "flat": FLAT, "sparse": SPARSE_SCENE,
            "overlap": OVERLAP_SCENE}[scene]


CASES = [("DISK", "box"), ("DISK", "flat"), ("RECT", "box"), ("RECT", "flat"),
         ("HULL", "box"), ("HULL", "flat"), ("BOXES", "sparse"),
         ("BOXES", "overlap"), ("BOXES", "flat")]
CASE_IDS = [f"{k}-{s}" for k, s in CASES]


def _wrong(region, cls):
    """A copy of ``region`` whose class is the wrong subclass ``cls``."""
    bad = copy.copy(region)
    bad.__class__ = cls
    return bad


# --------------------------------------------------------------------------
# independent geometry and statistics (written for these tests)
# --------------------------------------------------------------------------

def corners(box):
    lo, hi = box
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                     for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def plane_coords(center, w, pts):
    t, b = plane.frame(w)
    d = np.asarray(pts) - center
    return np.stack([d @ t, d @ b], axis=-1)


def convex_hull(p):
    """Counter-clockwise convex hull of 2D points (monotone chain)."""
    p = np.unique(np.round(p, 12), axis=0)
    p = p[np.lexsort((p[:, 1], p[:, 0]))]
    if len(p) < 3:
        return p

    def half(points):
        out = []
        for q in points:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) <= 0:
                    out.pop()
                else:
                    break
            out.append(q)
        return out

    lower, upper = half(p), half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def polygon_area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def in_polygon(poly, q, tol):
    """(m,) bool: points q (m, 2) inside the CCW convex polygon (closed, +tol)."""
    a = poly
    e = np.roll(poly, -1, axis=0) - a
    length = np.linalg.norm(e, axis=1)
    cross = (e[None, :, 0] * (q[:, None, 1] - a[None, :, 1])
             - e[None, :, 1] * (q[:, None, 0] - a[None, :, 0]))
    return np.all(cross >= -tol * length[None, :], axis=1)


def box_polygons(boxes, center, w):
    return [convex_hull(plane_coords(center, w, corners(bx))) for bx in boxes]


def points_in_boxes(boxes, m, rng):
    """m uniform points in each box plus its 8 corners."""
    out = []
    for bx in boxes:
        out.append(bx[0] + rng.random((m, 3)) * (bx[1] - bx[0]))
        out.append(corners(bx))
    return np.concatenate(out)


def bounding_rect(region, w, grow=1e-9):
    """(t0, t1, b0, b1) in the plane frame around region.center that holds
    the whole region (the disk, or the projected corners of every box)."""
    if region.kind == "DISK":
        r = region.radius * (1 + grow)
        return -r, r, -r, r
    q = plane_coords(region.center, w, np.concatenate([corners(bx) for bx in region.boxes]))
    (t0, b0), (t1, b1) = q.min(axis=0), q.max(axis=0)
    gt, gb = grow * (t1 - t0) + 1e-300, grow * (b1 - b0) + 1e-300
    return t0 - gt, t1 + gt, b0 - gb, b1 + gb


def _gamma_q(a, x):
    """Regularised upper incomplete gamma Q(a, x): power series of P for
    x < a + 1, Legendre's continued fraction of Q otherwise."""
    if x <= 0.0:
        return 1.0
    if math.isinf(x):
        return 0.0
    log_pref = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:
        term = total = 1.0 / a
        n = 0
        while abs(term) > 1e-16 * abs(total) and n < 10000:
            n += 1
            term *= x / (a + n)
            total += term
        return max(0.0, 1.0 - total * math.exp(log_pref))
    tiny = 1e-300
    bn = x + 1.0 - a
    c, d = 1.0 / tiny, 1.0 / bn
    h = d
    for i in range(1, 10000):
        an = -i * (i - a)
        bn += 2.0
        d = an * d + bn
        d = tiny if abs(d) < tiny else d
        c = bn + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return min(1.0, h * math.exp(log_pref))


def chi2_sf(x, dof):
    return _gamma_q(0.5 * dof, 0.5 * x)


def bin_probabilities(region, w, rect, nb, sub):
    """Integral of region.pdf over each of nb x nb bins (midpoint rule with
    sub x sub points per bin), independent of the sampler."""
    t0, t1, b0, b1 = rect
    m = nb * sub
    dt, db = (t1 - t0) / m, (b1 - b0) / m
    mt = t0 + (np.arange(m) + 0.5) * dt
    mb = b0 + (np.arange(m) + 0.5) * db
    t, b = plane.frame(w)
    pts = (region.center + mt[:, None, None] * t + mb[None, :, None] * b).reshape(-1, 3)
    f = region.pdf(w, pts).reshape(nb, sub, nb, sub)
    return f.sum(axis=(1, 3)) * dt * db


def chi2_pvalue(region, w, n=60000, seed=1, nb=10, sub=32):
    """The chi-square p-value (``points_pvalue``) of n points from
    ``region.sample`` with (n, 3) uniforms."""
    rng = np.random.default_rng(seed)
    y, _ = region.sample(np.broadcast_to(w, (n, 3)), rng.random((n, 3)))
    return points_pvalue(region, w, y, nb, sub)


def points_pvalue(region, w, y, nb=10, sub=32):
    """Pearson chi-square of the histogram of the points ``y`` (on the plane
    of ``w``) against n * (integral of the pdf over each bin).  Not
    renormalised, so a pdf with the wrong scale fails too.  Bins with
    expected count < 5 are pooled into one cell; if even the pool expects
    < 5 it may hold at most E + 4 sqrt(E) + n / 1000 samples instead of
    entering the statistic: such bins hold slivers thinner than the
    integration grid (a padded flat box seen edge-on next to thick boxes,
    about 1e-4 of the mass), which the midpoint rule misses.  A sample
    outside the rectangle, where the pdf is 0, gives p = 0."""
    n = len(y)
    rect = bounding_rect(region, w)
    q = plane_coords(region.center, w, y)
    H, _, _ = np.histogram2d(q[:, 0], q[:, 1], bins=nb,
                             range=[[rect[0], rect[1]], [rect[2], rect[3]]])
    if H.sum() != n:
        return 0.0
    E = n * bin_probabilities(region, w, rect, nb, sub).ravel()
    O = H.ravel()
    big = E >= 5.0
    chi = float(np.sum((O[big] - E[big]) ** 2 / E[big]))
    cells = int(big.sum())
    o_small, e_small = O[~big].sum(), E[~big].sum()
    if e_small >= 5.0:
        cells += 1
        chi += (o_small - e_small) ** 2 / e_small
    elif o_small > e_small + 4 * math.sqrt(e_small) + n / 1000:
        return 0.0
    return chi2_sf(chi, max(cells - 1, 1))


def mc_integral(region, w, m=100000, seed=2, grow=0.2):
    """Integral of region.pdf over the plane: uniform points in a rectangle
    around the region; returns (estimate, standard error)."""
    t0, t1, b0, b1 = bounding_rect(region, w)
    ct, cb, ht, hb = (t0 + t1) / 2, (b0 + b1) / 2, (t1 - t0) / 2, (b1 - b0) / 2
    ht, hb = ht * (1 + grow), hb * (1 + grow)
    rng = np.random.default_rng(seed)
    st = ct + (2 * rng.random(m) - 1) * ht
    sb = cb + (2 * rng.random(m) - 1) * hb
    t, b = plane.frame(w)
    pts = region.center + st[:, None] * t + sb[:, None] * b
    f = region.pdf(w, pts) * (4 * ht * hb)
    return f.mean(), f.std(ddof=1) / math.sqrt(m)


# --------------------------------------------------------------------------
# wrong variants
# --------------------------------------------------------------------------

class PdfTimes13Hull(plane.HullRegion):
    def pdf(self, w, y):
        return 1.3 * super().pdf(w, y)

    def sample(self, w, u):
        y, p = super().sample(w, u)
        return y, 1.3 * p


class PdfTimes13Disk(plane.DiskRegion):
    def pdf(self, w, y):
        return 1.3 * super().pdf(w, y)


class PdfTimes13Rect(plane.RectRegion):
    def pdf(self, w, y):
        return 1.3 * super().pdf(w, y)


class HullForgetsFaceInSampling(plane.HullRegion):
    """Never samples the face with normal +-e_x (area and pdf unchanged)."""
    def _face_weights(self, wt, k):
        wf = super()._face_weights(wt, k).copy()
        wf[0] = 0.0
        return wf


class HullForgetsFaceInArea(plane.HullRegion):
    """A(w) without the |wx| Sy Sz term."""
    def area(self, w):
        w = np.atleast_2d(w)
        return super().area(w) - np.abs(w[:, 0]) * self.face_areas[0, 0]


class BoxesWithoutOverlapCount(plane.BoxesRegion):
    def count(self, w, y):
        return np.minimum(super().count(w, y), 1)


class BoxesStartAtChosenBox(plane.BoxesRegion):
    """DESIGN's HULL rule applied per box: the face point moved by a margin
    along +w, not past the whole scene box (the leak under a roof)."""
    def _slide(self, w, x):
        return x + self.margin * w


class RectSamplesTooWide(plane.RectRegion):
    """Samples 5 % beyond the rectangle that pdf() and area() describe."""
    def sample(self, w, u):
        u = 0.5 + 1.05 * (np.asarray(u, dtype=np.float64) - 0.5)
        return super().sample(w, u)


class RectTooSmall(plane.RectRegion):
    def _half_extents(self, w):
        ht, hb = super()._half_extents(w)
        return 0.9 * ht, 0.9 * hb


class DiskLinearRadius(plane.DiskRegion):
    """r = R u instead of R sqrt(u): not uniform on the disk."""
    def sample(self, w, u):
        u = np.array(u, dtype=np.float64)
        u[:, 0] = u[:, 0] ** 2
        return super().sample(w, u)


# --------------------------------------------------------------------------
# the checks
# --------------------------------------------------------------------------

def check_in_region(region, w, scene, n=20000, seed=3):
    """Samples: finite, inside the region by independent geometry, sampled
    pdf == region.pdf(y) > 0, and the origin in front of the whole scene box
    (every corner of every box behind it along w), so the ray (y, -w) sees
    every occluder.  Returns a list of failures (empty = pass)."""
    bad = []
    rng = np.random.default_rng(seed)
    wn = np.broadcast_to(w, (n, 3))
    y, p = region.sample(wn, rng.random((n, 3)))
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(p)) and np.all(p > 0)):
        return ["non-finite or zero"]
    if not np.allclose(region.pdf(wn, y), p, rtol=1e-12, atol=0):
        bad.append("sample pdf != pdf(y)")
    size = float(np.max(region.box[1] - region.box[0]))
    q = plane_coords(region.center, w, y)
    if region.kind == "DISK":
        inside = np.hypot(q[:, 0], q[:, 1]) <= region.radius * (1 + 1e-12)
    elif region.kind == "RECT":
        t, b = plane.frame(w)
        ht, hb = np.abs(t) @ region.half, np.abs(b) @ region.half
        inside = (np.abs(q[:, 0]) <= ht * (1 + 1e-12)) & (np.abs(q[:, 1]) <= hb * (1 + 1e-12))
    else:
        polys = box_polygons(region.boxes, region.center, w)
        inside = np.zeros(n, bool)
        for poly in polys:
            inside |= in_polygon(poly, q, 1e-9 * size)
    if not inside.all():
        bad.append(f"{np.count_nonzero(~inside)} samples outside the region")
    occluders = np.concatenate([corners(raw_scene_box(scene))]
                               + [corners(bx) for bx in raw_boxes(region, scene)])
    ahead = (y @ w)[:, None] - (occluders @ w)[None, :]
    if not np.all(ahead > 0):
        bad.append(f"{np.count_nonzero(ahead.min(axis=1) <= 0)} origins not ahead of the scene box")
    return bad


def check_covers(region, w, scene, m=4000, seed=4):
    """Every point of every box projects into the region (pdf > 0)."""
    rng = np.random.default_rng(seed)
    x = points_in_boxes(raw_boxes(region, scene), m, rng)
    return bool(np.all(region.pdf(w, x) > 0))


# --------------------------------------------------------------------------
# tests: frame
# --------------------------------------------------------------------------

def test_frame_is_orthonormal_right_handed():
    rng = np.random.default_rng(5)
    w = rng.normal(size=(20000, 3))
    w = np.concatenate([w, np.eye(3), -np.eye(3), [[0, 0, -1 + 1e-16], [1e-300, 0, -1.0],
                                                   [0.6, 0.8, 0.0], [0.6, 0.8, -0.0]]])
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    t, b = plane.frame(w)
    for a, c in [(t, t), (b, b)]:
        assert np.allclose(np.einsum("ij,ij->i", a, c), 1, atol=1e-12)
    for a, c in [(t, b), (t, w), (b, w)]:
        assert np.allclose(np.einsum("ij,ij->i", a, c), 0, atol=1e-12)
    assert np.allclose(np.cross(t, b), w, atol=1e-12)
    t1, b1 = plane.frame(w[0])
    assert t1.shape == (3,) and np.allclose(t1, t[0]) and np.allclose(b1, b[0])


# --------------------------------------------------------------------------
# tests: samples in the region, origins outside the scene box
# --------------------------------------------------------------------------

@pytest.mark.parametrize("kind,scene", CASES, ids=CASE_IDS)
def test_samples_in_region_and_ahead_of_scene(kind, scene):
    region = region_for(kind, scene)
    for w, wid in zip(DIRS, DIR_IDS):
        assert check_in_region(region, w, scene) == [], (wid, w)


def test_in_region_check_rejects_samples_outside():
    bad = _wrong(region_for("RECT", "box"), RectSamplesTooWide)
    assert all(check_in_region(bad, w, "box") for w in DIRS)


def test_boxes_origin_past_whole_scene_rejects_start_at_chosen_box():
    region = region_for("BOXES", "sparse")
    bad = _wrong(region, BoxesStartAtChosenBox)
    fails = [check_in_region(bad, w, "sparse") for w in DIRS]
    assert sum(bool(f) for f in fails) >= len(DIRS) - 1


def test_boxes_roof_occluder():
    """A small object under a roof in another object's box: with w = +z every
    origin starts above the roof, so the roof shadows the object."""
    obj = np.array([[0.0, 0.0, 0.0], [0.2, 0.2, 0.2]])
    roof = np.array([[-1.0, -1.0, 1.0], [1.0, 1.0, 1.05]])
    scene = np.array([[-1.0, -1.0, 0.0], [1.0, 1.0, 1.05]])
    region = plane.make_region("BOXES", scene, np.stack([obj, roof]))
    w = np.array([0.0, 0.0, 1.0])
    u = np.random.default_rng(6).random((20000, 3))
    y, _ = region.sample(np.broadcast_to(w, (20000, 3)), u)
    assert np.all(y[:, 2] > 1.05)
    # the lines through the small object's top face are counted twice
    on_obj = (np.abs(y[:, 0] - 0.1) < 0.1) & (np.abs(y[:, 1] - 0.1) < 0.1)
    assert on_obj.any() and np.all(region.count(w, y[on_obj]) == 2)
    y_bad, _ = _wrong(region, BoxesStartAtChosenBox).sample(
        np.broadcast_to(w, (20000, 3)), u)
    assert np.any(y_bad[:, 2] < 1.0)


# --------------------------------------------------------------------------
# tests: coverage of the projection of the box(es)
# --------------------------------------------------------------------------

@pytest.mark.parametrize("kind,scene", CASES, ids=CASE_IDS)
def test_region_covers_projection(kind, scene):
    region = region_for(kind, scene)
    for w, wid in zip(DIRS, DIR_IDS):
        assert check_covers(region, w, scene), (wid, w)


def test_coverage_rejects_too_small_regions():
    rect = _wrong(region_for("RECT", "box"), RectTooSmall)
    assert not any(check_covers(rect, w, "box") for w in DIRS)
    disk = region_for("DISK", "box")
    small = _wrong(disk, plane.DiskRegion)
    small.radius = float(np.max(disk.half))          # half the largest side
    misses = [not check_covers(small, w, "box") for w in DIRS]
    assert sum(misses) >= len(DIRS) // 2     # fine only along the short sides
    # BOXES built without the small box must miss its projection
    dropped = plane.make_region("BOXES", SPARSE_SCENE, SPARSE_OBJS[:-1])
    assert not all(check_covers(dropped, w, "sparse") for w in DIRS)


# --------------------------------------------------------------------------
# tests: density matches pdf (chi-square on the plane)
# --------------------------------------------------------------------------

@pytest.mark.parametrize("kind,scene", CASES, ids=CASE_IDS)
def test_histogram_matches_pdf(kind, scene):
    region = region_for(kind, scene)
    for i, (w, wid) in enumerate(zip(DIRS, DIR_IDS)):
        p = chi2_pvalue(region, w, seed=100 + i)
        assert p > P_MIN, (wid, w, p)


def test_chi2_rejects_wrong_variants():
    hull = region_for("HULL", "box")
    for i, w in enumerate(DIRS[::2]):
        assert chi2_pvalue(_wrong(hull, PdfTimes13Hull), w, seed=200 + i) < P_MIN
    # forgetting the x face matters wherever it carries >= 5 % of the area
    forgot = _wrong(hull, HullForgetsFaceInSampling)
    share = [abs(w[0]) * hull.face_areas[0, 0] / hull.area(w)[0] for w in DIRS]
    tested = 0
    for i, (w, s) in enumerate(zip(DIRS, share)):
        if s >= 0.05:
            tested += 1
            assert chi2_pvalue(forgot, w, seed=300 + i) < P_MIN, w
    assert tested >= 4
    boxes = region_for("BOXES", "overlap")
    nocount = _wrong(boxes, BoxesWithoutOverlapCount)
    for i, w in enumerate(DIRS):
        assert chi2_pvalue(nocount, w, seed=400 + i) < P_MIN, w
    disk = _wrong(region_for("DISK", "box"), DiskLinearRadius)
    for i, w in enumerate(DIRS[:4]):
        assert chi2_pvalue(disk, w, seed=500 + i) < P_MIN


def test_chi2_sf_helper():
    for x in (0.1, 1.0, 3.0, 30.0):
        assert chi2_sf(x, 2) == pytest.approx(math.exp(-x / 2), rel=1e-10)
        assert chi2_sf(x, 1) == pytest.approx(math.erfc(math.sqrt(x / 2)), rel=1e-8)
    assert chi2_sf(100.0, 100) == pytest.approx(0.481191, abs=1e-5)


# --------------------------------------------------------------------------
# tests: normalisation
# --------------------------------------------------------------------------

@pytest.mark.parametrize("kind,scene", CASES, ids=CASE_IDS)
def test_pdf_integrates_to_one(kind, scene):
    region = region_for(kind, scene)
    for i, (w, wid) in enumerate(zip(DIRS, DIR_IDS)):
        est, se = mc_integral(region, w, seed=600 + i)
        assert abs(est - 1.0) < 4 * se + 1e-9, (wid, w, est, se)


def test_normalisation_rejects_wrong_variants():
    for region in (_wrong(region_for("HULL", "box"), PdfTimes13Hull),
                   _wrong(region_for("DISK", "flat"), PdfTimes13Disk),
                   _wrong(region_for("RECT", "box"), PdfTimes13Rect),
                   _wrong(region_for("BOXES", "overlap"), BoxesWithoutOverlapCount)):
        for i, w in enumerate(DIRS[::3]):
            est, se = mc_integral(region, w, m=20000, seed=700 + i)
            assert abs(est - 1.0) > 4 * se, (type(region).__name__, w, est, se)
    hull = region_for("HULL", "box")
    forgot = _wrong(hull, HullForgetsFaceInArea)
    for i, w in enumerate(DIRS):
        if abs(w[0]) > 0.1:
            with np.errstate(divide="ignore", invalid="ignore"):
                est, se = mc_integral(forgot, w, seed=800 + i)
            assert not abs(est - 1.0) < 4 * se + 1e-9     # nan (A = 0) fails too


# --------------------------------------------------------------------------
# tests: areas
# --------------------------------------------------------------------------

def hull_formula(box, w):
    Sx, Sy, Sz = box[1] - box[0]
    return abs(w[0]) * Sy * Sz + abs(w[1]) * Sx * Sz + abs(w[2]) * Sx * Sy


def check_hull_area(region, w, seed):
    """area(w) == formula == shoelace area of the projected hexagon, and
    within 4 standard errors of an MC estimate of the hexagon's area."""
    a = region.area(w)[0]
    poly = convex_hull(plane_coords(region.center, w, corners(region.box)))
    exact = [hull_formula(region.box, w), polygon_area(poly)]
    t0, t1, b0, b1 = bounding_rect(region, w, grow=0.1)
    rng = np.random.default_rng(seed)
    m = 100000
    q = np.stack([rng.uniform(t0, t1, m), rng.uniform(b0, b1, m)], axis=1)
    f = in_polygon(poly, q, 0.0) * (t1 - t0) * (b1 - b0)
    mc, se = f.mean(), f.std(ddof=1) / math.sqrt(m)
    return (all(abs(a - e) <= 1e-9 * e for e in exact) and abs(a - mc) < 4 * se + 1e-12)


def test_hull_area_formula_and_measured():
    for scene in ("box", "flat"):
        region = region_for("HULL", scene)
        for i, w in enumerate(DIRS):
            assert check_hull_area(region, w, 900 + i), (scene, w)
    # the padding does not change a box with no degenerate side
    assert np.allclose(region_for("HULL", "box").box, BOX)


def test_hull_area_rejects_forgotten_face():
    forgot = _wrong(region_for("HULL", "box"), HullForgetsFaceInArea)
    for i, w in enumerate(DIRS):
        if abs(w[0]) > 1e-3:
            assert not check_hull_area(forgot, w, 1000 + i), w


def test_rect_disk_boxes_areas():
    W = np.array(DIRS)
    rect = region_for("RECT", "box")
    a = rect.area(W)
    for w, ai in zip(W, a):
        q = plane_coords(rect.center, w, corners(rect.box))
        ref = np.ptp(q[:, 0]) * np.ptp(q[:, 1])
        assert ai == pytest.approx(ref, rel=1e-12)
        assert ai >= hull_formula(rect.box, w) * (1 - 1e-12)
    disk = region_for("DISK", "box")
    R = 0.5 * np.linalg.norm(BOX[1] - BOX[0])
    assert np.allclose(disk.area(W), np.pi * R * R, rtol=1e-12)
    boxes = region_for("BOXES", "sparse")
    for w, ai in zip(W, boxes.area(W)):
        polys = box_polygons(boxes.boxes, boxes.center, w)
        assert ai == pytest.approx(sum(polygon_area(p) for p in polys), rel=1e-9)
    # without object boxes BOXES is HULL
    lone = plane.make_region("BOXES", BOX)
    assert np.allclose(lone.area(W), region_for("HULL", "box").area(W), rtol=1e-12)


# --------------------------------------------------------------------------
# tests: BOXES overlap count
# --------------------------------------------------------------------------

def test_boxes_overlap_count_axis_aligned():
    region = region_for("BOXES", "overlap")
    w = np.array([0.0, 0.0, 1.0])
    y = np.array([[1.5, 1.5, 9.0],      # in both
                  [0.5, 0.5, -4.0],     # only the first
                  [2.5, 2.5, 0.0],      # only the second
                  [2.5, 0.5, 1.0],      # in neither (inside the scene box)
                  [5.0, 5.0, 1.0]])     # outside everything
    assert list(region.count(w, y)) == [2, 1, 1, 0, 0]
    assert region.area(w)[0] == pytest.approx(8.0)
    assert np.allclose(region.pdf(w, y), np.array([2, 1, 1, 0, 0]) / 8.0)
    bad = _wrong(region, BoxesWithoutOverlapCount)
    assert list(bad.count(w, y)) != [2, 1, 1, 0, 0]


def test_boxes_count_matches_polygon_count():
    for scene in ("overlap", "sparse"):
        region = region_for("BOXES", scene)
        bad = _wrong(region, BoxesWithoutOverlapCount)
        rng = np.random.default_rng(11)
        bad_seen = False
        for w in DIRS:
            t0, t1, b0, b1 = bounding_rect(region, w, grow=0.1)
            m = 20000
            q = np.stack([rng.uniform(t0, t1, m), rng.uniform(b0, b1, m)], axis=1)
            t, b = plane.frame(w)
            pts = region.center + q[:, :1] * t + q[:, 1:] * b
            ref = sum(in_polygon(p, q, 0.0).astype(int)
                      for p in box_polygons(region.boxes, region.center, w))
            assert np.array_equal(region.count(w, pts), ref), (scene, w)
            assert ref.max() >= 1
            bad_seen |= not np.array_equal(bad.count(w, pts), ref)
        assert bad_seen


def test_boxes_many_boxes_chunked():
    """Hundreds of boxes: chunked count equals a per-box loop."""
    rng = np.random.default_rng(12)
    lo = rng.uniform(-10, 9, size=(300, 3))
    objs = np.stack([lo, lo + rng.uniform(0.01, 1.0, size=(300, 3))], axis=1)
    scene = np.stack([objs[:, 0].min(axis=0), objs[:, 1].max(axis=0)])
    region = plane.make_region("BOXES", scene, objs)
    w = np.broadcast_to(_unit([0.3, -0.4, 0.7]), (5000, 3))
    old = plane._CHUNK_ELEMS
    try:
        plane._CHUNK_ELEMS = 1 << 12           # force many chunks
        y, p = region.sample(w, rng.random((5000, 3)))
    finally:
        plane._CHUNK_ELEMS = old
    ref = np.zeros(len(y), int)
    for bx in region.boxes:
        single = plane.make_region("HULL", bx)
        ref += single.count(w, y)
    assert np.array_equal(region.count(w, y), ref)
    assert np.allclose(p, ref / region.area(w))


# --------------------------------------------------------------------------
# tests: degenerate boxes
# --------------------------------------------------------------------------

@pytest.mark.parametrize("box", [
    FLAT,                                            # Sz = 0
    np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),    # a segment
    np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]),    # a point
    np.zeros((2, 3)),                                # empty scene bounds
], ids=["flat", "segment", "point", "zero"])
@pytest.mark.parametrize("kind", plane.KINDS)
def test_degenerate_boxes_are_finite(kind, box):
    objs = np.stack([box, box])
    with np.errstate(all="raise"):
        region = plane.make_region(kind, box, objs)
        W = np.array(DIRS)
        a = region.area(W)
        assert np.all(np.isfinite(a)) and np.all(a > 0)
        rng = np.random.default_rng(13)
        n = 2000
        for w in DIRS:
            y, p = region.sample(np.broadcast_to(w, (n, 3)), rng.random((n, 3)))
            assert np.all(np.isfinite(y)) and np.all(np.isfinite(p)) and np.all(p > 0)
            q = region.pdf(w, y)
            assert np.all(np.isfinite(q)) and np.allclose(q, p)
            # the original (unpadded) box projects into the region
            x = points_in_boxes([box], 200, rng)
            assert np.all(region.pdf(w, x) > 0)
            assert np.all(y @ w > (corners(box) @ w).max())


def degenerate_ok(region, box):
    """Finite positive areas and pdfs for every direction, box inside."""
    rng = np.random.default_rng(14)
    a = region.area(np.array(DIRS))
    if not (np.all(np.isfinite(a)) and np.all(a > 0)):
        return False
    for w in DIRS:
        y, p = region.sample(np.broadcast_to(w, (500, 3)), rng.random((500, 3)))
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(p)) and np.all(p > 0)):
            return False
    return True


def test_degenerate_check_rejects_unpadded_box(monkeypatch):
    assert degenerate_ok(plane.make_region("HULL", FLAT), FLAT)
    monkeypatch.setattr(plane, "_pad", lambda boxes, pad: boxes)
    with np.errstate(divide="ignore", invalid="ignore"):
        assert not degenerate_ok(plane.make_region("HULL", FLAT), FLAT)
        assert not degenerate_ok(plane.make_region("RECT", FLAT), FLAT)


def test_flat_box_grazing_direction_area():
    region = region_for("HULL", "flat")
    w = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.8, 0.0]])
    a = region.area(w)
    pad = plane.PAD_FRAC * 3.0
    assert np.allclose(a, [3.0 * pad, 2.0 * pad, 0.6 * 3.0 * pad + 0.8 * 2.0 * pad])


def test_make_region_rejects_bad_input():
    with pytest.raises(ValueError):
        plane.make_region("SPHERE", BOX)
    with pytest.raises(ValueError):
        plane.make_region("HULL", np.array([[0, 0, 0], [np.nan, 1, 1]]))
    with pytest.raises(ValueError):
        plane.make_region("HULL", BOX[::-1])
    with pytest.raises(ValueError):
        plane.make_region("HULL", BOX, margin_frac=0.0)
