"""Multi-bounce known answer: the inside of a diffuse spherical cavity with a
round opening, under uniform sky radiance 1 (DESIGN.md sec. 8).

For a sphere, the form factor from any point of its inner surface to any part
of it is that part's area over the sphere's area.  So with an opening (a
removed cap of half-angle a, area fraction f = (1 - cos a) / 2) every point
of the wall receives irradiance pi f from the sky and pi (1 - f) L from the
wall; the wall's radiance L is uniform and L = rho (f + (1 - f) L).  Counting
bounces, with q = rho (1 - f) the light that arrives after k wall-to-wall
bounces is rho f q^k, so a path length limit of B bounces (Cycles' meaning:
B = 0 is direct light only) gives

    L_B = rho f (1 - q^(B + 1)) / (1 - q),      L_inf = rho f / (1 - rho (1 - f)).

With rho = 0.8 and a = 60 degrees (f = 1/4): L_0 = 0.2, L_1 = 0.32,
L_3 = 0.4352, L_8 = 0.49496, L_inf = 0.5: most of the light is interreflected.
The mesh is a 96 x 48 UV sphere with flat normals, the cap removed along a
ring; its deviation from the sphere was measured at -0.2 % +- 0.2 % (B = 3)
and -0.1 % +- 0.2 % (B = 8; PATH, 16 seeds x 64 spp), far below the 4-sigma
tolerance here.  The light tracer agrees too (z 0.03 on the image mean, 16
seeds x 64 spp, B = 8) but is too noisy here for a test of affordable
length that must also reject the 3 % albedo error (z 2.8 at that size).
"""
import numpy as np
import pytest

import scenes
from engine.core.scene_data import DIFFUSE, EnvironmentData
from stats import region_means, render_seeds, z_scores

RHO = 0.8
N_U, N_V, HOLE_RINGS = 96, 48, 16          # the cap: the top 16 of 48 rings (60 degrees)
F_HOLE = (1 - np.cos(np.pi * HOLE_RINGS / N_V)) / 2
Z_MAX = 4.0


def cavity_value(rho, max_bounces, f=F_HOLE):
    q = rho * (1 - f)
    return rho * f * (1 - q ** (max_bounces + 1)) / (1 - q)


def cavity_scene(rho=RHO, width=16, height=12):
    """The cavity around the origin; the camera at its centre looks at the
    bottom of the wall (away from the opening, so only wall is in view)."""
    V, F, _ = scenes.uv_sphere(radius=1.0, n_u=N_U, n_v=N_V)
    F = F[V[F].mean(axis=1)[:, 2] < np.cos(np.pi * HOLE_RINGS / N_V)]
    p = V[F].astype(np.float64)
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    N = np.repeat(ng[:, None], 3, axis=1).astype(np.float32)
    cam = scenes.look_at((0, 0, 0), (0, 0, -1), up=(0, 1, 0), fov_deg=40,
                         width=width, height=height)
    mats = scenes.materials((DIFFUSE, (rho,) * 3))
    return scenes.assemble([(V, F, N, 0)], cam, EnvironmentData(color=np.ones(3)), mats)


def _path_regions(max_bounces, rho=RHO, samples=16, K=16):
    imgs = render_seeds(cavity_scene(rho), K=K, method="PATH", samples=samples,
                        max_bounces=max_bounces, seed=11)
    return region_means(imgs, grid=(3, 4))


def test_cavity_value_formula():
    # the series against the closed form, and f of a 60-degree cap
    assert F_HOLE == pytest.approx(0.25)
    assert cavity_value(RHO, 0) == pytest.approx(RHO * F_HOLE)
    assert cavity_value(RHO, 400) == pytest.approx(RHO * F_HOLE / (1 - RHO * (1 - F_HOLE)))
    q = RHO * (1 - F_HOLE)
    assert cavity_value(RHO, 3) == pytest.approx(sum(RHO * F_HOLE * q ** k for k in range(4)))


@pytest.mark.parametrize("max_bounces", [0, 1, 3, 8])
def test_cavity_path_tracer_matches_the_truncated_series(max_bounces):
    regions = _path_regions(max_bounces)
    z = z_scores(regions, cavity_value(RHO, max_bounces))
    print(f"[cavity] z max {z.max():.2f}")
    assert z.max() < Z_MAX, (z.max(), regions.mean(), cavity_value(RHO, max_bounces))


@pytest.mark.parametrize("max_bounces,off", [(1, -1), (1, 1), (3, 1)])
def test_cavity_check_rejects_max_bounces_off_by_one(max_bounces, off):
    """A renderer that counts bounces one off (B - 1 or B + 1 bounces for B);
    the smallest error is B = 3 rendered with 4 bounces: +6 %."""
    regions = _path_regions(max_bounces + off)
    z = z_scores(regions, cavity_value(RHO, max_bounces))
    print(f"[cavity] wrong variant z max {z.max():.1f} min {z.min():.1f}")
    assert z.max() > Z_MAX, (z.max(), regions.mean(), cavity_value(RHO, max_bounces))


def test_cavity_check_rejects_albedo_3_percent_high():
    """rho x 1.03 raises L_8 by about 7 % (dlnL/dln rho = 2.5 here)."""
    regions = _path_regions(8, rho=RHO * 1.03)
    z = z_scores(regions, cavity_value(RHO, 8))
    print(f"[cavity] wrong variant z max {z.max():.1f} min {z.min():.1f}")
    assert z.max() > Z_MAX, (z.max(), regions.mean(), cavity_value(RHO, 8))
