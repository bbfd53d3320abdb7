"""Environment orientation, lookup and direction samplers with matching pdfs."""
import numpy as np
import pytest

from engine.core.environment import Environment, dir_to_ut, ut_to_dir
from engine.core.plane import make_region
from engine.core.scene_data import EnvironmentData
from envmaps import sky_with_sun


def rot_z(deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_blender_equirect_orientation():
    d = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [-1.0, 0, 0]])
    u, t = dir_to_ut(d)
    assert np.allclose(u[:2], [0.5, 0.25]) and np.isclose(t[2], 0.0)
    assert np.isclose(u[3] % 1.0, 0.0) and np.allclose(t[[0, 1, 3]], 0.5)
    uu = np.random.default_rng(0).random(100)
    tt = np.random.default_rng(1).random(100)
    back_u, back_t = dir_to_ut(ut_to_dir(uu, tt))
    assert np.allclose(back_u, uu) and np.allclose(back_t, tt)


def test_lookup_picks_the_right_texel():
    img = np.zeros((4, 8, 3), np.float32)
    img[0, 4] = 5.0              # top row, centre column: near the zenith, towards +X
    env = Environment(EnvironmentData(image=img, interpolation="Closest"))
    w = ut_to_dir(np.array([4.5 / 8]), np.array([0.5 / 4]))
    assert np.allclose(env.eval(w), 5.0)
    # A mapping rotation of 90 degrees about Z moves that texel to +Y ...
    env = Environment(EnvironmentData(image=img, interpolation="Closest", mapping=rot_z(-90)))
    assert np.allclose(env.eval(w @ rot_z(-90)), 5.0)


def _chi2_on_sphere(sampler, n=200_000, bins=(12, 24), seed=0):
    """Chi-square of sampled directions against the integral of sampler.pdf per (t, u) bin."""
    rng = np.random.default_rng(seed)
    w, p = sampler.sample(rng.random((n, 3)))
    assert np.isfinite(w).all() and (p > 0).all()
    assert np.allclose(p, sampler.pdf(w), rtol=1e-6)
    u, t = dir_to_ut(w)
    obs, _, _ = np.histogram2d(t, u, bins=bins, range=[[0, 1], [0, 1]])
    # Expected: integrate pdf over each bin with a fine midpoint grid in (u, t).
    f = 8
    gt, gu = bins[0] * f, bins[1] * f
    tt = (np.arange(gt) + 0.5) / gt
    uu = (np.arange(gu) + 0.5) / gu
    U, T = np.meshgrid(uu, tt)
    d = ut_to_dir(U.ravel(), T.ravel())
    jac = 2 * np.pi ** 2 * np.sin(np.pi * T.ravel()) / (gt * gu)
    mass = (sampler.pdf(d) * jac).reshape(bins[0], f, bins[1], f).sum(axis=(1, 3))
    exp = mass * n
    keep = exp > 5
    chi2 = ((obs[keep] - exp[keep]) ** 2 / exp[keep]).sum()
    dof = keep.sum() - 1
    # Normal approximation of the chi-square tail: p ~ 1e-4 at z = 3.7.
    return (chi2 - dof) / np.sqrt(2 * dof), mass.sum()


def _samplers():
    img = sky_with_sun(sun_radiance=500.0, sun_cos=0.99)
    env = Environment(EnvironmentData(image=img, mapping=rot_z(30)))
    region = make_region("HULL", np.array([[-1, -2, 0], [1, 2, 0.5]]))
    return {"UNIFORM": env.sampler("UNIFORM"), "LUMINANCE": env.sampler("LUMINANCE"),
            "PRODUCT": env.sampler("PRODUCT", area=region.area)}


@pytest.mark.parametrize("kind", ["UNIFORM", "LUMINANCE", "PRODUCT"])
def test_direction_sampler_chi_square(kind):
    z, total = _chi2_on_sphere(_samplers()[kind])
    assert abs(total - 1.0) < 1e-3          # the pdf integrates to 1
    assert z < 3.7


def test_pdf_integrates_to_one_by_monte_carlo():
    for kind, s in _samplers().items():
        rng = np.random.default_rng(3)
        u1, u2 = rng.random(400_000), rng.random(400_000)
        z = 1 - 2 * u1
        r = np.sqrt(1 - z * z)
        w = np.stack([r * np.cos(2 * np.pi * u2), r * np.sin(2 * np.pi * u2), z], -1)
        vals = s.pdf(w) * 4 * np.pi
        se = vals.std() / np.sqrt(len(vals))
        assert abs(vals.mean() - 1) < 4 * se + 1e-9, kind


class _Wrong:
    """Reports a pdf 1.5x too large on the upper hemisphere."""

    def __init__(self, inner):
        self.inner = inner

    def sample(self, u):
        return self.inner.sample(u)

    def pdf(self, w):
        return self.inner.pdf(w) * np.where(w[:, 2] > 0, 1.5, 1.0)


def test_chi_square_rejects_a_wrong_pdf():
    s = _samplers()["LUMINANCE"]
    with pytest.raises(AssertionError):
        _chi2_on_sphere(_Wrong(s))          # the weight identity p == pdf(w) breaks
    w = _Wrong(s)
    w.sample = lambda u: (lambda r: (r[0], w.pdf(r[0])))(s.sample(u))
    z, total = _chi2_on_sphere(w)
    assert z > 3.7 or abs(total - 1) > 1e-3


def test_product_weights_are_nearly_constant_on_a_constant_map():
    env = Environment(EnvironmentData(color=np.ones(3)))
    region = make_region("HULL", np.array([[-1, -2, 0], [1, 2, 0.5]]))
    s = env.sampler("PRODUCT", area=region.area)
    rng = np.random.default_rng(5)
    w, p_w = s.sample(rng.random((50_000, 3)))
    y, p_y = region.sample(w, rng.random((50_000, 3)))
    beta = env.eval(w)[:, 0] / (p_w * p_y)
    assert beta.std() / beta.mean() < 0.05
    # ... while LUMINANCE (uniform here) leaves them varying with the projected area.
    w, p_w = env.sampler("LUMINANCE").sample(rng.random((50_000, 3)))
    y, p_y = region.sample(w, rng.random((50_000, 3)))
    beta = env.eval(w)[:, 0] / (p_w * p_y)
    assert beta.std() / beta.mean() > 0.2


def test_bad_texels_are_sanitised():
    img = sky_with_sun()
    img[0, 0] = np.nan
    img[1, 1] = -3
    img[2, 2] = np.inf
    env = Environment(EnvironmentData(image=img))
    assert len(env.warnings) == 2
    rng = np.random.default_rng(0)
    w, p = env.sampler("LUMINANCE").sample(rng.random((1000, 3)))
    assert np.isfinite(env.eval(w)).all() and (env.eval(w) >= 0).all()


def test_black_environment_warns():
    env = Environment(EnvironmentData(color=np.zeros(3)))
    assert any("black" in m for m in env.warnings)
    w, p = env.sampler("LUMINANCE").sample(np.random.default_rng(0).random((10, 3)))
    assert np.isfinite(p).all() and (p > 0).all()
