"""VCM: vertex connection and merging on top of BIDIR (DESIGN.md sec. 12).

Georgiev et al. 2012 ("Light transport simulation with vertex connection
and merging"; Hachisuka et al. 2012 for the path-space view), in the
recursive bookkeeping of SmallVCM: every subpath vertex carries dVCM, dVC
and dVM; with eta = pi r^2 N (N light subpaths per pass, r the pass's
radius) the connections' weights gain the term mis(eta) (``vm_weight``) and
merges are weighted against the connections with mis(1 / eta)
(``vc_weight``).  The hooks live in ``bidir.BidirTracer``; with both
factors 0 that class is BIDIR exactly.

A pass has two phases:
1. the light subpaths of all N = pixels lanes (photon number pass x pixels
   + pixel, as LIGHT and BIDIR), traced in chunks of the batch size; their
   t = 1 splats are summed into the pass's image, their non-specular vertices
   kept as flat arrays (at most the pass's own light vertices) and put in a
   ``hashgrid.HashGrid`` of the pass's radius;
2. camera batches: BIDIR's strategies (connections to the light subpath of
   the same lane, gathered from the flat arrays), plus a merge at every
   non-specular camera vertex after the first (x1 never merges: ``_primary``)
   with the photons within r, in bounded batches of
   (camera vertex, photon) pairs.
The first camera batch of a pass to run builds phase 1 (under a lock; the
other batches of the pass wait for it); a pass's photons are dropped when
all its pixels have been traced.

Merge estimate at camera vertex x (throughput beta_c, towards the camera wo),
photon j (flux beta_j arriving from w_j):
    beta_c f(x, wo, w_j) beta_j w_merge / (pi r^2 N)
with f the diffuse BSDF without a cosine (the photon density is per unit
area).  Radius of pass i (0-based): r_i = r_0 (i + 1)^((alpha - 1) / 2)
(Knaus and Zwicker 2011), so the bias vanishes as passes accumulate.
Automatic r_0: ``RADIUS_PIXELS`` pixel footprints at the distance from the
camera to the centre of the scene's bounds (orthographic: the pixel's side).

No merging at the primary camera vertex x1 (``merge_at_primary = False``):
there a merge only blurs the t = 1 splats of the same photons (see
``VcmTracer._primary``); merges start at x2 (behind glass or a mirror, or
after a diffuse bounce), where light tracing cannot reach the camera.
"""
from __future__ import annotations

import copy
import threading
from dataclasses import dataclass

import numpy as np

from . import bsdf
from .bidir import BidirBatch, BidirTracer, _Accum, _LightVertices, _rows64
from .hashgrid import HashGrid

RADIUS_PIXELS = 1.0          # automatic r_0, in pixel footprints (bench/bench_vcm_radius.py:
                             # 0.5 and 1 tie within noise on most bench scenes, 2 is worst
                             # on sparse, where merges at x2 blur the light between the
                             # ball and its tile)
MAX_PAIRS = 1 << 17          # (camera vertex, photon) candidates per merge batch


def automatic_radius(camera, box) -> float:
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    side = float(np.sqrt(camera.pixel_area))
    if camera.orthographic:
        r = RADIUS_PIXELS * side
    else:
        dist = float(np.linalg.norm(0.5 * (lo + hi) - camera.origin))
        r = RADIUS_PIXELS * side * max(dist, 1e-6)
    extent = float(np.linalg.norm(hi - lo))
    return float(np.clip(r, 1e-6 * max(extent, 1e-9), 0.1 * max(extent, 1e-9)))


def light_chunk(batch_pixels: int) -> int:
    """Light subpaths per chunk when a pass traces its photons: the camera
    batch size, at least 1024 (a function of the batch split only)."""
    return max(int(batch_pixels), 1024)


@dataclass
class VcmPassBatch(BidirBatch):
    """A whole VCM pass (``VcmTracer.trace_pass``): ``radiance`` and the
    strategy arrays cover every pixel; ``pass_index`` feeds the summary."""
    pass_index: int = 0


def pass_radius(r0: float, alpha: float, pass_index: int) -> float:
    return float(r0) * float(pass_index + 1) ** ((float(alpha) - 1.0) / 2.0)


class _Photons:
    """The diffuse light vertices of one pass as flat arrays, plus the slot
    table (lane, depth - 1) -> flat index (-1: none) for connections."""

    FIELDS = _LightVertices.FIELDS       # lanes: (3, k) or (k,), as _LightVertices

    def __init__(self, npix, V):
        self.slot = np.full((npix, V), -1, np.int64)
        self.parts = {f: [] for f in self.FIELDS}
        self.depth_parts = []
        self.count = 0

    def add(self, verts: _LightVertices, lanes: np.ndarray):
        lane, j = np.nonzero(verts.valid)                 # (lane, depth) order
        rows = verts.slot[lane, j]
        self.slot[lanes[lane], j] = self.count + np.arange(len(lane))
        self.count += len(lane)
        for f in self.FIELDS:
            self.parts[f].append(verts.rows(f, rows))
        self.depth_parts.append(j + 1)

    def finish(self, radius):
        for f in self.FIELDS:
            setattr(self, f, np.concatenate(self.parts[f], axis=-1) if self.parts[f] else None)
        self.depth = np.concatenate(self.depth_parts) if self.depth_parts else np.zeros(0, np.int64)
        del self.parts, self.depth_parts
        self.grid = HashGrid(self.p.T if self.count else np.zeros((0, 3)), radius)

    def lane_view(self, lanes) -> _LightVertices:
        """BIDIR's light vertices for the camera batch ``lanes``: the pass's
        flat arrays themselves, with the lanes' rows of the slot table."""
        empty = _LightVertices(0, self.slot.shape[1]).finish()
        arrays = {f: getattr(self, f) if getattr(self, f) is not None else getattr(empty, f)
                  for f in self.FIELDS}
        return _LightVertices.view(np.take(self.slot, lanes, axis=0), arrays)


class _Pass:
    def __init__(self):
        self.lock = threading.Lock()
        self.ready = False
        self.done_pixels = 0


class VcmTracer(BidirTracer):
    """BIDIR plus merging; ``trace(pixels, camera, light, pass_index)``."""

    def __init__(self, ctx):
        super().__init__(ctx)
        s = ctx.settings
        self.alpha = float(s.vcm_alpha)
        self.r0 = float(s.vcm_radius) if s.vcm_radius > 0 else automatic_radius(ctx.camera, ctx.accel.box)
        # Test hooks for deliberately wrong estimators (tests/test_vcm.py):
        self.kernel_area_scale = 1.0            # merge normalized by scale x pi r^2 (wrong if != 1)
        self.merge_weighted = True              # False: merges counted with weight 1
        # No merging at the primary camera vertex (see ``_primary``); True:
        # SmallVCM's rule (every non-specular camera vertex merges).
        self.merge_at_primary = False
        self.primary_in_weights = False         # True (wrong, tests only): the skipped
        #                                         primary merges still counted in the weights
        # (wrong, tests only) the weights that still count them, by name:
        # "splat", "nee", "connect", "update_dvc", "update_dvm"
        self.primary_kept_in = ()
        self._camera_first = False              # the next camera _scatter_update is x1 -> x2
        self._passes = {}
        self._passes_lock = threading.Lock()
        self._last_pass = 0                     # highest pass traced (for the summary)

    # -- per pass ------------------------------------------------------------------
    def radius(self, pass_index):
        return pass_radius(self.r0, self.alpha, pass_index)

    def _for_pass(self, pass_index):
        """A shallow copy carrying the pass's MIS factors (batches of two
        passes may run at once on different threads)."""
        r = self.radius(pass_index)
        eta = np.pi * r * r * float(self.ctx.camera.num_pixels)
        t = copy.copy(self)
        t.pass_r = r
        t.vm_weight = self._mis(eta)
        t.vc_weight = self._mis(1.0 / eta)
        return t

    def _pass_data(self, t, pass_index, chunk):
        with self._passes_lock:
            pd = self._passes.setdefault(pass_index, _Pass())
        with pd.lock:
            if not pd.ready:
                t._build_pass(pd, pass_index, chunk)
                pd.ready = True
        return pd

    def _build_pass(self, pd, pass_index, chunk):
        ctx = self.ctx
        npix = ctx.camera.num_pixels
        photons = _Photons(npix, max(ctx.settings.max_bounces + 1, 1))
        image = np.zeros((npix, 3))
        strat = None
        reached, nonfinite = 0, 0
        for a in range(0, npix, chunk):
            lanes = np.arange(a, min(a + chunk, npix))
            stream = ctx.sampler.stream(np.zeros(len(lanes), np.int64), pass_index * npix + lanes)
            acc = _Accum(len(lanes), npix, self.keep_strategies)
            verts = self._trace_light(len(lanes), stream, acc)
            b = acc.batch(len(lanes))
            image += b.image
            if b.strategy_splat is not None:
                strat = b.strategy_splat if strat is None else strat + b.strategy_splat
            reached += b.reached_camera
            nonfinite += b.nonfinite
            photons.add(verts, lanes)
        photons.finish(self.pass_r)
        pd.photons, pd.image, pd.strat = photons, image, strat
        pd.reached, pd.nonfinite = reached, nonfinite

    # -- one batch ---------------------------------------------------------------------
    def trace(self, pixels, rng, light=None, pass_index=0, chunk=None) -> BidirBatch:
        """``rng``: the camera stream of ``pixels``; the light subpaths come
        from ``ctx.sampler`` (the pass's photons), so ``light`` is unused.
        ``chunk``: light subpaths per chunk of the pass's photon tracing (the
        renderer passes ``light_chunk(batch size)``, as ``trace_pass`` uses,
        so a batch's result does not depend on which batch built the pass)."""
        ctx = self.ctx
        n = len(pixels)
        npix = ctx.camera.num_pixels
        t = self._for_pass(pass_index)
        pd = self._pass_data(t, pass_index, chunk or light_chunk(n))
        t._photons = pd.photons
        acc = _Accum(n, npix, self.keep_strategies, merging=True)
        t._trace_camera(pixels, rng, pd.photons.lane_view(pixels), acc)
        b = acc.batch(n)
        with self._passes_lock:
            pd.done_pixels += n
            first = not getattr(pd, "claimed", False)
            pd.claimed = True
            if pd.done_pixels >= npix:
                self._passes.pop(pass_index, None)
        # The pass's splats and light-path count travel with one batch only.
        if first:
            b.image, b.paths, b.reached_camera, b.nonfinite = pd.image, npix, pd.reached, pd.nonfinite
            b.strategy_splat = pd.strat
        else:
            b.image = np.zeros((npix, 3))
            b.paths, b.reached_camera, b.nonfinite = 0, 0, 0
            if self.keep_strategies:
                b.strategy_splat = np.zeros_like(b.strategy_splat)
        with self._passes_lock:
            self._last_pass = max(self._last_pass, int(pass_index))
        return b

    # -- one whole pass (a worker process's job) -------------------------------------
    def trace_pass(self, pass_index, batch_pixels) -> "VcmPassBatch":
        """Pass ``pass_index`` in one call: its light subpaths and photon grid
        (chunks of ``light_chunk(batch_pixels)``), then the camera subpaths of
        every pixel in the renderer's fixed batches of ``batch_pixels`` (one
        batch's camera vertices in memory at a time).  The result holds the
        camera radiance of all pixels, the pass's splats and statistics: the
        same numbers, bit for bit, as the batches of ``trace`` on the same
        split (each batch's camera subpaths see the same photons), so a render
        made of whole passes (worker processes) equals one made of batches
        (threads).  The pass's photons are dropped on return."""
        ctx = self.ctx
        npix = ctx.camera.num_pixels
        size = max(int(batch_pixels), 1)
        t = self._for_pass(pass_index)
        pd = _Pass()
        t._build_pass(pd, pass_index, light_chunk(size))
        t._photons = pd.photons
        keep = self.keep_strategies
        radiance = np.zeros((npix, 3))
        strat_camera = strat_merge = None
        for a in range(0, npix, size):
            pixels = np.arange(a, min(a + size, npix))
            acc = _Accum(len(pixels), npix, keep, merging=True)
            t._trace_camera(pixels, ctx.sampler.stream(pixels, pass_index),
                            pd.photons.lane_view(pixels), acc)
            # the camera side only: a camera batch makes no splats (trace()
            # replaces its image, paths and counts by the pass's, too)
            cut = slice(a, a + len(pixels))
            radiance[cut] = acc.radiance
            if keep:
                if strat_camera is None:
                    strat_camera = np.zeros((npix,) + acc.strat.shape[1:])
                    strat_merge = np.zeros((npix,) + acc.merged.shape[1:])
                strat_camera[cut] = acc.strat
                strat_merge[cut] = acc.merged
            del acc
        t._photons = pd.photons = None
        return VcmPassBatch(radiance=radiance, image=pd.image, paths=npix,
                            reached_camera=pd.reached, strategy_camera=strat_camera,
                            strategy_splat=pd.strat, strategy_merge=strat_merge,
                            nonfinite=pd.nonfinite, pass_index=int(pass_index))

    def record(self, b: BidirBatch):
        super().record(b)
        if isinstance(b, VcmPassBatch):     # a whole pass (worker processes)
            with self._passes_lock:
                self._last_pass = max(self._last_pass, int(b.pass_index))

    # -- no merging at the primary camera vertex ----------------------------------------
    # A merge at x1 (the camera ray's first hit) estimates the same light as
    # the light subpaths' t = 1 splats of the same photons, blurred over r: with
    # r = k pixel footprints its weight against them is pi k^2 : 1, so it takes
    # most of their share and blurs it (bias at every edge of the image, no new
    # paths).  So x1 never merges, and every weight that counts a merge at x1
    # leaves it out; these are BidirTracer's hooks, which see whole wavefront
    # steps (one depth per call, the camera's first step at depth 1):
    # - the t = 1 splat (its light vertex is x1): no vm term;
    # - NEE and connections from x1 (camera side): no vm term;
    # - the camera's MIS update x1 -> x2: no vm term in dVC, no "+1" in dVM.
    # The light subpaths' own vm terms count merges at vertices >= 2 from the
    # camera and stay.  With merge_at_primary = True this is SmallVCM's VCM.
    def _primary(self, term):
        """Does ``term``'s weight leave out the (skipped) merges at x1?"""
        return (not self.merge_at_primary and not self.primary_in_weights
                and term not in self.primary_kept_in)

    def _splat(self, acc, *lanes):
        if not self._primary("splat"):
            return super()._splat(acc, *lanes)
        vm, self.vm_weight = self.vm_weight, 0.0
        try:
            super()._splat(acc, *lanes)
        finally:
            self.vm_weight = vm

    def _trace_camera(self, pixels, rng, verts, acc):
        self._camera_first = True
        try:
            super()._trace_camera(pixels, rng, verts, acc)
        finally:
            self._camera_first = False

    def _nee(self, acc, rng, cv, dvcm, dvc):
        if not (self._primary("nee") and cv.depth == 1):
            return super()._nee(acc, rng, cv, dvcm, dvc)
        vm, self.vm_weight = self.vm_weight, 0.0          # the world's and the suns' NEE
        try:
            super()._nee(acc, rng, cv, dvcm, dvc)
        finally:
            self.vm_weight = vm

    def _connect(self, acc, verts, cv, dvcm, dvc, max_vertices):
        if self._primary("connect") and cv.depth == 1:
            # the camera side's weight is mis(.) (vm + dVCM + dVC mis(.)) and
            # dVC = 0 at x1; the light side keeps its vm term (a merge at the
            # light vertex, 2 vertices from the camera)
            dvcm = dvcm - self.vm_weight
        super()._connect(acc, verts, cv, dvcm, dvc, max_vertices)

    def _scatter_update(self, dvcm, dvc, cos_out, pdf, delta, dvm, rev):
        first, self._camera_first = self._camera_first, False
        drop_dvc, drop_dvm = first and self._primary("update_dvc"), first and self._primary("update_dvm")
        if not (drop_dvc or drop_dvm):
            return super()._scatter_update(dvcm, dvc, cos_out, pdf, delta, dvm, rev)
        vm = self.vm_weight
        if drop_dvc:
            self.vm_weight = 0.0
        try:
            new_dvcm, new_dvc, new_dvm = super()._scatter_update(dvcm, dvc, cos_out, pdf, delta,
                                                                 dvm, rev)
        finally:
            self.vm_weight = vm
        if drop_dvm:
            # dVM = g (dVM mrev + dVCM vc + 1) at a non-delta x1: drop the 1 (g as bidir's)
            g = self._mis(cos_out / np.where(pdf > 0, pdf, 1.0))
            new_dvm = np.where(delta, new_dvm, new_dvm - g)
        return new_dvcm, new_dvc, new_dvm

    # -- the merge ---------------------------------------------------------------------
    def _merge(self, acc, cv, dvcm, dvm, max_vertices):
        ph = self._photons
        if not ph.count:
            return
        if not self.merge_at_primary and cv.depth == 1:
            return                                      # no merging at x1 (``_primary``)
        mis = self._mis
        r = self.pass_r
        norm = 1.0 / (self.kernel_area_scale * np.pi * r * r * float(self.ctx.camera.num_pixels))
        # every camera vertex of the call has depth cv.depth: a photon of depth i merges when
        # cv.depth + i - 1 <= max_vertices
        for c, j in ph.grid.pairs(_rows64(cv.p), MAX_PAIRS):
            ok = ph.depth.take(j) <= max_vertices + 1 - cv.depth
            if not ok.all():
                c, j = c[ok], j[ok]
            if not len(c):
                continue
            wi = ph.wo.take(j, axis=1)                      # the photon came from wi
            t = lambda a: a.take(c, axis=1)                 # noqa: E731
            woc, ngc, nsc = t(cv.wo), t(cv.ng), t(cv.ns)
            # The camera vertex's BSDF (diffuse, or GGX on the lanes past cv.nd):
            # f |wi.ns|, the pdf of wi given wo and of wo given wi.
            fcos, pdf_dir, pdf_rev = bsdf.terms3(t(cv.color), cv.alpha.take(c) if cv.alpha is not
                                                 None else None, woc, wi, ngc, nsc,
                                                 np.flatnonzero(c >= cv.nd))
            _, nsf = bsdf.facing3(woc, ngc, nsc)
            cos_i = bsdf.dot3(wi, nsf)
            keep = np.nonzero((fcos.max(axis=0) > 0) & (cos_i > 1e-12))[0]
            if not len(keep):
                continue
            c, j = c.take(keep), j.take(keep)
            pdf_dir = pdf_dir.take(keep).astype(np.float64)
            pdf_rev = pdf_rev.take(keep).astype(np.float64)
            if self.merge_weighted:
                w_light = ph.dvcm.take(j) * self.vc_weight + ph.dvm.take(j) * mis(pdf_dir)
                w_cam = dvcm.take(c) * self.vc_weight + dvm.take(c) * mis(pdf_rev)
                weight = 1.0 / (w_light + 1.0 + w_cam)
            else:                                           # wrong variant (tests only)
                weight = np.ones(len(c))
            value = cv.beta.take(c, axis=1).astype(np.float64)
            value *= fcos.take(keep, axis=1)
            value /= cos_i.take(keep)                       # the BSDF without the cosine
            value *= ph.beta.take(j, axis=1)
            value *= weight * norm
            acc.merge(cv.lane.take(c), value, cv.depth + ph.depth.take(j) - 1)

    def summary(self) -> dict:
        out = super().summary()
        out.pop("work", None)       # BIDIR's pilot cost model (VCM has no pilot)
        out.update(vcm_radius0=self.r0, vcm_alpha=self.alpha, vcm_radius_last=self.radius(self._last_pass))
        return out
