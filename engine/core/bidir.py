"""BIDIR: bidirectional path tracing with plane-sampled emission (DESIGN.md sec. 11).

Per pass, one camera subpath per pixel sample and one light subpath per
pixel; the light subpath of lane ``l`` is the one every vertex of camera
lane ``l`` connects to (one light subpath per camera path, as in SmallVCM).
Strategies, counted like pbrt's BDPT (s light vertices including the
environment, t camera vertices including the pinhole, path depth
k = s + t - 2 surface vertices):

- s = 0: the camera path escapes to the environment;
- s = 1: next event estimation to the environment (LUMINANCE) at every
  diffuse camera vertex;
- s >= 2, t >= 2: a diffuse light vertex connected to a diffuse camera vertex
  (geometry term, both BSDFs, adjoint shading-normal factor on the light side);
- t = 1: every diffuse light vertex connected to the pinhole and splatted
  (DESIGN.md sec. 5; N = light subpaths per pass = pixels).

Sun lamps (lights.py) are further lights beside the environment: a photon
comes from light j with the split's probability Q_j, NEE picks light j with
P_j, and each light enters the weights with its own p_e = Q_j p_j(w) p(y|w)
and p_d = P_j p_j(w) (``_sun_emission``, ``_escape_suns``, ``_nee``).

Weights: the balance heuristic by default, or the power heuristic
(``settings.bidir_heuristic``; measured a tie overall, see settings.py),
through the recursive quantities of Georgiev et al., "Implementing Vertex
Connection and Merging" (2012): every subpath vertex carries

    dVCM  the reverse-pdf partial sum that ends at this vertex,
    dVC   the partial sum of all strategies further back along the subpath,

(each already raised to the heuristic's exponent), updated in O(1) per
vertex.  The environment is SmallVCM's background light with the disk
replaced by the plane region:

    emission pdf   p_e(w, x) = p(w) p(y|w),  y the projection of x along w,
    direct pdf     p_nee(w)  (LUMINANCE, solid angle),
    first light vertex area density  p_e |cos theta_x|  (no distance term).

Delta vertices (MIRROR, GLASS) are never connected; at them dVCM becomes 0
and dVC only picks up the outgoing cosine (their pdf ratios cancel).

Decisions written down here (DESIGN.md asks for it):
- Measure conversions (solid angle <-> area) use geometric normals; BSDF
  values and BSDF pdfs use the shading normals, as the other integrators do.
- Russian roulette does not enter the weights.  Any weights that sum to one
  over the strategies that can produce a path, and are 0 where a strategy
  cannot, give an unbiased sum; the weights here are functions of the path
  alone, so every strategy computes the same values for the same path.
- Path length: every strategy stops at k <= max_bounces + 1 surface vertices,
  the limit of PATH and LIGHT, so for each k all k + 2 strategies exist.
- The plane pdf p(y|w) used by the camera-side weights (s = 0, s = 1) comes
  from ``self.pdf_region.pdf(w, x)``; the light side uses the pdf returned by
  ``region.sample``.  Both are the same region object; the tests swap
  ``pdf_region`` to show that a mismatch is caught.

Random numbers come from the project's sampler (``sampler.py``), laid out
as its module docstring says: the camera subpath of lane l is a camera
stream (lane = pixel, index = pass: film jitter at 0, NEE at
``camera_nee(v)``, BSDF direction, lobe and roulette at ``bsdf_dims(v)``),
the light subpath of lane l a light stream (lane 0, index = the photon
number pass x pixels + pixel: the 4D emission draw at ``EMISSION`` exactly
as LIGHT's, BSDF at ``bsdf_dims(v)``).  A ``numpy.random.Generator`` is
still accepted for both (fresh numbers per draw).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import bsdf, plane
from . import sampler as smp
from .path_tracer import RR_START
from .lights import EmissionSplit, _choose32
from .texture import surface_color3
from .path_tracer import _sort_by_kind, _survival, _tables, sample_split
from .environment import (eval_and_pdf3, lanes_env, lanes_sampler, luminance, put_cols,
                          sampled_radiance3)
from .light_tracer import FLUX32_MAX, add_rgb, add_rgb3, finite_rows, max3, splat_fields


F32 = np.float32


MAX_STRATEGY_DEPTH = 4          # per-strategy images for path depths k = 0 .. 4
_TINY = 1e-12

# Fractions of the passes with light subpaths whose error the pilot predicts
# and among which it chooses (LightFractionPilot.decide).
LIGHT_FRACTIONS = (0.0, 1.0 / 16, 1.0 / 8, 1.0 / 4, 1.0 / 2, 1.0)
# A c > 0 is chosen only if its predicted error x cost is below c = 0's by this
# factor: the prediction treats samples as independent, while c = 0 (PATH's
# loop under Owen-scrambled Sobol) converges faster than 1/N (PATH SOBOL over
# RANDOM relMSE at equal time, chart of 2026-12-15 18:23 UTC: 0.04-0.94,
# median 0.21, on the 11 scenes without caustics), so near a tie the
# camera-only estimator is the better bet.
QMC_MARGIN = 1.25
# The pilot's choice from all passes but its last is a guess the workers may
# run ahead on (renderer._Jobs.guess) only where its runner-up's predicted
# error x cost is at least this many times the choice's, both over c and over
# K: on the demo scene the two-pass runner-up is within 4 % and the third
# pass changes c and K, on the 1M grid it is 1.56x off and c = 0, K = 1 hold
# (``bench/bench_pilot_guess.py``)
GUESS_MARGIN = 1.25
# The same median as a factor on the predicted error of the pixels not behind
# a mirror or glass when K (CAMERA_MULTIPLICITIES) is weighed against it: the
# pilot's variance is that of independent samples, but there the camera
# strategies run on Sobol and converge faster, while behind glass the light
# comes in rare spikes (a caustic that only camera paths sample) that converge
# as random samples do.  Unscaled, the other pixels' error was overcounted
# about 5x, so K stopped at 1-4 where 8 renders the caustic best
# (``bench/bench_equal_time.py --methods BIDIR:1:8,BIDIR``, caustic, 8 seeds).
QMC_SMOOTH_GAIN = 0.21
# passes at c = 1 before the choice (at least 2: a variance; 3: a median of
# the passes that one rare bright sample does not move, LightFractionPilot)
PILOT_PASSES = 3
PILOT_MIN_SAMPLES = 8           # fewer samples: no pilot (c = 1), it would cost 3 of 7 or more
# The pilot's cost model, microseconds of one core per counted unit (least
# squares over 72 renders: 8 bench scenes at 80x60, 160x120 and 320x240,
# c = 0, 1/4, 1, 4 spp, one thread; ``bench/bench_bidir.py caustic sky_sun
# furnace mirror sparse interior caustic_glass textured --work``, refitted
# 2026-12-16 03:20 UTC after Fresnel splitting and pass groups; the model is
# within 0.58-1.57x of each measured time, textured's texel lookups and
# caustic_glass's split lanes the most underestimated): per camera sample,
# camera vertex (with its NEE) and camera bounce (its fixed numpy cost) on
# PATH's loop (c = 0) and on BIDIR's; per light vertex or splat, connection
# pair and light-side call sequence (a light loop iteration, or a camera
# bounce's connections), paid in the passes with light subpaths.  (The fit
# of 2026-12-15 19:23: 0.27, 0.34, 1370; 0.34, 0.62, 1750; 0.63, 0, 1110.)
COST_PATH_SAMPLE = 0.44
COST_PATH_VERTEX = 0.42
COST_PATH_CALL = 1340.0
COST_BIDIR_SAMPLE = 0.80
COST_BIDIR_VERTEX = 0.56
COST_BIDIR_CALL = 1970.0
COST_LIGHT_VERTEX = 0.63
COST_LIGHT_CALL = 1130.0
COST_PAIR = 0.14
REL_EPS = 1e-2                  # as bench/metrics.rel_mse
# Camera samples per pass of a pixel whose camera ray meets a mirror or glass
# first, among which the pilot chooses (LightFractionPilot.decide, renderer
# ``camera_lanes``): there the light reaches the camera through a delta
# vertex, which no light subpath connects to, so c does not reduce that
# pixel's error and more camera samples do.
CAMERA_MULTIPLICITIES = (1, 2, 4, 8)
# The pilot's per-pixel denominator never falls below the mean of its
# neighbourhood (the pilot mean box-filtered over this many pixels square).
PILOT_DENOMINATOR_BOX = 9


def light_only_light(scene) -> bool:
    """True if the scene has light that only light subpaths can carry: a
    delta sun (angle 0) and a mirror or glass surface, so a caustic of the
    sun (a path L S ... that no camera strategy samples).  Such scenes keep
    c = 1: at c = 0 that light would be missing, and a pilot of two passes
    can miss a small caustic, so its prediction cannot be trusted to see it."""
    from .lights import Sun
    delta = any(Sun(sd).delta and float(sd.strength) > 0 for sd in scene.suns)
    used = np.unique(np.asarray(scene.material, np.int64))
    return delta and bool(bsdf.is_delta(np.asarray(scene.materials.kind)[used]).any())


def light_pass(seed: int, pass_index: int, c: float) -> bool:
    """Whether pass ``pass_index`` traces light subpaths at fraction c: a
    stratified schedule, pass p has them iff floor((p + 1) c + phi) >
    floor(p c + phi) with an offset phi in [0, 1) hashed from the seed.  Each
    pass has them with probability c over phi (what the 1/c in the flux needs),
    and any P consecutive passes hold floor(c P) or ceil(c P) of them.  Whole
    passes, not lanes: a pass without light subpaths skips the light loop's
    fixed numpy cost, which lane thinning would still pay."""
    if c >= 1.0:
        return True
    if c <= 0.0:
        return False
    return light_pass_index(seed, int(pass_index) + 1, c) > light_pass_index(seed, pass_index, c)


def light_pass_index(seed: int, pass_index: int, c: float) -> int:
    """How many of the passes before ``pass_index`` trace light subpaths at
    fraction c (``light_pass``'s schedule: floor(p c + phi)), so the k-th
    pass with light subpaths draws them from the k-th block of the light
    sequence.  The light subpaths of the first K such passes are then the
    sequence's first K blocks, stratified as a whole as at c = 1 (issue 9's
    low-discrepancy light paths); numbering them by the pass index would
    scatter them over the sequence and lose that.  At c = 1: the pass index."""
    p = int(pass_index)
    if c >= 1.0:
        return p
    if c <= 0.0:
        return 0
    phi = smp.mix_int(int(seed) * 0x2C1B3C6D + 0x1D872B41) / 2.0 ** 32
    return int(np.floor(p * c + phi))


# --------------------------------------------------------------------------
# strategies for the per-strategy images (pbrt's (s, t) naming)
# --------------------------------------------------------------------------

def strategy_list(max_depth=MAX_STRATEGY_DEPTH):
    """[(s, t)] for depth k = s + t - 2 = 0 .. max_depth; k = 0 is (0, 2) only."""
    out = [(0, 2)]
    for k in range(1, max_depth + 1):
        out += [(s, k + 2 - s) for s in range(0, k + 2)]
    return out


STRATEGIES = strategy_list()
_SID = {st: i for i, st in enumerate(STRATEGIES)}
REST = len(STRATEGIES)          # bucket for depths above MAX_STRATEGY_DEPTH
MERGE_BUCKETS = MAX_STRATEGY_DEPTH + 1      # VCM's merges by depth 1 .. 4, then the rest


def _sid(s, t):
    """Strategy index array for (s, t) arrays (REST beyond the listed depths)."""
    s = np.asarray(s)
    t = np.asarray(t)
    k = s + t - 2
    # index of (s, t) in STRATEGIES: depths before k hold 1 + sum_{j<k} (j + 2)
    base = np.where(k == 0, 0, 1 + (k - 1) * (k + 4) // 2)
    return np.where(k <= MAX_STRATEGY_DEPTH, base + s, REST)


@dataclass
class BidirBatch:
    radiance: np.ndarray       # (n, 3) camera-side estimate per lane (s = 0, s = 1, inner)
    image: np.ndarray          # (pixels, 3) summed t = 1 splats (divide by N later)
    paths: int                 # light subpaths traced
    reached_camera: int        # light subpaths with an unoccluded splat
    strategy_camera: np.ndarray = None     # (n, S + 1, 3) per-strategy radiance, or None
    strategy_splat: np.ndarray = None      # (pixels, S + 1, 3) per-strategy splats, or None
    strategy_merge: np.ndarray = None      # (n, MERGE_BUCKETS, 3) merged radiance per lane
                                           # by path depth (VCM), or None
    counts: dict = field(default_factory=dict)
    nonfinite: int = 0         # splats dropped because they were NaN or Inf
    moments: np.ndarray = None             # (n, len(LIGHT_FRACTIONS)) pilot moments per lane
    moment_pix: np.ndarray = None          # (m,) the pixels of the splats' pilot moments
    moment_val: np.ndarray = None          # (m, len(LIGHT_FRACTIONS)) their moments
    work: tuple = (0, 0, 0, 0, 0, 0)       # counted work (_Accum.work), the pilot's cost model
    first_delta: np.ndarray = None         # (n,) the pilot's lanes whose first vertex is delta
    lane_vertices: np.ndarray = None       # (n,) the pilot's camera vertices per lane
    # the splat image as rows (renderer.sparse_splats; ``image`` is then None):
    # the pixels with a nonzero splat sum, increasing, and their sums
    image_pix: np.ndarray = None
    image_rows: np.ndarray = None

    def moment_totals(self):
        """The pilot's moments summed over the batch's pixels, per candidate c."""
        return self.moments.sum(axis=0) + self.moment_val.sum(axis=0)


def choose_fraction(eff) -> float:
    """The light fraction for predicted error x cost ``eff`` per c of
    LIGHT_FRACTIONS: the c > 0 of least ``eff`` if it is below c = 0's by
    QMC_MARGIN, else 0 (non-finite entries never win)."""
    eff = np.where(np.isfinite(eff), eff, np.inf)
    i0 = LIGHT_FRACTIONS.index(0.0)
    best = min((i for i in range(len(LIGHT_FRACTIONS)) if i != i0), key=lambda i: eff[i])
    return float(LIGHT_FRACTIONS[best]) if eff[best] * QMC_MARGIN < eff[i0] else 0.0


class LightFractionPilot:
    """Chooses BIDIR's light subpath probability c per render (efficiency-aware
    allocation in the spirit of Grittmann et al. 2022, "Efficiency-aware
    multiple importance sampling for bidirectional rendering algorithms").

    Light subpaths in only a fraction c of the passes (``light_pass``) scale
    the sample count of every strategy that needs one (t = 1 and the
    connections) by c, while s = 0 and s = 1 keep theirs; the balance
    heuristic with those counts stays unbiased for any c in [0, 1].  The first
    ``passes`` passes run at c = 1.  For a contribution F of a path whose
    weights give the camera-only strategies the share q of the denominator,
    the same path under c contributes F / (q + c (1 - q)), and its second
    moment per pass is estimated by E[F^2 / (q + c (1 - q))] over the pilot's
    samples (the pilot's density is the c = 1 denominator).  Per pixel
    (luminance):

        V(c) = V(1) + M(c) - M(1),   V(1) the pilot passes' sample variance,
        E(c) = sum over pixels of V(c) / (I^2 + REL_EPS)    (relMSE per pass),
               I the median of the pilot's passes,
        cost(0) = COST_PATH_SAMPLE samples + COST_PATH_VERTEX camera vertices
                  + COST_PATH_CALL bounces   (PATH's loop),
        cost(c) = COST_BIDIR_SAMPLE samples + COST_BIDIR_VERTEX camera vertices
                  + COST_BIDIR_CALL bounces
                  + c (COST_LIGHT_VERTEX light vertices + COST_PAIR
                       connection pairs + COST_LIGHT_CALL light-side calls)
                  (c of the passes),

    and the choice is the c > 0 of least cost(c) E(c) if that is below
    cost(0) E(0) / QMC_MARGIN, else c = 0 (cost E: the relMSE at equal time,
    up to a constant).  (Until the light passes kept the light sequence's
    order, ``light_pass_index``, and the workers stopped idling on passes of
    unequal cost, only 0 or 1 was chosen: the intermediate fractions rendered
    up to 2x worse than predicted.)  The prediction leaves out Sobol's faster
    convergence of the camera strategies, and the cost model is within
    0.65-1.47x.  It also misses rare paths that two passes do not see:
    textured's c = 0 fireflies (a Sun lamp seen in rough metal), so it
    keeps c = 0 there where c = 1/4 renders 3x better at equal time
    (bench/bench_equal_time.py --fractions).  Cross terms between the
    strategies of one pass enter only through V(1) (the M's treat each
    contribution as its own sample).  The work is counted (vertices, pairs),
    not timed, so a seed gives the same choice, and image, on any machine.
    With the power heuristic the same formula is an approximation.

    The denominator I is the median of the pixel's pilot passes, not their
    mean.  Where the light is carried by rare bright samples (a caustic seen
    through glass, which only camera paths sample), a spike sits in the
    mean and in the variance at once, so V / mean^2 is capped at about the
    number of passes whatever the true relative variance: the pilot then
    misses those pixels' error, which the light fraction does not reduce
    but a cheaper pass does, and chose c = 1 on caustic_glass where c = 0
    to 1/16 render best (``bench/bench_equal_time.py --pilot-choice
    --pilot-passes 3``, seeds 201-206: with the mean c = 1 at every seed on
    caustic and caustic_glass, with the median 1/16-1/4 and 0-1/8; sparse,
    textured and the nine scenes that choose c = 0 keep their choices).

    The denominator has a floor: the mean of the pixel's neighbourhood
    (``denominator``, PILOT_DENOMINATOR_BOX).  The median alone is near 0
    where the light comes in rare spikes, and there V / I^2 came out about
    230x the relMSE per pass measured against the reference on
    caustic_glass's pixels behind the viewer ball, so that error swamped
    every other and the cost alone chose c = 0 (``bench/bench_equal_time.py
    --pilot-cap``).

    Camera samples behind mirrors and glass: the pixels D whose camera ray
    met a delta vertex first in any pilot pass get their light through it,
    which no light subpath connects to, so c barely changes their error and
    K camera samples per pass divide it by about K (``renderer.camera_lanes``;
    their cost is K - 1 more camera lanes of D's pilot vertex counts).  The
    pilot chooses c and K in CAMERA_MULTIPLICITIES together, least

        (g E_rest(c) + E_D(c) / K) (cost(c) + (K - 1) cost_D(c)),

    g = QMC_SMOOTH_GAIN (Sobol's gain on the pixels outside D, which the
    pilot's variance of independent samples leaves out),

    treating all of D's variance as the camera strategies' (its connections
    through the delta chain are left out).  ``fraction``/``multiplicity``
    fix c or K (a fixed c comes with a fixed K > 1: the pilot then only
    marks D).

    ``group``: the passes per job after the pilot (``renderer.pass_group``:
    small images run several passes on one set of lanes).  The pilot's own
    passes run one a job, so their loop iterations (bounces, light-side
    calls) are divided by ``group`` in the cost: the later passes share each
    iteration's fixed cost."""

    def __init__(self, npix, passes=PILOT_PASSES, group=1, width=None, fraction=None,
                 multiplicity=None):
        """``fraction``, ``multiplicity``: a fixed c, a fixed K (None: chosen)."""
        if passes < 2:
            raise ValueError("the pilot needs at least 2 passes")
        self.fixed_c, self.fixed_k = fraction, multiplicity
        self.npix, self.passes, self.group = npix, passes, max(int(group), 1)
        self.width = int(width) if width else npix       # image rows (the denominator's box)
        self.done = 0
        self._cur = np.zeros(npix)
        self._pass_images = np.zeros((passes, npix))     # luminance per pilot pass
        self._mom = np.zeros((npix, len(LIGHT_FRACTIONS)))
        self._work = np.zeros(6)
        self._delta = np.zeros(npix)       # pilot lanes whose first vertex is delta, per pixel
        self._verts = np.zeros(npix)       # camera vertices of the pilot's lanes, per pixel
        self.choice = None                 # c, once the pilot's passes are in
        self.multiplicity = None           # (npix,) camera samples per pass, None: 1 each
        self.report = {}
        # (c, K) from all passes but the last, once they are in: the workers
        # may run later jobs on it before the choice (exactly the same jobs,
        # or they are thrown away; workers.WorkerPool._loop)
        self.provisional = None

    def add(self, pixels, b: BidirBatch):
        """One pilot job's result (in job order)."""
        self._cur[pixels] += luminance(b.radiance)
        # film: light_sum / (pixels per pass), the splats as rows (every
        # BIDIR batch of a render: renderer.sparse_splats)
        self._cur[b.image_pix] += luminance(b.image_rows) / self.npix
        self._mom[pixels] += b.moments
        # the splats' moments summed per pixel they hit (in splat order, as a
        # bincount over the image would), then added: no image-sized work
        if len(b.moment_pix):
            hit, at = np.unique(b.moment_pix, return_inverse=True)
            for k in range(self._mom.shape[1]):
                self._mom[hit, k] += np.bincount(at, weights=b.moment_val[:, k],
                                                 minlength=len(hit))
        self._work += np.asarray(b.work, np.float64)
        if b.first_delta is not None:
            self._delta[pixels] += b.first_delta
            self._verts[pixels] += b.lane_vertices

    def end_pass(self):
        self._pass_images[self.done] = self._cur
        self._cur[:] = 0.0
        self.done += 1
        if self.done == self.passes:
            self.choice = self.decide()
        elif self.done == self.passes - 1 and self.done >= 2:
            choice, _, report = self._decide()
            if report["decision_margin"] >= GUESS_MARGIN:
                self.provisional = (choice, report["camera_multiplicity"])

    def provisional_multiplicity(self):
        """The multiplicities the provisional K gives (``_multiplicity``).  A
        pixel's flag comes from its own jobs only, so it is final once its
        last pilot job is in."""
        return self._multiplicity(self.provisional[1])

    def _multiplicity(self, k):
        """(npix,) camera samples per pass: K for the pixels with a delta first
        vertex in the pilot's jobs so far, 1 elsewhere (None for K = 1)."""
        return np.where(self._delta > 0, k, 1).astype(np.int8) if k > 1 else None

    def variance(self):
        """(npix, candidates): each pixel's predicted variance per pass V(c)
        for every c of LIGHT_FRACTIONS, from the pilot's passes so far
        (inf where a moment is not finite)."""
        P = float(self.done)
        x = self._pass_images[:self.done]
        s1 = x.sum(axis=0)
        var1 = np.maximum(((x * x).sum(axis=0) - s1 * (s1 / P)) / (P - 1.0), 0.0)
        mom = self._mom / P
        with np.errstate(invalid="ignore"):
            var = var1[:, None] + (mom - mom[:, -1:])
        return np.where(np.isnan(var), np.inf, np.maximum(var, 0.0))

    def denominator(self):
        """(npix,) each pixel's I^2 + REL_EPS: I the median of its pilot
        passes, but at least the mean of its PILOT_DENOMINATOR_BOX square of
        pixels.  Where rare bright samples carry the light (through glass)
        the median of three passes is near 0 and V / I^2 would be hundreds
        of times the true relative variance; the neighbourhood's mean holds
        a few hundred samples."""
        x = self._pass_images[:self.done]
        med = np.median(x, axis=0)
        if self.width < self.npix and self.npix % self.width == 0:
            med = np.maximum(med, box_mean(x.mean(axis=0), self.width, PILOT_DENOMINATOR_BOX))
        return med * med + REL_EPS

    def decide(self) -> float:
        """The choice from the passes so far (sets ``multiplicity`` and ``report``)."""
        choice, self.multiplicity, self.report = self._decide()
        return choice

    def _decide(self):
        """(c, multiplicity, report) from the passes so far; changes nothing."""
        P = float(self.done)
        var = self.variance()
        e = var / self.denominator()[:, None]
        # the pixels whose camera ray met a mirror or glass first (in any pilot
        # pass): their error comes from camera paths, K samples divide it by K
        D = self._delta > 0
        err_d = e[D].sum(axis=0)
        err_n = e[~D].sum(axis=0)
        w = self._work / P
        w[3:5] /= self.group                    # loop iterations shared by a job's passes
        cost = np.array([COST_PATH_SAMPLE * w[5] + COST_PATH_VERTEX * w[0]
                         + COST_PATH_CALL * w[4] if c == 0 else
                         COST_BIDIR_SAMPLE * w[5] + COST_BIDIR_VERTEX * w[0]
                         + COST_BIDIR_CALL * w[4]
                         + c * (COST_LIGHT_VERTEX * w[1] + COST_PAIR * w[2]
                                + COST_LIGHT_CALL * w[3])
                         for c in LIGHT_FRACTIONS])
        # one more camera sample of every D pixel (the camera side only)
        nd, vd = float(D.sum()), float(self._verts[D].sum()) / P
        extra = np.array([COST_PATH_SAMPLE * nd + COST_PATH_VERTEX * vd if c == 0 else
                          COST_BIDIR_SAMPLE * nd + COST_BIDIR_VERTEX * vd
                          for c in LIGHT_FRACTIONS])
        Ks = CAMERA_MULTIPLICITIES if self.fixed_k is None else (self.fixed_k,)
        K = np.asarray(Ks, np.float64)
        eff = ((QMC_SMOOTH_GAIN * err_n[:, None] + err_d[:, None] / K[None, :])
               * (cost[:, None] + (K[None, :] - 1.0) * extra[:, None]))      # (c, K)
        eff = np.where(np.isfinite(eff), eff, np.inf)
        best_k = np.argmin(eff, axis=1)
        rows = np.arange(len(LIGHT_FRACTIONS))
        if self.fixed_c is None:
            choice = choose_fraction(eff[rows, best_k])
            k = int(Ks[best_k[LIGHT_FRACTIONS.index(choice)]])
        else:                               # a fixed c comes with a fixed K (renderer)
            choice, k = float(self.fixed_c), int(Ks[0])
        multiplicity = self._multiplicity(k)
        # how far the choice is from its runner-ups: the next least error x
        # cost over the c (each at its best K) and over the K (at the chosen
        # c; they differ only where some pixel has a delta first vertex),
        # over the least; inf where there is no other candidate
        margin = np.inf
        for row in (eff[rows, best_k] if self.fixed_c is None else None,
                    eff[LIGHT_FRACTIONS.index(choice)] if self.fixed_k is None and nd > 0
                    else None):
            if row is not None and len(row) > 1:
                lo, nxt = np.sort(row)[:2]
                margin = min(margin, nxt / lo if lo > 0 else (1.0 if nxt == 0 else np.inf))
        err = err_n + err_d
        report = {"fractions": list(LIGHT_FRACTIONS),
                  "relmse_per_pass": [float(x) for x in err],
                  "cost_per_pass": [float(x) for x in cost],
                  "work_per_pass": [float(x) for x in self._work / P],
                  "delta_pixels": int(nd),
                  "relmse_per_pass_delta": [float(x) for x in err_d],
                  "camera_multiplicity": k,
                  "decision_margin": float(margin),
                  "choice": choice}
        return choice, multiplicity, report


def box_mean(img, width, k):
    """A flat image of ``width`` columns averaged over k x k pixels (k odd),
    the edges repeated outward: summed-area table, O(pixels)."""
    a = np.asarray(img, np.float64).reshape(-1, width)
    r = k // 2
    a = np.pad(a, r, mode="edge")
    c = np.zeros((a.shape[0] + 1, a.shape[1] + 1))
    np.cumsum(np.cumsum(a, axis=0), axis=1, out=c[1:, 1:])
    H, W = a.shape[0] - 2 * r, a.shape[1] - 2 * r
    s = c[k:k + H, k:k + W] - c[:H, k:k + W] - c[k:k + H, :W] + c[:H, :W]
    return (s / (k * k)).ravel()


class StrategyFilm:
    """Accumulates the per-strategy images like ``Film`` does the full one."""

    def __init__(self, npix):
        self.camera_sum = np.zeros((npix, REST + 1, 3))
        self.camera_count = np.zeros(npix)
        self.light_sum = np.zeros((npix, REST + 1, 3))
        self.light_paths = 0
        self.merge_sum = None

    def add(self, pixels, b: BidirBatch, passes=1):
        """``passes`` > 1: a job of that many passes, its camera images summed per pixel."""
        self.camera_sum[pixels] += b.strategy_camera
        self.camera_count[pixels] += passes
        self.light_sum += b.strategy_splat
        self.light_paths += b.paths
        if b.strategy_merge is not None:
            if self.merge_sum is None:
                self.merge_sum = np.zeros((len(self.camera_count), MERGE_BUCKETS, 3))
            self.merge_sum[pixels] += b.strategy_merge

    def images(self, width, height):
        """{(s, t): (H, W, 3) float64}, plus 'rest' for depths above 4."""
        img = self.camera_sum / np.maximum(self.camera_count, 1)[:, None, None]
        if self.light_paths:
            img = img + self.light_sum / self.light_paths
        img = np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0)
        out = {st: img[:, i].reshape(height, width, 3) for i, st in enumerate(STRATEGIES)}
        out["rest"] = img[:, REST].reshape(height, width, 3)
        if self.merge_sum is not None:                 # VCM: merges by path depth
            m = self.merge_sum / np.maximum(self.camera_count, 1)[:, None, None]
            m = np.nan_to_num(m, nan=0.0, posinf=0.0, neginf=0.0)
            for i in range(MERGE_BUCKETS):
                key = ("merge", i + 1) if i < MAX_STRATEGY_DEPTH else ("merge", "rest")
                out[key] = m[:, i].reshape(height, width, 3)
        return out


def _rows64(a):
    """(3, n) lanes as (n, 3) float64 rows (the film, the region and the environment take them)."""
    return np.ascontiguousarray(a.T, np.float64)


class BidirTracer:
    """One pass-batch of BIDIR: ``trace(pixels, camera, light) -> BidirBatch``."""

    def __init__(self, ctx):
        from .light_tracer import LightTracer
        self.ctx = ctx
        s = ctx.settings
        boxes = LightTracer._object_boxes(ctx.accel)
        self.region = plane.make_region(s.plane_domain, ctx.accel.box, boxes)
        self.pdf_region = self.region          # evaluates p(y|w) for the s = 0, 1 weights
        self.directions = ctx.env.sampler(s.direction_sampling, area=self.region.area)
        self.mis_exponent = 1.0 if s.bidir_heuristic == "BALANCE" else 2.0
        self.keep_strategies = bool(s.bidir_strategy_images)
        # Test hooks for deliberately wrong weights (tests/test_bidir.py):
        self.drop_nee_from_weights = False     # s = 1 left out of the other strategies' weights
        self.cos_x_in_weights = True           # |cos theta_x| in the first light vertex's density
        self.fraction_in_weights = True        # the light fraction c in the s = 0, 1 weights
        self.dvcc_in_moments = True            # the pilot's camera-only share past x1's s = 1 term
        self.scale_camera_only = True          # 1 / K on s = 0, 1 alone (False: on every strategy)
        # Merging hooks (engine/core/vcm.py): with vm_weight = vc_weight = 0 these
        # are BIDIR's weights exactly (x + 0.0 == x); VCM sets them per pass to
        # mis(eta) and mis(1 / eta), eta = pi r^2 N (SmallVCM's factors).
        self.vm_weight = 0.0                   # merging, seen from a connection's weight
        self.vc_weight = 0.0                   # connections, seen from a merge's weight
        self._totals = dict(paths=0, reached_camera=0, work=[0] * 6)
        # Sun lamps (lights.py): photons split between the world and the suns
        # (EmissionSplit, probabilities Q_j), NEE picks a light by
        # ctx.lights.nee_probs (P_j).  Per light j: p_e = Q_j p_j(w) p(y|w),
        # p_d = P_j p_j(w); a delta sun has p_j = 1 in both (SmallVCM's
        # directional light) and dVC = 0.  split_in_pdf: a test hook.
        self.split = EmissionSplit(ctx.env, ctx.suns, self.region.area) if ctx.suns else None
        self.split_in_pdf = True

    # -- MIS helpers -----------------------------------------------------------
    def _c(self, acc):
        """The light fraction as the camera-side weights see it (1 in the
        wrong variant ``fraction_in_weights = False``, tests only)."""
        return acc.c if self.fraction_in_weights else 1.0

    def _mis(self, x):
        """A pdf ratio raised to the heuristic's exponent (1: balance, 2: power)."""
        if self.mis_exponent == 1.0:
            return x
        return x * x if self.mis_exponent == 2.0 else x ** self.mis_exponent

    # -- one batch ---------------------------------------------------------------
    def trace(self, pixels, rng, light=None, fraction=1.0, moments=False,
              light_paths=True, camera_scale=None, rows=False) -> BidirBatch:
        """``rng``: the camera stream of ``pixels`` (or a Generator);
        ``light``: the light stream of the lanes' photons (None: ``rng``,
        which must then be a Generator).  ``fraction``: the probability c
        that a pass has light subpaths (``LightFractionPilot``; 1: every
        pass, one light subpath per pixel; 0: none, only the camera
        strategies s = 0 and s = 1 remain); ``light_paths``: whether this
        pass has them (``light_pass``; the weights use c either way), or per
        lane (a job of several passes, ``renderer.pass_group``).
        ``moments``: also keep the pilot's per-pixel moments
        (``BidirBatch.moments``; the pilot runs at c = 1, tests at others).
        ``camera_scale``: (n,) the weight of each lane's camera-only
        strategies (s = 0, 1), 1 / K on the K lanes of a pixel that has K
        camera samples per pass (``renderer.camera_lanes``: one of them with
        the pixel's light subpath, the others with none)."""
        ctx = self.ctx
        n = len(pixels)
        npix = ctx.camera.num_pixels
        camera = smp.as_stream(rng, n)
        light = camera if light is None else smp.as_stream(light, n)
        if moments and not fraction > 0.0:
            raise ValueError("moments need light subpaths (fraction > 0)")
        acc = _Accum(n, npix, self.keep_strategies, fraction=float(fraction),
                     moments=bool(moments),
                     light=bool(light_paths) if np.ndim(light_paths) == 0
                     else np.asarray(light_paths, bool))
        acc.camera_scale = camera_scale
        acc.scale_all = not self.scale_camera_only
        verts = self._trace_light(n, light, acc)
        self._trace_camera(pixels, camera, verts, acc)
        return acc.batch(n, rows=rows)

    # -- light subpaths ------------------------------------------------------------
    def _trace_light(self, n, rng, acc):
        """The light subpaths on lanes (issue 11, as LIGHT's loop): directions,
        normals, colours and flux as (3, n) float32 rows (the flux float64 if
        it is beyond float32's range), positions float64, the hit lanes sorted
        by material kind (``bsdf.KIND_ORDER``) so the non-delta vertices
        (stored, splatted) are the prefix [0, b2) and the BSDF kernels run on
        slices.  The MIS quantities stay float64 per lane.  The emission
        (once per batch) samples the region with (n, 3) float64 rows."""
        ctx = self.ctx
        accel, cam = ctx.accel, ctx.camera
        max_vertices = ctx.settings.max_bounces + 1
        mis = self._mis
        N = float(cam.num_pixels)                      # light subpaths per pass
        verts = _LightVertices(n, max_vertices)
        c = acc.c
        if c <= 0.0 or not np.any(acc.light):          # no light subpaths in this pass
            return verts.finish()
        T = _tables(ctx)

        # 1. Emission: direction w ~ p(w), point y ~ p(y|w); flux L / (p(w) p(y|w)).
        # One 4D draw, as LIGHT's: plane point (with the region choice) in
        # columns 0-1, direction in 2-3; with suns, the emitting light from
        # LIGHT's light-choice dimension (sampler.EMISSION_LIGHT).
        # the lanes of the passes with light subpaths (a job of several passes:
        # some of them; ``acc.light`` per lane)
        rows = np.arange(n) if np.ndim(acc.light) == 0 else np.flatnonzero(acc.light)
        u = rng.draw(smp.EMISSION, 4, rows)
        if self.split is not None:
            # the light first, then its direction, then one plane sample for all
            w, p_w, Le, p_nee_all, delta_all = self._sun_emission(
                u[:, 2:4], rng.draw(smp.EMISSION_LIGHT, 1, rows)[:, 0])
        else:
            w, p_w, Le, p_nee_all = self._world_photons(u[:, 2:4])
        y, p_y = self.region.sample(w, u[:, 0:2])
        p_e = p_w * p_y
        ok = (p_e > 0) & (max3(Le) > 0)
        if c < 1.0:
            # Thinning: this pass has light subpaths with probability c
            # (``light_pass``); c enters their emission density, c p(w) p(y|w),
            # so the flux is divided by c and every weight sees c (the camera
            # side's p_e too, in every pass, with light subpaths or without).
            p_e = p_e * c
        live = np.nonzero(ok)[0]                       # into the emission's rows
        lane = rows.take(live)                         # the batch's lanes
        acc.work[1] += len(lane)
        p_e = p_e[live]
        # Loop state, one column per live light subpath.
        o = np.ascontiguousarray(y[live].T)           # ray origin (3, m) float64
        d = np.ascontiguousarray(w[live].T, F32)
        np.negative(d, out=d)                          # the photon travels along -w
        beta64 = np.ascontiguousarray((Le[live] / p_e[:, None]).T)    # flux carried
        beta_ref = beta64.max(axis=0)                  # emitted flux, for roulette
        np.maximum(beta_ref, 1e-300, out=beta_ref)
        dt = F32 if not len(lane) or float(beta64.max()) < FLUX32_MAX else np.float64
        beta = beta64.astype(dt)
        p_nee = p_nee_all[live]
        dvcm = mis(p_nee / p_e)                        # background light: cos at light = 1
        if self.drop_nee_from_weights:
            dvcm = np.zeros_like(dvcm)
        dvc = mis(1.0 / p_e)
        if self.split is not None:
            dvc = np.where(delta_all[live], 0.0, dvc)  # a delta sun: no s = 0 strategy
        dvm = dvc * self.vc_weight
        # the pilot: dvc's part from the camera-only strategies (s = 0, 1): its
        # start values, carried like dvc; dVCM adds to it at the first vertex only
        dvcc = dvc if acc.mom is not None else None
        v = 0                                          # surface vertices so far (all lanes)
        prim = None

        while len(lane):
            ctx.check_cancel()
            acc.work[3] += 1
            hp, hu, hv = accel.intersect3(o, d, prim)
            idx, bounds = _sort_by_kind(hp >= 0, hp, T)
            if not len(idx):
                break
            v += 1
            lane, beta_ref, dvcm, dvc, dvm = (a.take(idx) for a in (lane, beta_ref, dvcm, dvc, dvm))
            if dvcc is not None:
                dvcc = dvcc.take(idx)
            d, beta, o = (a.take(idx, axis=1) for a in (d, beta, o))
            prim, hu, hv = hp.take(idx), hu.take(idx), hv.take(idx)
            p, ng, ns, mid = accel.surface3(prim, hu, hv)
            color = surface_color3(ctx, mid, lambda r: accel.uv3(prim.take(r), hu.take(r),
                                                                 hv.take(r)))
            wo = np.negative(d, out=d)                     # towards the light
            b0, b1, b2, b3, b4 = bounds
            alpha = T.alpha.take(mid) if b2 > b1 else None
            # 2. Arrive at x: area measure (the first vertex has no distance term).
            cos_in = _cos_in(ng, wo)
            if not self.cos_x_in_weights and v == 1:       # wrong variant (tests only)
                cos_in = np.ones_like(cos_in)
            if dvcc is not None:
                dvcc = dvcc / mis(cos_in)
            dvcm, dvc, dvm = _arrive(mis, cos_in, p, o if v > 1 else None, dvcm, dvc, dvm)

            if b2:
                # the non-delta prefix: stored, and (3.) t = 1: connected to the pinhole
                s = slice(0, b2)
                lm, prm = lane[s], prim[s]
                glossy = np.zeros(b2, bool)
                glossy[b1:] = True
                verts.store(lm, v, p[:, s], ng[:, s], ns[:, s], color[:, s],
                            alpha[s] if alpha is not None else np.zeros(b2, F32), glossy,
                            wo[:, s], beta[:, s].copy(), dvcm[s], dvc[s], dvm[s], prm,
                            dvcc[s] if dvcc is not None else None)
                self._splat(acc, lm, v, p[:, s], ng[:, s], ns[:, s], color[:, s],
                            alpha[s] if alpha is not None else None, wo[:, s],
                            beta[:, s], dvcm[s], dvc[s], prm, N, b1,
                            dvcc[s] if dvcc is not None else None)

            # 4. Continue (adjoint BSDF sampling), Russian roulette on the emitted flux.
            if v >= max_vertices:
                break
            cols = 4 if v >= RR_START else (3 if b4 > b3 else 2)
            u = rng.draw32(smp.bsdf_dims(v), cols, lane)
            ior = T.ior.take(mid) if b4 > b3 else None
            wi, weight, pdf, valid = bsdf.sample3_importance(bounds, color, ior, alpha, wo, ng, ns,
                                                             u)
            rev = np.zeros(len(lane), F32)
            if b2:
                rev[:b2] = bsdf.reverse3(alpha[:b2] if alpha is not None else None, wo[:, :b2], wi[:, :b2], ng[:, :b2],
                                         ns[:, :b2], b1)
            beta *= weight
            rel = beta.max(axis=0) / beta_ref
            survive = valid & (rel > 0)
            if v >= RR_START:
                q = np.minimum(rel, 0.95)
                survive &= u[3] < q
                beta /= np.where(q > 0, q, 1.0).astype(dt)
            delta = np.zeros(len(lane), bool)
            delta[b2:] = True
            cos_out = np.abs(bsdf.dot3(ng, wi)).astype(np.float64)
            if dvcc is not None:
                # dVC's own update, with dVCM (the s = 1 term) only at the first vertex
                dvcc = self._scatter_update(dvcm if v == 1 else 0.0, dvcc, cos_out,
                                            pdf.astype(np.float64), delta, dvcc, rev)[1]
            dvcm, dvc, dvm = self._scatter_update(dvcm, dvc, cos_out, pdf.astype(np.float64),
                                                  delta, dvm, rev)
            sel = np.nonzero(survive)[0]
            lane, beta_ref, dvcm, dvc, dvm, prim = (a.take(sel) for a in
                                                     (lane, beta_ref, dvcm, dvc, dvm, prim))
            if dvcc is not None:
                dvcc = dvcc.take(sel)
            acc.work[1] += len(sel)
            beta, d, p, ng = (a.take(sel, axis=1) for a in (beta, wi, p, ng))
            o = accel.spawn3(p, ng, d)
        return verts.finish()

    def _scatter_update(self, dvcm, dvc, cos_out, pdf, delta, dvm, rev):
        """MIS quantities after sampling wi at a vertex (``cos_out`` = |ng.wi|,
        ``rev``: the pdf of the way back given wi, ``bsdf.reverse3``; dVM
        as SmallVCM's: it only enters merge weights, so BIDIR, with
        vc_weight = vm_weight = 0, carries it unused)."""
        mis = self._mis
        safe = np.where(pdf > 0, pdf, 1.0)
        g = mis(cos_out / safe)
        mrev = mis(rev)
        new_dvc = g * (dvc * mrev + dvcm + self.vm_weight)
        new_dvm = g * (dvm * mrev + dvcm * self.vc_weight + 1.0)
        new_dvcm = mis(1.0 / safe)
        if delta.any():                  # (the where() only where a lane is delta)
            new_dvc = np.where(delta, dvc * mis(cos_out), new_dvc)
            new_dvm = np.where(delta, dvm * mis(cos_out), new_dvm)
            new_dvcm = np.where(delta, 0.0, new_dvcm)
        return new_dvcm, new_dvc, new_dvm

    def _splat(self, acc, lane, depth, p, ng, ns, color, alpha, wo, beta, dvcm, dvc, prim, N,
               n_diffuse, dvcc=None):
        """t = 1 on lanes: the non-delta light vertices of one bounce (depth
        ``depth``; p (3, m) float64, the rest (3, m) float32 rows, DIFFUSE on
        [0, n_diffuse), GLOSSY after it, ``alpha`` the GLOSSY lanes' roughness)
        connected to the pinhole: LIGHT's ``project3`` / ``connect3`` /
        ``occluded3_tmax`` path, plus the reverse pdf and the weight."""
        ctx = self.ctx
        accel, cam = ctx.accel, ctx.camera
        mis = self._mis
        pix, inside, cos_c, dist, wc = cam.project3(p)
        # the BSDF only where x is in the image, in front of the camera
        front = np.nonzero(inside & (cos_c > 0))[0]
        if not len(front):
            return
        nd = int(np.searchsorted(front, n_diffuse))          # DIFFUSE lanes of front
        t = lambda a: a.take(front, axis=1)                  # noqa: E731
        wof, wcf, ngf, nsf = t(wo), t(wc), t(ng), t(ns)
        al = alpha.take(front) if alpha is not None else None
        f = bsdf.connect3(t(color), al, wof, wcf, ngf, nsf, nd)
        live = np.nonzero(f.max(axis=0) > 0)[0]
        if not len(live):
            return
        sel = front.take(live)                               # into the lanes
        wcl, ngl = wcf.take(live, axis=1), ngf.take(live, axis=1)
        origin = accel.spawn3(p.take(sel, axis=1), ngl, wcl)
        acc.work[1] += len(sel)
        ds = dist.take(sel)
        tmax = cam.connection_tmax3(origin, ds)
        vis = np.nonzero(~accel.occluded3_tmax(origin, wcl, tmax, prim.take(sel)))[0]
        if not len(vis):
            return
        fl = live.take(vis)                                  # into the front lanes
        sel = sel.take(vis)
        wcv, ngv = wcl.take(vis, axis=1), ngl.take(vis, axis=1)
        ndv = int(np.searchsorted(fl, nd))
        rev = bsdf.reverse3(al.take(fl) if al is not None else None, wof.take(fl, axis=1), wcv,
                            ngv, nsf.take(fl, axis=1), ndv)  # pdf of wo given the camera direction
        # Camera pdf of choosing x (per unit area at x) for one sample per pixel:
        # the importance times the cosine at x (pinhole 1/(A_pix cos^3 d^2),
        # orthographic 1/A_pix).
        importance = cam.importance(ds.take(vis), cos_c.take(sel))
        cam_pdf_a = np.abs(bsdf.dot3(ngv, wcv)) * importance
        w_light = mis(cam_pdf_a / N) * (self.vm_weight + dvcm.take(sel)
                                        + dvc.take(sel) * mis(rev.astype(np.float64)))
        scale = importance / (1.0 + w_light)
        # float64: the camera factor is unbounded near the lens
        contrib = beta.take(sel, axis=1).astype(np.float64)
        contrib *= f.take(fl, axis=1)
        contrib *= scale
        if acc.mom is not None:      # the camera-only share: s = 1 (first vertex), s = 0
            cam_part = mis(cam_pdf_a / N) * ((dvcm.take(sel) if depth == 1 else 0.0)
                                             + dvcc.take(sel) * mis(rev.astype(np.float64))
                                             * self.dvcc_in_moments)
            # a splat is N times its pixel's per-pass estimate (film: light_sum / paths)
            acc.moment(pix.take(sel), contrib.T / N, cam_part / (1.0 + w_light), splat=True)
        acc.splat(pix.take(sel), np.ascontiguousarray(contrib.T), np.full(len(sel), depth),
                  lane.take(sel))

    # -- camera subpaths -------------------------------------------------------------
    def _trace_camera(self, pixels, rng, verts, acc):
        """The camera subpaths on lanes (as PATH's loop): directions, normals,
        colours and throughput (3, n) float32, positions float64, the hit
        lanes sorted by kind so the non-delta vertices are the prefix
        [0, b2); the MIS quantities float64 per lane.  The strategies at a
        vertex (``_nee``, ``_connect``, ``_merge``) get that prefix as
        ``_CameraVertices`` lanes."""
        ctx = self.ctx
        cam, accel, env = ctx.camera, ctx.accel, ctx.env
        max_vertices = ctx.settings.max_bounces + 1
        mis = self._mis
        N = float(cam.num_pixels)
        n = len(pixels)
        T = _tables(ctx)

        # Loop state, one column per live camera lane.
        lane = np.arange(n)                            # index into the batch (= light subpath)
        jit = rng.draw(smp.CAMERA_FILM, 2, lane)
        o, d = cam.generate_rays3((pixels % cam.width) + jit[:, 0],
                                  (pixels // cam.width) + jit[:, 1])
        beta = np.ones((3, n), F32)                    # path throughput
        if cam.orthographic:
            # Parallel rays: the camera's density is 1/A_pix per unit area
            # perpendicular to them, so the first hit's area pdf is cos/A_pix
            # (no distance term: see the first-hit update below).
            dvcm = np.full(n, mis(N * cam.pixel_area))
        else:
            # three products, not forward @ d: OpenBLAS's float32
            # matrix-vector product splits long lanes among its threads with
            # different rounding at the seams, so its last bits would depend
            # on the process's BLAS threads (the workers run one, the thread
            # fallback the default: their images differed at K = 8 lanes)
            f = cam.forward.astype(F32)
            cos_cam = f[0] * d[0]
            cos_cam += f[1] * d[1]
            cos_cam += f[2] * d[2]
            cos_cam = np.abs(cos_cam).astype(np.float64)
            dvcm = mis(N * cam.pixel_area * cos_cam ** 3)  # N / (camera pdf per solid angle)
        dvc = np.zeros(n)
        dvm = np.zeros(n)
        x_prev = None                                  # last vertex (for p(y|w) on escape)
        v = 0                                          # surface vertices so far (all lanes)
        prim = None
        chain = np.ones(n, bool)                       # every vertex so far delta (E S*)
        share = None                                   # split lanes' lobe probabilities

        while len(lane):
            ctx.check_cancel()
            hp, hu, hv = accel.intersect3(o, d, prim)
            hit = hp >= 0

            # 1. s = 0: escaped rays see the environment.
            miss = np.flatnonzero(~hit)
            if len(miss):
                wm3 = d.take(miss, axis=1)
                # (n, 3) views of (3, n) float64 lanes: the region's pdf reads
                # them back as lanes (no transposing copies either way)
                wm = wm3.astype(np.float64).T
                lane_m, beta_m = lane.take(miss), beta.take(miss, axis=1)
                dvcm_m, dvc_m = dvcm.take(miss), dvc.take(miss)
                jd = np.full(len(miss), v)
                x_m = None
                if v > 0:
                    # the radiance and the NEE pdf from one (u, t) lookup
                    Le, p_nee, p_e = eval_and_pdf3(env, ctx.env_sampler, wm3, self.directions)
                    x_m = x_prev.take(miss, axis=1).T
                    P0, Q0 = self._light_probs(0)
                    p_e = p_e.astype(np.float64)
                    p_e *= self.pdf_region.pdf(wm, x_m)
                    w_nee = (mis(P0 * p_nee.astype(np.float64)) * dvcm_m
                             * (not self.drop_nee_from_weights))
                    w_cam = w_nee + mis(self._c(acc) * Q0 * p_e) * dvc_m
                    val = Le * beta_m
                    val *= 1.0 / (1.0 + w_cam)
                    q = (1.0 + w_nee) / (1.0 + w_cam)
                else:
                    val = lanes_env(env).eval3(wm3) * beta_m
                    q = 1.0
                val = val.astype(np.float64)
                acc.camera3(lane_m, val, 0, jd + 2)
                if acc.mom is not None:
                    acc.moment(lane_m, val.T, q)
                if self.split is not None:
                    self._escape_suns(acc, lane_m, wm, _rows64(beta_m), jd, dvcm_m, dvc_m, x_m)

            if v >= max_vertices:
                break
            idx, bounds = _sort_by_kind(hit, hp, T)
            if not len(idx):
                break
            v += 1
            acc.work[0] += len(idx)
            acc.work[4] += 1
            lane, dvcm, dvc, dvm, chain = (a.take(idx) for a in (lane, dvcm, dvc, dvm, chain))
            if acc.first_delta is not None:          # the pilot: class and cost per lane
                acc.lane_vertices += np.bincount(lane, minlength=n)
                if v == 1:
                    acc.first_delta[lane[bounds[2]:]] = True
            if share is not None:
                share = share.take(idx)
            d, beta = d.take(idx, axis=1), beta.take(idx, axis=1)
            o = o[:, None] if o.ndim == 1 else o.take(idx, axis=1)
            prim, hu, hv = hp.take(idx), hu.take(idx), hv.take(idx)
            p, ng, ns, mid = accel.surface3(prim, hu, hv)
            color = surface_color3(ctx, mid, lambda r: accel.uv3(prim.take(r), hu.take(r),
                                                                 hv.take(r)))
            wo = np.negative(d, out=d)                     # towards the previous vertex
            b0, b1, b2, b3, b4 = bounds
            alpha = T.alpha.take(mid) if b2 > b1 else None
            far = cam.orthographic and v == 1        # rays from the orthographic view plane
            dvcm, dvc, dvm = _arrive(mis, _cos_in(ng, wo), p, None if far else o, dvcm, dvc, dvm)

            if b2:
                s = slice(0, b2)
                cv = _CameraVertices(lane[s], v, p[:, s], ng[:, s], ns[:, s], color[:, s],
                                     alpha[s] if alpha is not None else None, b1, wo[:, s],
                                     beta[:, s], prim[s], mid[s])
                dvcm_m, dvc_m, dvm_m = dvcm[s], dvc[s], dvm[s]
                # 2. s = 1: next event estimation to the environment.
                self._nee(acc, rng, cv, dvcm_m, dvc_m)
                # 3. s >= 2, t >= 2: connect to the light subpath of the same lane.
                self._connect(acc, verts, cv, dvcm_m, dvc_m, max_vertices)
                # 3b. Merging with the pass's photons (VCM only).
                self._merge(acc, cv, dvcm_m, dvm_m, max_vertices)

            # 4. Continue: BSDF sampling, Russian roulette as in PATH.
            cols = 4 if v >= RR_START else (3 if b4 > b3 else 2)
            u = rng.draw32(smp.bsdf_dims(v), cols, lane)
            ior = T.ior.take(mid) if b4 > b3 else None
            # Fresnel splitting on the camera's delta chain (path_tracer.sample_split)
            wi, weight, pdf, valid, share, other = sample_split(
                ctx, v, bounds, color, ior, alpha, wo, ng, ns, u, beta, chain, share)
            if other is not None:
                rows, wi_o, w_o, share_o = other
                # the MIS quantities after a delta vertex (_scatter_update's
                # delta rule, applied here directly: VCM's override counts
                # its calls to find the first vertex's)
                m_o = mis(np.abs(bsdf.dot3(ng.take(rows, axis=1), wi_o)).astype(np.float64))
                other = (rows, wi_o, w_o, np.zeros(len(rows)), dvc.take(rows) * m_o,
                         dvm.take(rows) * m_o, share_o)
            rev = np.zeros(len(lane), F32)
            if b2:
                rev[:b2] = bsdf.reverse3(alpha[:b2] if alpha is not None else None, wo[:, :b2],
                                         wi[:, :b2], ng[:, :b2], ns[:, :b2], b1)
            beta *= weight
            bmax = beta.max(axis=0)
            survive = valid & (bmax > 0)
            q = _survival(v, bmax, share)                   # Russian roulette (as PATH's)
            if q is not None:
                survive &= u[3] < q
                beta /= q + (q <= 0)                        # q, and 1 where q = 0
            delta = np.zeros(len(lane), bool)
            delta[b2:] = True
            cos_out = np.abs(bsdf.dot3(ng, wi)).astype(np.float64)
            dvcm, dvc, dvm = self._scatter_update(dvcm, dvc, cos_out, pdf.astype(np.float64),
                                                  delta, dvm, rev)
            sel = np.nonzero(survive)[0]
            if other is None:
                lane, dvcm, dvc, dvm, prim, chain = (a.take(sel) for a in
                                                     (lane, dvcm, dvc, dvm, prim, chain))
                beta, d, x_prev, ng = (a.take(sel, axis=1) for a in (beta, wi, p, ng))
                if share is not None:
                    share = share.take(sel)
            else:
                # the split lanes' other lobes join the survivors: lanes repeat
                rows, wi_o, w_o, dvcm_o, dvc_o, dvm_o, share_o = other
                share = np.concatenate([share.take(sel), share_o])
                lane, prim = (np.concatenate([a.take(sel), a.take(rows)]) for a in (lane, prim))
                dvcm, dvc, dvm = (np.concatenate([a.take(sel), b]) for a, b in
                                  ((dvcm, dvcm_o), (dvc, dvc_o), (dvm, dvm_o)))
                chain = np.concatenate([chain.take(sel), np.ones(len(rows), bool)])
                beta, d = (np.concatenate([a.take(sel, axis=1), b], axis=1)
                           for a, b in ((beta, w_o), (wi, wi_o)))
                x_prev, ng = (np.concatenate([a.take(sel, axis=1), a.take(rows, axis=1)], axis=1)
                              for a in (p, ng))
                # (the wrong variant "distinct": repeated lanes added as if distinct)
                acc.repeats = getattr(ctx, "split_flaw", None) != "distinct"
            o = accel.spawn3(x_prev, ng, d)

    def _nee(self, acc, rng, cv, dvcm, dvc):
        """s = 1: one light per vertex (the world, or with suns the light the
        draw's third column picks), every light's lanes in one pass: one BSDF
        evaluation (``bsdf.terms3`` on the camera vertices' lanes), one shadow
        query and one plane-pdf evaluation for all.  Per light j:
        p_nee = P_j p_j(w), p_e = Q_j p_j(w) p(y|w).  ``cv``: the non-delta
        camera vertices of one bounce (``_CameraVertices``).  With suns too,
        every light's directions come from its lane kernel (float32, as
        PATH's ``_nee_lights``): the world's radiance from its sampled (u, t),
        a cone's is its constant radiance (its draws lie inside it)."""
        ctx = self.ctx
        accel, env = ctx.accel, ctx.env
        mis = self._mis
        lane = cv.lane
        n = len(lane)
        if self.split is None:
            # the world alone: the lane kernels (float32 (3, n) directions, the
            # radiance from the sampled (u, t)), as PATH's next event estimate
            u32 = rng.draw32(smp.camera_nee(cv.depth), 2, lane)     # the direction pair
            w3, p32, uu, tt = lanes_sampler(ctx.env_sampler).sample3(u32[0], u32[1])
            cand = np.flatnonzero(p32 > 0)
        else:
            # world and suns: the same lane kernels per light, each light's
            # lanes drawn on their own (every step is per lane)
            u32 = rng.draw32(smp.camera_nee(cv.depth), 3, lane)   # direction pair, light choice
            which = _choose32(ctx.lights.nee_probs, u32[2])
            world = np.flatnonzero(which == 0)
            w3 = np.empty((3, n), F32)
            pn = np.zeros(n)
            groups = []                                        # (j, its lanes, sun, p_j(w))
            P0, _ = self._light_probs(0)
            if len(world):
                ww, pw, uu, tt = lanes_sampler(ctx.env_sampler).sample3(u32[0].take(world),
                                                                       u32[1].take(world))
                put_cols(w3, world, ww)
                pn[world] = P0 * pw.astype(np.float64)
                groups.append((0, world, None, None))
            for k, sun in enumerate(ctx.suns):
                m = np.flatnonzero(which == k + 1)
                if not len(m):
                    continue
                P, _ = self._light_probs(k + 1)
                put_cols(w3, m, sun.sample3(u32[0].take(m), u32[1].take(m)))
                pk = 1.0 if sun.delta else 1.0 / sun.solid_angle   # the sun's own p_j(w)
                pn[m] = P * pk
                groups.append((k + 1, m, sun, pk))
            # the world's lanes with p_nee > 0 and every sun's lanes
            keep = np.ones(n, bool)
            if len(world):
                keep[world] = pw > 0
            cand = np.flatnonzero(keep)
        if not len(cand):
            return
        t = lambda a: a.take(cand, axis=1)                    # noqa: E731
        wl3 = w3.take(cand, axis=1)
        ngc = t(cv.ng)
        nd = int(np.searchsorted(cand, cv.nd))                # (the lanes are sorted by kind)
        f, p_dir, p_rev = bsdf.terms3(t(cv.color), cv.alpha.take(cand) if cv.alpha is not None
                                      else None, t(cv.wo), wl3, ngc, t(cv.ns),
                                      slice(nd, len(cand)))   # camera samples wl; wo given wl
        live = np.flatnonzero(f.max(axis=0) > 0)
        if not len(live):
            return
        cl = cand.take(live)
        wll, ngl = wl3.take(live, axis=1), ngc.take(live, axis=1)
        origin = accel.spawn3(cv.p.take(cl, axis=1), ngl, wll)
        acc.work[0] += len(cl)
        vis = np.flatnonzero(~accel.occluded3(origin, wll, cv.prim.take(cl)))
        if not len(vis):
            return
        fv = live.take(vis)                                   # into f, p_dir, p_rev
        sel = cl.take(vis)                                    # into the vertex lanes
        w3v = w3.take(sel, axis=1)
        wv = w3v.T.astype(np.float64)
        pnv = p32.take(sel).astype(np.float64) if self.split is None else pn.take(sel)
        p_dir = p_dir.take(fv).astype(np.float64)
        p_rev = p_rev.take(fv).astype(np.float64)
        cos_x = (np.abs(bsdf.dot3(ngl.take(vis, axis=1), wll.take(vis, axis=1))).astype(np.float64)
                 if self.cos_x_in_weights else 1.0)
        rp = self.pdf_region.pdf(wv, cv.p.take(sel, axis=1).T)  # p(y|w) at the camera vertex
        m_rev = self.vm_weight + dvcm.take(sel) + dvc.take(sel) * mis(p_rev)
        contrib = cv.beta.take(sel, axis=1).astype(np.float64)
        contrib *= f.take(fv, axis=1)
        if self.split is None:
            w_light = mis(p_dir / pnv)
            p_e = lanes_sampler(self.directions).pdf3(w3v).astype(np.float64) * rp
            Le = sampled_radiance3(lanes_env(env), w3, uu, tt, sel).astype(np.float64)
        else:
            # per visible lane, by light: the same expressions as one light at a time
            w_light = np.empty(len(sel))
            p_e = np.empty(len(sel))
            Le = np.empty((3, len(sel)))
            which_v = which.take(sel)
            for j, m, sun, pk in groups:
                g = np.flatnonzero(which_v == j)
                if not len(g):
                    continue
                P, Q = self._light_probs(j)
                pg, rg = pnv.take(g), rp.take(g)
                if sun is None:
                    # the world's lanes of the draw (m) hold sel's world lanes in order
                    rows = np.searchsorted(m, sel.take(g))
                    wg3 = w3v.take(g, axis=1)
                    w_light[g] = mis(p_dir.take(g) / pg)
                    p_e[g] = Q * (lanes_sampler(self.directions).pdf3(wg3).astype(np.float64) * rg)
                    Le[:, g] = sampled_radiance3(lanes_env(env), ww, uu, tt, rows)
                else:
                    w_light[g] = 0.0 if sun.delta else mis(p_dir.take(g) / pg)
                    p_e[g] = Q * pk * rg
                    # (a cone's draw lies inside it: its radiance, no test)
                    Le[:, g] = (sun.irradiance if sun.delta else sun.radiance)[:, None]
        w_cam = mis(self._c(acc) * p_e * cos_x / pnv) * m_rev
        weight = 1.0 / (w_light + 1.0 + w_cam)
        contrib *= Le
        contrib *= weight / pnv
        acc.camera3(lane.take(sel), contrib, 1, np.full(len(sel), cv.depth + 1))
        if acc.mom is not None:
            acc.moment(lane.take(sel), contrib.T, (1.0 + w_light) * weight)

    # -- Sun lamps (lights.py) ------------------------------------------------------
    def _light_probs(self, j):
        """(P_j NEE choice, Q_j photon split) of light j (0: the world)."""
        if self.split is None:
            return 1.0, 1.0
        P = float(self.ctx.lights.nee_probs[j]) if self.ctx.lights.select_in_pdf else 1.0
        Q = float(self.split.probs[j]) if self.split_in_pdf else 1.0
        return P, Q

    def _world_photons(self, u_dir):
        """(w, p(w), Le, p_nee(w)) of the world's photons from the (n, 2)
        uniforms ``u_dir``, as (n, 3) float64 rows, from the lane kernels
        (``sample3``, ``eval_ut3``, ``pdf3``) as LIGHT's photons: the
        direction is a float32 one, and the photon travels along exactly it."""
        ctx = self.ctx
        w3, p_w, uu, tt = lanes_sampler(self.directions).sample3(u_dir[:, 0], u_dir[:, 1])
        Le = sampled_radiance3(lanes_env(ctx.env), w3, uu, tt)
        p_nee = lanes_sampler(ctx.env_sampler).pdf3(w3)
        return (w3.T.astype(np.float64), p_w.astype(np.float64), Le.T.astype(np.float64),
                p_nee.astype(np.float64))

    def _sun_emission(self, u_dir, u_light):
        """Photons of the world and the suns: the light j from ``u_light``
        (the split's Q_j), its direction from ``u_dir``:
        (w, Q_j p_j(w), Le, p_d = P_j p_j(w), delta).  Each light's lanes are
        sampled alone (the world's direction sampler no longer runs on the
        suns' lanes); the plane point is the caller's, for all lanes at once."""
        ctx = self.ctx
        n = len(u_dir)
        which = self.split.choose(u_light)
        w = np.empty((n, 3))
        p_w = np.zeros(n)
        p_d = np.zeros(n)
        Le = np.zeros((n, 3))
        delta = np.zeros(n, bool)
        P0, Q0 = self._light_probs(0)
        world = np.flatnonzero(which == 0)
        if len(world):
            ww, pw, Lw, pd = self._world_photons(np.take(u_dir, world, axis=0))
            w[world] = ww
            p_w[world] = Q0 * pw
            p_d[world] = P0 * pd
            Le[world] = Lw
        for k, sun in enumerate(ctx.suns):
            m = np.flatnonzero(which == k + 1)
            if not len(m):
                continue
            P, Q = self._light_probs(k + 1)
            wk, pk = sun.sample(np.take(u_dir, m, axis=0))
            w[m], p_w[m], p_d[m], delta[m] = wk, Q * pk, P * pk, sun.delta
            Le[m] = sun.irradiance if sun.delta else sun.eval(wk)
        return w, p_w, Le, p_d, delta

    def _escape_suns(self, acc, lane, wm, beta, depth, dvcm, dvc, x_prev):
        """s = 0 for the suns with a cone: each its own light in the weights."""
        mis = self._mis
        for k, sun in enumerate(self.ctx.suns):
            if sun.delta:
                continue
            inside = np.nonzero(sun.inside(wm))[0]
            if not len(inside):
                continue
            P, Q = self._light_probs(k + 1)
            wv = wm[inside]
            p_j = sun.pdf(wv)
            weight = np.ones(len(inside))
            q = np.ones(len(inside))
            deep = depth[inside] > 0
            if deep.any():
                i = inside[deep]
                p_e = self._c(acc) * Q * p_j[deep] * self.pdf_region.pdf(wv[deep], x_prev[i])
                w_nee = mis(P * p_j[deep]) * dvcm[i] * (not self.drop_nee_from_weights)
                w_cam = w_nee + mis(p_e) * dvc[i]
                weight[deep] = 1.0 / (1.0 + w_cam)
                q[deep] = (1.0 + w_nee) / (1.0 + w_cam)
            val = beta[inside] * sun.eval(wv) * weight[:, None]
            acc.camera(lane[inside], val, 0, depth[inside] + 2)
            if acc.mom is not None:
                acc.moment(lane[inside], val, q)

    def _connect(self, acc, verts, cv, dvcm, dvc, max_vertices):
        """Connect each diffuse camera vertex (``cv``, one bounce) to every
        stored vertex i of its lane's light subpath with i + depth <=
        max_vertices: all pairs of the bounce at once, on lanes (both ends'
        BSDFs by ``bsdf.terms3``, one visibility query)."""
        ctx = self.ctx
        accel = ctx.accel
        mis = self._mis
        V = verts.slot.shape[1]
        # light vertices i = 1 .. max_vertices - depth (one depth per bounce):
        # the first columns of the slot table, gathered for the lane's rows
        cols = min(V, max_vertices - cv.depth)
        if cols <= 0:
            return
        # (a whole-row take, then the columns: a take from the column slice's
        # strided view costs 2x; one flat search and a divmod, 2D nonzero 2x)
        slot = np.ascontiguousarray(verts.slot.take(cv.lane, axis=0)[:, :cols]).reshape(-1)
        k = np.flatnonzero(slot >= 0)
        if not len(k):
            return
        c, j = np.divmod(k, cols)                   # camera vertex, light slot (i - 1)
        acc.work[2] += len(c)
        acc.work[3] += 1
        flat = slot.take(k)                         # the light vertex's column
        g = verts.rows
        xl, ngl, nsl, wol = g("p", flat), g("ng", flat), g("ns", flat), g("wo", flat)
        t = lambda a, i=c: a.take(i, axis=1)         # noqa: E731
        xc, ngc, nsc, woc = t(cv.p), t(cv.ng), t(cv.ns), t(cv.wo)
        v = xl - xc
        dist2 = v[0] * v[0]
        dist2 += v[1] * v[1]
        dist2 += v[2] * v[2]
        dist = np.sqrt(dist2)
        ok = dist > _TINY * accel.extent
        v /= dist + ~ok                               # camera vertex -> light vertex (1 off ok)
        dirn = v.astype(F32)
        k = len(c)
        nd = int(np.searchsorted(c, cv.nd))           # c ascending: the camera's kinds sorted
        f_c, pc_dir, pc_rev = bsdf.terms3(t(cv.color), cv.alpha.take(c) if cv.alpha is not None
                                          else None, woc, dirn, ngc, nsc, slice(nd, k))
        ndirn = np.negative(dirn)
        gl = np.flatnonzero(g("glossy", flat))
        f_l, pl_dir, pl_rev = bsdf.terms3(g("color", flat), g("alpha", flat) if len(gl) else None,
                                          wol, ndirn, ngl, nsl, gl, bsdf.IMPORTANCE)
        ok &= (f_c.max(axis=0) > 0) & (f_l.max(axis=0) > 0)
        sel = np.nonzero(ok)[0]
        if not len(sel):
            return
        # Visibility between the two vertices, each end moved off its surface.
        s_ = lambda a: a.take(sel, axis=1)           # noqa: E731
        dn, ngc, ngl = s_(dirn), s_(ngc), s_(ngl)
        a = accel.spawn3(s_(xc), ngc, dn)
        b = accel.spawn3(s_(xl), ngl, s_(ndirn))
        b -= a
        tmax = b[0] * b[0]
        tmax += b[1] * b[1]
        tmax += b[2] * b[2]
        np.sqrt(tmax, out=tmax)
        tmax *= 1.0 - 1e-5
        vis = np.nonzero(~accel.occluded3_tmax(a, dn, tmax, cv.prim.take(c.take(sel))))[0]
        if not len(vis):
            return
        sel = sel.take(vis)
        c, flat, j = c.take(sel), flat.take(sel), j.take(sel)
        dn, ngc, ngl = dn.take(vis, axis=1), ngc.take(vis, axis=1), ngl.take(vis, axis=1)
        d2 = dist2.take(sel)
        cos_c = np.abs(bsdf.dot3(ngc, dn)).astype(np.float64)
        cos_l = np.abs(bsdf.dot3(ngl, dn)).astype(np.float64)
        pc_dir, pc_rev, pl_dir, pl_rev = (x.take(sel).astype(np.float64)
                                          for x in (pc_dir, pc_rev, pl_dir, pl_rev))
        g_l = mis(pc_dir * cos_l / d2)
        w_light = g_l * (self.vm_weight + g("dvcm", flat) + g("dvc", flat) * mis(pl_rev))
        w_cam = mis(pl_dir * cos_c / d2) * (self.vm_weight + dvcm.take(c)
                                            + dvc.take(c) * mis(pc_rev))
        weight = 1.0 / (w_light + 1.0 + w_cam)
        contrib = cv.beta.take(c, axis=1).astype(np.float64)
        contrib *= f_c.take(sel, axis=1)
        contrib *= f_l.take(sel, axis=1)
        contrib *= g("beta", flat)
        contrib *= weight / d2
        acc.camera3(cv.lane.take(c), contrib, j + 2, np.full(len(c), cv.depth + 1),
                    distinct=False)
        if acc.mom is not None:      # the camera-only share: s = 1 (light vertex 1), s = 0
            cam_part = g_l * (np.where(j == 0, g("dvcm", flat), 0.0)
                              + g("dvcc", flat) * mis(pl_rev) * self.dvcc_in_moments)
            acc.moment(cv.lane.take(c), contrib.T, cam_part * weight)

    def _merge(self, acc, cv, dvcm, dvm, max_vertices):
        """Photon merging at diffuse camera vertices: none in BIDIR (engine/core/vcm.py)."""

    # -- statistics (the renderer's interface) ---------------------------------------------
    def record(self, b: BidirBatch):
        self._totals["paths"] += b.paths
        self._totals["reached_camera"] += b.reached_camera
        self._totals["work"] = [a + int(x) for a, x in zip(self._totals["work"], b.work)]

    def warnings(self) -> list:
        return []

    def summary(self) -> dict:
        t = self._totals
        return {
            "light_paths": t["paths"],
            "photon_camera_share": t["reached_camera"] / max(t["paths"], 1),
            "plane_domain": self.ctx.settings.plane_domain,
            "direction_sampling": self.ctx.settings.direction_sampling,
            "mis": "BALANCE" if self.mis_exponent == 1.0 else "POWER",
            # work units (camera vertices and NEE rays, light vertices and splats,
            # connection pairs): the pilot's cost model
            "work": list(t["work"]),
        }


class _LightVertices:
    """The non-delta light vertices of a batch as lanes, in the order they
    were stored (``store`` keeps references to each bounce's arrays and
    concatenates them once, in ``finish``: no scatter into (paths, depth)
    arrays), and ``slot`` (paths, V): the column of vertex (path, depth - 1),
    -1 where there is none.  Fields: position p (3, k) float64; normals ng,
    ns, direction wo towards the previous light vertex and colour (3, k)
    float32; flux arriving beta (3, k) (float32, or float64 for flux beyond
    float32's range); GGX alpha (k,) float32 and the GLOSSY flag (k,); the
    MIS quantities at arrival (k,) float64; the triangle (k,)."""

    FIELDS = ("p", "ng", "ns", "color", "alpha", "glossy", "wo", "beta", "dvcm", "dvc", "dvm",
              "prim")
    _EMPTY = {"p": ((3, 0), np.float64), "ng": ((3, 0), F32), "ns": ((3, 0), F32),
              "color": ((3, 0), F32), "alpha": ((0,), F32), "glossy": ((0,), bool),
              "wo": ((3, 0), F32), "beta": ((3, 0), F32), "dvcm": ((0,), np.float64),
              "dvc": ((0,), np.float64), "dvm": ((0,), np.float64), "prim": ((0,), np.int64)}

    def __init__(self, n, max_vertices):
        V = max(max_vertices, 1)
        self.slot = np.full((n, V), -1, np.int64)
        self.count = 0
        self._parts = {f: [] for f in self.FIELDS}
        self._dvcc = []                  # the pilot's camera-only part of dVC (not in FIELDS)
        self.dvcc = None

    @property
    def valid(self):
        return self.slot >= 0

    def store(self, lane, depth, p, ng, ns, color, alpha, glossy, wo, beta, dvcm, dvc, dvm, prim,
              dvcc=None):
        """Vertices of one bounce (all at ``depth``), the fields as lanes
        (``dvcc``: the pilot's camera-only part of dVC, or None)."""
        k = len(lane)
        self.slot.reshape(-1)[lane * self.slot.shape[1] + (depth - 1)] = self.count + np.arange(k)
        self.count += k
        for name, value in zip(self.FIELDS, (p, ng, ns, color, alpha, glossy, wo, beta, dvcm, dvc,
                                             dvm, prim)):
            self._parts[name].append(value)
        if dvcc is not None:
            self._dvcc.append(dvcc)

    def finish(self):
        for name in self.FIELDS:
            parts = self._parts[name]
            if parts:
                setattr(self, name, np.ascontiguousarray(parts[0]) if len(parts) == 1
                        else np.concatenate(parts, axis=-1))
            else:
                shape, dt = self._EMPTY[name]
                setattr(self, name, np.zeros(shape, dt))
        if self._dvcc:
            self.dvcc = np.concatenate(self._dvcc)
        del self._parts, self._dvcc
        return self

    @classmethod
    def view(cls, slot, arrays):
        """Vertices given as flat lane arrays (``arrays[name]``) and a slot table."""
        v = cls.__new__(cls)
        v.slot = slot
        v.count = arrays["p"].shape[-1]
        for name in cls.FIELDS:
            setattr(v, name, arrays[name])
        v.dvcc = None
        return v

    def rows(self, name, flat):
        """Field ``name`` of the vertices ``flat`` (a ``take`` along the last axis)."""
        return getattr(self, name).take(flat, axis=-1)


class _CameraVertices:
    """The non-delta camera vertices of one bounce as lanes (the strategies'
    argument): batch lane, depth (one int), position (3, m) float64,
    normals, colour, wo, throughput (3, m) float32, GGX alpha (m,) or None,
    ``nd``: DIFFUSE lanes are [0, nd), GLOSSY the rest; triangle, material."""

    __slots__ = ("lane", "depth", "p", "ng", "ns", "color", "alpha", "nd", "wo", "beta", "prim",
                 "mid")

    def __init__(self, lane, depth, p, ng, ns, color, alpha, nd, wo, beta, prim, mid):
        self.lane, self.depth, self.p, self.ng, self.ns = lane, depth, p, ng, ns
        self.color, self.alpha, self.nd, self.wo, self.beta = color, alpha, nd, wo, beta
        self.prim, self.mid = prim, mid


def _cos_in(ng, wo):
    """|ng . wo| at a vertex just reached (kept off 0), float64 for the weights."""
    return np.maximum(np.abs(bsdf.dot3(ng, wo)), F32(_TINY)).astype(np.float64)


def _arrive(mis, cos_in, p, o, dvcm, dvc, dvm):
    """The MIS quantities on arriving at vertices p (3, n) from o (3, n):
    dVCM times mis(|p - o|^2) (``o`` None: the previous vertex is at infinity,
    no distance term), then all three over mis(cos_in)."""
    m_in = mis(cos_in)
    if o is not None:
        e = p - o
        dist2 = e[0] * e[0]
        dist2 += e[1] * e[1]
        dist2 += e[2] * e[2]
        dvcm = dvcm * mis(dist2)
    return dvcm / m_in, dvc / m_in, dvm / m_in


class _Accum:
    """Sums of one batch: camera-side radiance per lane, splats per pixel,
    and (optionally) the same split by strategy (s, t)."""

    def __init__(self, n, npix, keep_strategies, merging=False, fraction=1.0, moments=False,
                 light=True):
        self.n, self.npix = n, npix
        self.c = fraction                        # light subpath probability per pass
        self.light = light                       # this pass has light subpaths (per lane:
                                                 # a job of several passes)
        # camera vertices, light vertices, connection pairs; light-side calls,
        # camera bounces; camera samples (LightFractionPilot's cost model)
        self.work = [0, 0, 0, 0, 0, n]
        # the pilot (LightFractionPilot): moments of the camera side per lane,
        # the splats' as (pixel, moments) rows binned by the pilot
        self.mom = np.zeros((n, len(LIGHT_FRACTIONS))) if moments else None
        self.mom_splats = []
        # camera-side radiance per lane, a row per channel: a lane's three
        # sums are gathered and put back along contiguous rows (2.5-2.9x
        # faster than an (n, 3) fancy-index add: bench/bench_accum.py), and
        # the lanes' values arrive as rows
        self.rad3 = np.zeros((3, n))
        self.splat_pix, self.splat_val, self.splat_sid = [], [], []
        self.reached = np.zeros(n, bool)
        # the pilot: per lane, whether its first surface vertex is delta, and
        # its camera vertices (the camera multiplicity's class and cost)
        self.first_delta = np.zeros(n, bool) if moments else None
        self.lane_vertices = np.zeros(n) if moments else None
        # per lane, the weight of its camera-only strategies (s = 0, 1): 1 / K
        # on the K camera lanes of a pixel with K camera samples per pass
        # (renderer.camera_lanes), None: 1 everywhere
        self.camera_scale = None
        self.scale_all = False                   # the wrong variant: connections too
        self.keep = keep_strategies
        self.strat = np.zeros((n, REST + 1, 3)) if keep_strategies else None
        self.merged = np.zeros((n, MERGE_BUCKETS, 3)) if keep_strategies and merging else None
        self.nonfinite = 0                       # NaN/Inf splats, dropped before binning
        self.repeats = False                     # camera lanes repeat (Fresnel splitting)

    @property
    def radiance(self):
        """(n, 3) camera-side radiance per lane."""
        return np.ascontiguousarray(self.rad3.T)

    def camera(self, lane, value, s, t, distinct=True):
        """``camera3`` for (m, 3) rows ``value``."""
        self.camera3(lane, value.T, s, t, distinct)

    def camera3(self, lane, value, s, t, distinct=True):
        """Camera-side radiance (3, m) float64 ``value`` of strategy (s, t) at
        ``lane``; ``distinct``: no lane twice in the call."""
        if self.camera_scale is not None and (self.scale_all or (np.ndim(s) == 0 and s < 2)):
            value = value * self.camera_scale.take(lane)
        if distinct and not self.repeats:
            for c in range(3):
                r = self.rad3[c]
                r[lane] = r.take(lane) + value[c]
        else:
            add_rgb3(self.rad3, lane, value)
        if self.keep:
            sid = _sid(np.broadcast_to(s, lane.shape), t)
            np.add.at(self.strat, (lane, sid), value.T)

    def merge(self, lane, value, depth):
        """Merged radiance (3, m) float64 (VCM), lanes repeated; ``depth``:
        each merged path's surface vertices (the strategy images keep merges
        by depth)."""
        add_rgb3(self.rad3, lane, value)
        if self.merged is not None:
            bucket = np.minimum(depth, MAX_STRATEGY_DEPTH + 1) - 1
            np.add.at(self.merged, (lane, bucket), value.T)

    def moment(self, where, rows, q, splat=False):
        """The pilot's moments of contributions ``rows`` (m, 3) at lanes (or,
        ``splat``, pixels) ``where``, whose weights give the share ``q`` to the
        camera-only strategies: per candidate c, lum^2 / (q + (c / c0) (1 - q))
        with c0 this batch's fraction (``LightFractionPilot``).  Lanes are
        binned here (the batch's n), splats kept as rows (no image-sized
        work per call)."""
        lum = luminance(rows)                          # (no BLAS: smallmat.py)
        fin = np.isfinite(lum)
        if not fin.all():
            where, lum = where[fin], lum[fin]
            q = np.broadcast_to(q, fin.shape)[fin]
        q = np.clip(np.broadcast_to(np.asarray(q, np.float64), lum.shape), 0.0, 1.0)
        sq = lum * lum
        ratio = np.asarray(LIGHT_FRACTIONS) / self.c
        with np.errstate(divide="ignore", invalid="ignore"):
            den = q[:, None] + ratio[None, :] * (1.0 - q)[:, None]
            val = np.where(sq[:, None] > 0, sq[:, None] / den, 0.0)        # (m, K)
        if splat:
            self.mom_splats.append((np.asarray(where, np.int64), val))
        else:
            # one bincount over the flat (lane, candidate) index (through the
            # distinct lanes when they are few): each cell sums the same
            # values in the same order as one column's bincount would
            add_rgb(self.mom, np.asarray(where, np.int64), val)

    def splat(self, pix, value, depth_light, lane):
        fin = finite_rows(value)
        if not fin.all():
            self.nonfinite += int((~fin).sum())
            pix, value, depth_light, lane = pix[fin], value[fin], depth_light[fin], lane[fin]
        self.splat_pix.append(pix)
        self.splat_val.append(value)
        self.reached[lane] = True
        if self.keep:
            self.splat_sid.append(_sid(depth_light + 1, np.ones_like(depth_light)))

    def batch(self, n, rows=False):
        """The batch's result; ``rows``: the t = 1 splats as rows
        (``image_pix``, ``image_rows``, ``image`` None) where that is cheaper
        than a frame-sized image (``light_tracer.splat_rows``)."""
        splat_pix = splat_val = None
        if self.mom is not None:             # the splats' pilot moments as rows
            parts = self.mom_splats or [(np.zeros(0, np.int64),
                                         np.zeros((0, len(LIGHT_FRACTIONS))))]
            splat_pix = np.concatenate([p for p, _ in parts])
            splat_val = np.concatenate([v for _, v in parts])
        px = val = strat_splat = None
        if self.keep:
            strat_splat = np.zeros((self.npix, REST + 1, 3))
        if self.splat_pix:
            px, val = np.concatenate(self.splat_pix), np.concatenate(self.splat_val)
            if self.keep:
                sid = np.concatenate(self.splat_sid)
                key = px * (REST + 1) + sid
                for c in range(3):
                    strat_splat[:, :, c] = np.bincount(
                        key, weights=val[:, c], minlength=self.npix * (REST + 1)).reshape(self.npix, REST + 1)
        # (the strategy images are frame-sized anyway: no rows beside them)
        return BidirBatch(**splat_fields(px, val, self.npix, rows and not self.keep),
                          radiance=self.radiance, paths=n,
                          reached_camera=int(self.reached.sum()),
                          strategy_camera=self.strat, strategy_splat=strat_splat,
                          strategy_merge=self.merged, nonfinite=self.nonfinite,
                          moments=self.mom, work=tuple(self.work),
                          moment_pix=splat_pix, moment_val=splat_val,
                          first_delta=self.first_delta, lane_vertices=self.lane_vertices)
