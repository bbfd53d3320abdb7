"""Sun lamps and the choice between the lights (the world and the suns).

A sun (Blender's Sun lamp, Cycles semantics, measured with Cycles 5.0):
- ``direction``: unit vector from the scene towards the sun (the lamp's local
  +Z in world space; the lamp shines along its -Z);
- ``irradiance`` E = Strength x Color, in W/m^2 on a surface perpendicular to
  the sun, whatever the angle (Cycles renders a diffuse plane of albedo rho at
  normal incidence as rho E / pi for angles 0, 10, 90 and 170 degrees);
- ``angle``: the cone's full angle; its half angle a.  Directions are uniform
  in the cone, pdf 1 / (2 pi (1 - cos a)), and the radiance inside it is
  uniform, L = E / (pi sin^2 a), so that the cosine-weighted integral over the
  cone at normal incidence is E.  Angle 0 is a delta direction: no pdf, no
  MIS, never hit by a BSDF-sampled ray.

Light selection (one light per NEE sample, one per photon):
- next event estimation (PATH, and the camera half of LIGHT) picks a light in
  proportion to its power as an average surface receives it: the world
  int L dw / 4, a sun E / 4 (luminance), mixed 90/10 with a uniform choice
  among the lights that are not black, so no light starves.  The non-delta
  lights (the world and suns with angle > 0) form one mixture density
  p_mix(w) = sum_j P_j p_j(w); NEE and BSDF sampling are MIS-weighted against
  p_mix, so a direction that falls in a sun's cone and on the world is counted
  once.  A delta sun contributes f E / P_sun, unweighted.
- emission (LIGHT, BIDIR) picks a light in proportion to the power it sends through
  the plane region: the world sum over texels of Y(L) A(w) dw, a sun Y(E)
  times A(w_sun) (the mean of A over 64 directions of the cone when the angle
  is not 0).  A photon of light j has p_e = Q_j p_j(w) p(y|w) (Q_j the
  split); BIDIR's direct pdf of light j is P_j p_j(w) (P_j the NEE choice),
  a delta sun's p_j being 1 in both.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .smallmat import dot_rows, rotate_rows
from .environment import (LUMA, Environment, add_cols, eval_and_pdf3, grid_areas, lanes_env,
                          lanes_sampler, put_cols)

F32 = np.float32

NEE_UNIFORM_MIX = 0.1          # share of the NEE light choice that is uniform
CONE_AREA_DIRS = 64            # directions that average A(w) over a sun's cone
MIN_HALF_ANGLE = 1e-6          # radians: below it a sun is a delta direction


@dataclass
class SunData:
    """One Sun lamp as plain data (the exporter fills it)."""
    direction: np.ndarray              # (3,) towards the sun
    color: np.ndarray                  # (3,)
    strength: float                    # W/m^2
    angle: float = 0.0                 # full cone angle, radians
    name: str = "Sun"


def _frame(w):
    """Two unit vectors perpendicular to the unit vector w (3,)."""
    a = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t = np.cross(w, a)
    t /= np.linalg.norm(t)
    return t, np.cross(w, t)


class Sun:
    """A sun's radiance, its cone sampler and the matching pdf."""

    def __init__(self, data: SunData):
        self.warnings = []
        self.name = data.name
        d = np.asarray(data.direction, np.float64).reshape(3)
        n = float(np.linalg.norm(d)) if np.isfinite(d).all() else 0.0
        self.direction = d / n if n > 0 else np.array([0.0, 0.0, 1.0])
        if not n > 0:
            self.warnings.append(f"Sun '{data.name}' has no valid direction; it points down -Z.")
        E = np.asarray(data.color, np.float64).reshape(3) * float(data.strength)
        if not np.isfinite(E).all():
            self.warnings.append(f"Sun '{data.name}': color/strength is not finite; it is off.")
            E = np.zeros(3)
        if (E < 0).any():
            self.warnings.append(f"Sun '{data.name}': negative color/strength clamped to 0.")
            E = np.maximum(E, 0.0)
        self.irradiance = E
        a = 0.5 * float(data.angle) if np.isfinite(data.angle) else 0.0
        self.half_angle = min(max(a, 0.0), 0.5 * np.pi)     # Blender caps the angle at 180 deg
        self.delta = self.half_angle < MIN_HALF_ANGLE
        self.cos_a = np.cos(self.half_angle)
        self.t, self.b = _frame(self.direction)
        if self.delta:
            self.solid_angle = 0.0
            self.radiance = np.zeros(3)
        else:
            self.solid_angle = 2.0 * np.pi * (1.0 - self.cos_a)
            self.radiance = E / (np.pi * np.sin(self.half_angle) ** 2)


    # float32 views of the attributes for the (3, n) lane kernels, read at
    # each call (tests change a sun's attributes on one render's instance)
    @property
    def _dir32(self):
        return self.direction.astype(F32)

    @property
    def _radiance32(self):
        return self.radiance.astype(self.lanes_dtype)[:, None]

    @property
    def lanes_dtype(self):
        """float32 unless this sun's radiance or irradiance is beyond its range."""
        top = max(float(np.abs(self.radiance).max()), float(np.abs(self.irradiance).max()))
        return np.dtype(np.float64 if top > 1e30 else np.float32)

    @property
    def _pdf32(self):
        return F32(1.0 / self.solid_angle) if not self.delta else F32(0.0)

    def power(self) -> float:
        return float(self.irradiance @ LUMA)

    def sample3(self, u0, u1):
        """``sample`` for float32 uniforms: directions (3, n) float32."""
        n = len(u0)
        if self.delta:
            return np.repeat(self._dir32[:, None], n, axis=1)
        cos_t = F32(1.0) - u0 * F32(1.0 - self.cos_a)
        sin_t = np.sqrt(np.maximum(F32(0.0), F32(1.0) - cos_t * cos_t))
        phi = F32(2.0 * np.pi) * u1
        local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t])
        return rotate_rows(np.stack([self.t, self.b, self.direction], axis=1).astype(F32), local)

    def inside3(self, w):
        """Directions (3, n) inside the cone."""
        dd = self._dir32
        c = dd[0] * w[0]
        c += dd[1] * w[1]
        c += dd[2] * w[2]
        return c >= F32(self.cos_a)

    # -- cone ---------------------------------------------------------------
    def sample(self, u):
        """(w (n, 3), pdf (n,)) from u (n, >= 2); a delta sun gives its
        direction with pdf 1 (the caller knows it is a delta)."""
        n = len(u)
        if self.delta:
            return np.broadcast_to(self.direction, (n, 3)).copy(), np.ones(n)
        cos_t = 1.0 - u[:, 0] * (1.0 - self.cos_a)
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
        phi = 2.0 * np.pi * u[:, 1]
        w = (cos_t[:, None] * self.direction + (sin_t * np.cos(phi))[:, None] * self.t
             + (sin_t * np.sin(phi))[:, None] * self.b)
        return w, np.full(n, 1.0 / self.solid_angle)

    def inside(self, w):
        return dot_rows(w, self.direction) >= self.cos_a     # (no BLAS: smallmat.py)

    def pdf(self, w):
        """Solid-angle density of ``sample`` (0 for a delta sun)."""
        if self.delta:
            return np.zeros(len(w))
        return np.where(self.inside(w), 1.0 / self.solid_angle, 0.0)

    def eval(self, w):
        """Radiance arriving from directions w (n, 3) (0 for a delta sun)."""
        if self.delta:
            return np.zeros((len(w), 3))
        return np.where(self.inside(w)[:, None], self.radiance, 0.0)

    def cone_directions(self, n=CONE_AREA_DIRS):
        """n fixed directions spread over the cone (a 2D lattice), for averages."""
        if self.delta:
            return self.direction[None]
        i = np.arange(n)
        u = np.stack([(i + 0.5) / n, np.mod(i * 0.6180339887498949, 1.0)], axis=1)
        return self.sample(u)[0]


def _choose(probs, u):
    """Index per u in [0, 1) by the cumulative probabilities ``probs``."""
    c = np.cumsum(probs)
    return np.minimum(np.searchsorted(c / c[-1], u, side="right"), len(probs) - 1)


def _choose32(probs, u, round_up=True):
    """``_choose`` for float32 u, by comparisons instead of a search: the
    float64 cumulative thresholds rounded up to float32 (u >= c exactly
    where u >= c rounded up, as u is a float32), and the index counts the
    thresholds at or below u (the last, 1, is above every u < 1), so the
    indices are the same (as int8, for up to 16 lights).  ``round_up=False``:
    the thresholds rounded to nearest (the tests' deliberately wrong variant)."""
    c = np.cumsum(probs)
    c = c / c[-1]
    if len(c) > 16:
        return _choose(probs, u)
    c32 = c.astype(F32)
    up = (c32 < c) & round_up
    c32[up] = np.nextafter(c32[up], F32(np.inf))
    which = np.zeros(len(u), np.int8)
    for t in c32[:-1]:
        which += u >= t
    return which


class LightSet:
    """The world plus the suns: NEE light choice and the mixture pdf."""

    def __init__(self, env, env_sampler, suns):
        self.env = env
        self.env_sampler = env_sampler
        self.suns = list(suns)
        self.cone_suns = [s for s in self.suns if not s.delta]
        world = self._world_nee_power()
        powers = np.array([world] + [s.power() for s in self.suns])
        on = powers > 0
        if on.any():
            p = (1.0 - NEE_UNIFORM_MIX) * powers / powers.sum() + NEE_UNIFORM_MIX * on / on.sum()
        else:
            p = np.zeros(len(powers))
            p[0] = 1.0
        self.nee_probs = p                    # [world, sun 0, sun 1, ...]
        # the choice's probability in the NEE pdf and the MIS weights (False
        # only in the tests' deliberately wrong variant)
        self.select_in_pdf = True

    @property
    def has_suns(self) -> bool:
        return bool(self.suns)

    def _world_nee_power(self) -> float:
        """Luminance of int L dw / 4 (the mean irradiance of a random plane)."""
        return 0.25 * world_integral(self.env)

    # -- escape (a BSDF-sampled ray leaves the scene) ------------------------
    def _pdf_probs(self):
        return self.nee_probs if self.select_in_pdf else np.ones_like(self.nee_probs)

    def eval_escape(self, w):
        """(radiance (n, 3) of the world and the cone suns, p_mix (n,))."""
        P = self._pdf_probs()
        L = self.env.eval(w)
        p = P[0] * self.env_sampler.pdf(w)
        for k, s in enumerate(self.suns):
            if not s.delta:
                L = L + s.eval(w)
                p = p + P[k + 1] * s.pdf(w)
        return L, p

    @property
    def lanes_dtype(self):
        """The radiance lanes' dtype: float32 unless a light is beyond its range."""
        return np.result_type(getattr(self.env, "lanes_dtype", np.float64),
                              *[s.lanes_dtype for s in self.suns])

    def eval_escape3(self, w, pdf=True):
        """``eval_escape`` for (3, n) float32 directions: (radiance (3, n), p_mix (n,));
        ``pdf=False``: (radiance, None), the same radiance without the pdf
        (escapes that no MIS weight needs: camera rays, after delta bounces)."""
        P = self._pdf_probs().astype(F32)
        if pdf:
            L, p = eval_and_pdf3(self.env, self.env_sampler, w)
            p *= P[0]
        else:
            L, p = lanes_env(self.env).eval3(w), None
        L = L.astype(self.lanes_dtype, copy=False)
        for k, s in enumerate(self.suns):
            if not s.delta:
                inside = np.nonzero(s.inside3(w))[0]
                if len(inside):
                    add_cols(L, inside, s._radiance32)
                    if pdf:
                        p[inside] += P[k + 1] * s._pdf32
        return L, p

    def sample_nee3(self, u):
        """``sample_nee`` for (3, n) float32 uniforms (rows: direction pair,
        light choice): (w (3, n), weight (3, n) = L / pdf, p_mix (n,), delta (n,)).
        Lanes that chose the world take its radiance from the sampled (u, t)
        and its pdf from the sample (no second lookup); the others evaluate
        the world at their direction."""
        n = u.shape[1]
        which = _choose32(self.nee_probs, u[2]) if u.dtype == F32 else _choose(self.nee_probs, u[2])
        sampler = lanes_sampler(self.env_sampler)
        P = self._pdf_probs().astype(F32)
        dt = self.lanes_dtype
        delta = np.zeros(n, bool)
        world = np.nonzero(which == 0)[0]
        if len(world) == n:                  # every lane chose the world
            w, pe, uu, tt = sampler.sample3(u[0], u[1])
            sun_lanes = []
        else:
            # the world's sample only on the lanes that chose it (every step
            # of sample3 / eval_ut3 is per lane: the same values as on all lanes)
            w = np.empty((3, n), F32)
            pe = np.zeros(n, F32)
            ww, pw, uu, tt = sampler.sample3(u[0].take(world), u[1].take(world))
            put_cols(w, world, ww)
            pe[world] = pw
            sun_lanes = []
            for k, s in enumerate(self.suns):
                m = np.nonzero(which == k + 1)[0]
                if len(m):
                    put_cols(w, m, s.sample3(u[0].take(m), u[1].take(m)))
                    delta[m] = s.delta
                    sun_lanes.append(m)
        # (u, t) comes only from the core's own TableSampler (lanes_sampler
        # wraps any other), and eval_ut3 only from the core's own Environment
        if uu is not None and type(self.env) is Environment:
            p_env = pe
            if not sun_lanes:
                L = self.env.eval_ut3(uu, tt).astype(dt, copy=False)
            else:
                L = np.empty((3, n), dt)
                if len(world):
                    put_cols(L, world, self.env.eval_ut3(uu, tt))
                m = sun_lanes[0] if len(sun_lanes) == 1 else np.concatenate(sun_lanes)
                Ls, ps = eval_and_pdf3(self.env, self.env_sampler, w.take(m, axis=1))
                put_cols(L, m, Ls)
                p_env[m] = ps
        else:
            L, p_env = eval_and_pdf3(self.env, self.env_sampler, w)
            L = L.astype(dt, copy=False)
        p = p_env * P[0]
        for k, s in enumerate(self.suns):          # the cones the directions fall in
            if not s.delta:
                inside = np.nonzero(s.inside3(w))[0]
                if len(inside):
                    add_cols(L, inside, s._radiance32)
                    p[inside] += P[k + 1] * s._pdf32
        weight = np.zeros(L.shape, np.result_type(L.dtype, p.dtype, dt))
        np.divide(L, p, out=weight, where=p > 0)              # L / p, 0 where p = 0
        weight = weight.astype(dt, copy=False)
        p_mix = p if not sun_lanes else np.where(delta, F32(0.0), p)
        for k, s in enumerate(self.suns):
            if s.delta:
                m = np.nonzero(which == k + 1)[0]
                if len(m):
                    weight[:, m] = (s.irradiance / self._pdf_probs()[k + 1]).astype(dt)[:, None]
        return w, weight, p_mix, delta

    # -- next event estimation ------------------------------------------------
    def sample_nee(self, u):
        """One light per row of u (n, 3): column 2 picks the light, 0-1 the
        direction.  Returns (w, weight (n, 3) = L / pdf for the estimator,
        p_mix (n,) for MIS (0 where the light was a delta sun), delta (n,))."""
        n = len(u)
        which = _choose(self.nee_probs, u[:, 2])
        w, _ = self.env_sampler.sample(u[:, :2])
        delta = np.zeros(n, bool)
        for k, s in enumerate(self.suns):
            m = which == k + 1
            if m.any():
                w[m] = s.sample(u[m, :2])[0]
                delta[m] = s.delta
        weight = np.zeros((n, 3))
        p_mix = np.zeros(n)
        nd = ~delta
        if nd.any():
            L, p = self.eval_escape(w[nd])
            ok = p > 0
            weight[nd] = np.where(ok[:, None], L / np.where(ok, p, 1.0)[:, None], 0.0)
            p_mix[nd] = p
        for k, s in enumerate(self.suns):
            if s.delta:
                m = which == k + 1
                weight[m] = s.irradiance / self._pdf_probs()[k + 1]
        return w, weight, p_mix, delta


def _texel_derived(env, key, build):
    """A value computed from the world's texels alone, kept with the cached
    texels (``environment._Texels.derived``) so a persistent worker computes
    it once per map, not once per render (a 4k map: 8M texels a pass)."""
    tx = getattr(env, "_texels", None)
    cache = getattr(tx, "derived", None)
    if cache is None:
        return build()
    if key not in cache:
        cache[key] = build()
    return cache[key]


def world_integral(env) -> float:
    """Luminance of int L_env(w) dw over the sphere (texel sum)."""
    if env.image is None:
        return float(env.scale @ LUMA) * 4.0 * np.pi

    def build():
        h, wd = env.image.shape[:2]
        Y = env.texel_luminance()
        sin_t = np.sin(np.pi * (np.arange(h) + 0.5) / h)
        return float((Y * sin_t[:, None]).sum() * (2.0 * np.pi / wd) * (np.pi / h))
    return _texel_derived(env, "integral", build)


def world_region_power(env, area, max_rows=128) -> float:
    """Luminance of int L_env(w) A(w) dw: the world's flux through the plane
    region (an estimate for the split: texel luminance averaged over blocks
    of at most ``max_rows`` rows, A at the block centres)."""
    if env.image is None:
        h, wd = 64, 128
        Y = np.full((h, wd), float(env.scale @ LUMA))
    else:
        def build():
            h, wd = env.image.shape[:2]
            Y = env.texel_luminance()
            f = max(1, h // max_rows)
            if f > 1 and wd >= f:
                h, wd = h // f, wd // f
                Y = Y[:h * f, :wd * f].reshape(h, f, wd, f).mean(axis=(1, 3))
            Y.flags.writeable = False
            return Y
        Y = _texel_derived(env, ("blocks", max_rows), build)
        h, wd = Y.shape
    A = grid_areas(area, h, wd, env.M)
    sin_t = np.sin(np.pi * (np.arange(h) + 0.5) / h)
    return float((Y * A * sin_t[:, None]).sum() * (2.0 * np.pi / wd) * (np.pi / h))


class EmissionSplit:
    """Photon split between the world (index 0) and the suns (1..)."""

    def __init__(self, env, suns, area):
        powers = [world_region_power(env, area)]
        for s in suns:
            powers.append(s.power() * float(np.mean(area(s.cone_directions()))))
        powers = np.array(powers)
        if powers.sum() > 0:
            self.probs = powers / powers.sum()
        else:
            self.probs = np.zeros(len(powers))
            self.probs[0] = 1.0

    def choose(self, u):
        return _choose(self.probs, u)
