"""Sun lamps in the core (issue 12; engine/core/lights.py).

- The cone sampler matches its pdf: a chi-square test over (cos, phi) bins
  around the axis, which reach past the cone (the pdf must vanish there), at
  several angles; a sampler uniform in the angle instead of in cos fails it.
- A diffuse plane lit by a sun has the known radiance rho E cos(theta) / pi
  (Cycles: Strength is irradiance, for any angle), plus rho L_sky under a
  uniform sky: PATH, LIGHT and BIDIR agree with it per region, at angle 0 and 10 deg
  and with the sky.  Wrong variants: strength read as radiance, the light
  split's probability left out of the pdf (LIGHT: photon split; PATH: NEE
  choice; BIDIR: both, in the flux and in the MIS quantities).
- Power for a small error: the whole image's mean (one number per render,
  K renders) against the same known answer; a sun 5 % too dim (its
  irradiance scaled by 0.95 in one render's context) fails it for every
  method, with and without the sky (|z| 8-1900), where the per-region check
  alone has too little power for LIGHT under the sky (z ~ 2 per region).
- A small occluder's soft shadow: LIGHT and BIDIR agree with PATH per region; a
  10-degree sun with its cone ignored (a delta direction) fails against PATH.
"""
import numpy as np
import pytest

import scenes as S
from engine.core.lights import LightSet, Sun, SunData
from engine.core.scene_data import DIFFUSE, EnvironmentData
from stats import region_means, render_seeds, z_scores

SUN_DIR = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
SUN_E = 2.0
SUN_COLOR = np.array([1.0, 0.9, 0.8])
RHO = 0.5
SKY = 0.3
K = 16                 # t with 15 dof: P(|t| > 4) ~ 1e-3 per region
SPP = 8


# -- the cone sampler -------------------------------------------------------------

class SunUniformInAngle(Sun):
    """Wrong: theta uniform in [0, a] (not uniform in solid angle)."""

    def sample(self, u):
        v = u.copy()
        th = u[:, 0] * self.half_angle
        v[:, 0] = (1.0 - np.cos(th)) / (1.0 - self.cos_a)
        return Sun.sample(self, v)


def _cone_chi2(sun, n=60000, nc=12, nphi=8, seed=0):
    """Chi-square z of sun.sample's histogram against sun.pdf over (cos, phi)
    bins that reach 20 % past the cone's cos range (pdf 0 there); the normal
    approximation of the tail, (chi2 - dof) / sqrt(2 dof), as in
    test_environment.py."""
    u = np.random.default_rng(seed).random((n, 2))
    w, p = sun.sample(u)
    assert np.allclose(p, sun.pdf(w))
    c = w @ sun.direction
    phi = np.mod(np.arctan2(w @ sun.b, w @ sun.t), 2 * np.pi)
    lo = max(-1.0, 1.0 - 1.2 * (1.0 - sun.cos_a))
    ce = np.linspace(lo, 1.0, nc + 1)
    pe = np.linspace(0, 2 * np.pi, nphi + 1)
    H, _, _ = np.histogram2d(c, phi, bins=[ce, pe])
    # expected: the pdf at each bin's sub-grid points times the bin's solid angle
    sub = 16
    cc = ce[:-1, None] + (np.arange(sub) + 0.5)[None] / sub * np.diff(ce)[:, None]   # (nc, sub)
    axis_c = cc.reshape(-1)
    s = np.sqrt(np.maximum(0, 1 - axis_c ** 2))
    ww = axis_c[:, None] * sun.direction + s[:, None] * sun.t     # phi = 0: the pdf is symmetric
    pdf_c = sun.pdf(ww).reshape(nc, sub).mean(axis=1)
    expected = np.outer(pdf_c * np.diff(ce), np.diff(pe)) * n
    assert abs(expected.sum() / n - 1.0) < 1e-2            # the pdf integrates to 1
    m = expected > 5
    assert H[~m].sum() <= 5 + 5 * np.sqrt(max(expected[~m].sum(), 1))   # nothing where p = 0
    chi2 = (((H - expected) ** 2)[m] / expected[m]).sum()
    dof = int(m.sum()) - 1
    return (chi2 - dof) / np.sqrt(2 * dof)


ANGLES = (1.0, 10.0, 90.0, 170.0)


@pytest.mark.parametrize("angle", ANGLES)
def test_cone_sampler_matches_its_pdf(angle):
    sun = Sun(SunData(SUN_DIR, np.ones(3), 1.0, np.radians(angle)))
    z = _cone_chi2(sun)
    print(f"[sun] cone {angle} deg: chi-square z {z:.2f}")
    assert z < 4.0


@pytest.mark.parametrize("angle", (10.0, 90.0))
def test_cone_check_catches_uniform_angle(angle):
    z = _cone_chi2(SunUniformInAngle(SunData(SUN_DIR, np.ones(3), 1.0, np.radians(angle))))
    print(f"[sun] wrong cone sampler {angle} deg: chi-square z {z:.1f}")
    assert z > 4.0


def test_radiance_gives_the_irradiance_and_delta_suns():
    for angle in (1.0, 10.0, 170.0):
        s = Sun(SunData(SUN_DIR, SUN_COLOR, SUN_E, np.radians(angle)))
        # E_perp = int_cone L cos = L pi sin^2(a): the Strength, whatever the angle
        assert np.allclose(s.radiance * np.pi * np.sin(s.half_angle) ** 2, SUN_E * SUN_COLOR)
    d = Sun(SunData(SUN_DIR, SUN_COLOR, SUN_E, 0.0))
    assert d.delta and d.pdf(SUN_DIR[None]).item() == 0 and not d.eval(SUN_DIR[None]).any()
    bad = Sun(SunData(np.zeros(3), np.ones(3), float("nan"), 0.1))
    assert len(bad.warnings) == 2 and bad.power() == 0


# -- a sunlit plane -----------------------------------------------------------------

def _plane_scene(angle_deg, sky=0.0, occluder=False):
    # a ground just larger than the view: photons are not wasted off screen
    V, F, N = S.quad((-0.27, -0.18, 0.0), size=1.0)
    parts = [(V, F, N, 0)]
    if occluder:
        Vo, Fo, No = S.quad((0.0, 0.0, 0.9), 0.2)
        parts.append((Vo, Fo, No, 1))
    # looking down at the occluder's shadow, centred at -0.9 (x, y) / z of the sun
    cam = S.look_at((-0.27, -0.28, 3), (-0.27, -0.18, 0), fov_deg=14, width=24, height=18)
    sc = S.assemble(parts, cam, EnvironmentData(color=np.full(3, sky)),
                    S.materials((DIFFUSE, (RHO,) * 3), (DIFFUSE, (0.3, 0.5, 0.2))))
    sc.suns = [SunData(direction=SUN_DIR, color=SUN_COLOR, strength=SUN_E,
                       angle=np.radians(angle_deg))]
    return sc


def _known(sky):
    return float(np.mean(RHO * (SUN_E * SUN_COLOR * SUN_DIR[2] / np.pi + sky)))


def _strength_as_radiance(ctx, tracer):
    for s in ctx.suns:
        s.radiance = s.irradiance.copy()


def _split_left_out(ctx, tracer):
    if tracer is not None:
        tracer.split_in_pdf = False
    ctx.lights.select_in_pdf = False


def _sun_dimmed(ctx, tracer):
    """Wrong by 5 %: every sun's irradiance (and radiance) scaled by 0.95."""
    for s in ctx.suns:
        s.irradiance = s.irradiance * 0.95
        s.radiance = s.radiance * 0.95


def _cone_ignored(ctx, tracer):
    for s in ctx.suns:
        s.delta = True


# VCM merges photons within a radius: a small one (a fifth of a pixel's
# footprint on the plane) keeps the merge's blur far below the noise.
VCM_SMALL = {"vcm_radius": 0.006}


def _renders(scene, method, prepare=None, seed=1):
    kw = VCM_SMALL if method == "VCM" else {}
    if method == "BIDIR":         # the bidirectional estimator's sun code (c = 1; the
        kw = {"bidir_light_fraction": 1.0}   # automatic c is test_bidir_fraction's)
    return render_seeds(scene, K=K, method=method, samples=SPP, seed=seed, prepare=prepare, **kw)


def _regions(scene, method, prepare=None, seed=1, grid=(3, 4)):
    return region_means(_renders(scene, method, prepare, seed), grid)


def _known_z(r, sky):
    """z of the (K, R) region means against the known answer, per region;
    the floor: float32 geometry (a delta sun with no sky has no noise at all)."""
    return (r.mean(axis=0) - _known(sky)) / np.sqrt(
        r.var(axis=0, ddof=1) / len(r) + (1e-5 * _known(sky)) ** 2)


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR", "VCM"])
@pytest.mark.parametrize("angle,sky", [(0.0, 0.0), (10.0, 0.0), (10.0, SKY), (0.0, SKY)])
def test_sunlit_plane_known_answer(method, angle, sky):
    imgs = _renders(_plane_scene(angle, sky), method)
    z = np.abs(_known_z(region_means(imgs), sky))
    z_all = float(_known_z(region_means(imgs, (1, 1)), sky)[0])
    print(f"[sun] plane {method} angle {angle} sky {sky}: z max {z.max():.2f}, "
          f"whole image {z_all:.2f}")
    assert z.max() < 4.0, z
    assert abs(z_all) < 4.0, z_all


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR", "VCM"])
@pytest.mark.parametrize("angle,sky", [(10.0, 0.0), (0.0, SKY)])
def test_sunlit_plane_check_catches_a_sun_5_percent_dim(method, angle, sky):
    imgs = _renders(_plane_scene(angle, sky), method, prepare=_sun_dimmed)
    z_all = float(_known_z(region_means(imgs, (1, 1)), sky)[0])
    print(f"[sun] wrong: sun 5 % dim, {method} angle {angle} sky {sky}: whole image z {z_all:.1f}")
    assert z_all < -4.0, z_all


@pytest.mark.parametrize("method,angle,sky,wrong", [
    ("PATH", 10.0, 0.0, _strength_as_radiance), ("LIGHT", 10.0, 0.0, _strength_as_radiance),
    ("PATH", 10.0, SKY, _split_left_out), ("LIGHT", 10.0, SKY, _split_left_out),
    ("LIGHT", 0.0, SKY, _split_left_out), ("BIDIR", 10.0, 0.0, _strength_as_radiance),
    ("BIDIR", 0.0, SKY, _split_left_out), ("VCM", 10.0, 0.0, _strength_as_radiance),
    ("VCM", 0.0, SKY, _split_left_out)])
def test_sunlit_plane_check_catches_wrong_variant(method, angle, sky, wrong):
    r = _regions(_plane_scene(angle, sky), method, prepare=wrong)
    z = z_scores(r, _known(sky))
    print(f"[sun] wrong {wrong.__name__} {method} angle {angle} sky {sky}: z min {z.min():.1f}")
    assert z.min() > 4.0, z


@pytest.fixture(scope="module")
def penumbra_path():
    return _regions(_plane_scene(10.0, SKY, occluder=True), "PATH", seed=5, grid=(6, 8))


@pytest.mark.parametrize("method", ["LIGHT", "BIDIR", "VCM"])
def test_soft_shadow_agrees_with_path(penumbra_path, method):
    r = _regions(_plane_scene(10.0, SKY, occluder=True), method, seed=6, grid=(6, 8))
    z = z_scores(r, penumbra_path)
    print(f"[sun] soft shadow {method} vs PATH: z max {z.max():.2f}")
    assert z.max() < 4.0, z


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR", "VCM"])
def test_soft_shadow_check_catches_the_cone_ignored(penumbra_path, method):
    r = _regions(_plane_scene(10.0, SKY, occluder=True), method, prepare=_cone_ignored, seed=6,
                 grid=(6, 8))
    z = z_scores(r, penumbra_path)
    print(f"[sun] wrong cone ignored {method}: z max {z.max():.1f}")
    assert z.max() > 4.0, z


def test_nee_choice_probabilities():
    """Every light that is not black can be chosen; the probabilities sum to 1."""
    from engine.core.environment import Environment
    env = Environment(EnvironmentData(color=np.full(3, SKY)))
    suns = [Sun(SunData(SUN_DIR, SUN_COLOR, SUN_E, 0.0)), Sun(SunData(SUN_DIR, SUN_COLOR, 0.0, 0.1))]
    ls = LightSet(env, env.sampler("LUMINANCE"), suns)
    assert ls.nee_probs.sum() == pytest.approx(1.0)
    assert ls.nee_probs[0] > 0 and ls.nee_probs[1] > 0 and ls.nee_probs[2] == 0


class _NeeMixture:
    """LightSet's NEE over the non-delta lights as a direction sampler:
    sample(u) -> (w, p_mix), pdf(w) = p_mix (for _chi2_on_sphere)."""

    def __init__(self, ls):
        self.ls = ls

    def sample(self, u):
        w, _, p, delta = self.ls.sample_nee(u)
        assert not delta.any()
        return w, p

    def pdf(self, w):
        return self.ls.eval_escape(w)[1]


def _mixture(select_in_pdf=True):
    from engine.core.environment import Environment
    from envmaps import sky_with_sun
    env = Environment(EnvironmentData(image=sky_with_sun(sun_radiance=20.0, sun_cos=0.9)))
    sun = Sun(SunData(np.array([-0.5, 0.2, 0.6]), SUN_COLOR, 4.0, np.radians(60.0)))
    ls = LightSet(env, env.sampler("LUMINANCE"), [sun])
    ls.select_in_pdf = select_in_pdf
    return _NeeMixture(ls)


def test_nee_mixture_matches_its_pdf():
    """World (a sky with a bright disc) + a 60-degree sun: the NEE directions
    match p_mix = P_world p_world + P_sun p_sun (chi-square on the sphere)."""
    from test_environment import _chi2_on_sphere
    z, total = _chi2_on_sphere(_mixture(), n=100_000)
    print(f"[sun] NEE mixture: chi-square z {z:.2f}, pdf mass {total:.4f}")
    assert z < 4.0 and abs(total - 1.0) < 5e-3


def test_nee_mixture_check_catches_the_choice_left_out():
    from test_environment import _chi2_on_sphere
    z, total = _chi2_on_sphere(_mixture(select_in_pdf=False), n=100_000)
    print(f"[sun] NEE mixture without the choice probability: chi-square z {z:.1f}, "
          f"mass {total:.3f}")
    assert z > 4.0 and abs(total - 1.0) > 0.5
