"""Rough metal (Glossy BSDF, single-scattering GGX) against Cycles (bpy).

A GGX sphere on a diffuse ground under the synthetic map: PATH, LIGHT and
BIDIR region means agree with Cycles within 4 combined standard errors
(``bl_scene.agreement``); the same check rejects alpha = roughness (the
square of Blender's convention left out).  Cycles: distribution 'GGX'.
"""
import numpy as np
import pytest

import bl_scene as S

Z_MAX = 4.0
K = 4
SPP = 32
ROUGH = 0.35


def _scene(roughness=ROUGH, distribution="GGX", principled=False):
    scene = S.fresh(32, 24)
    S.add_camera(scene, (0, -4, 1.2), (0, 0, 0.5), lens=40)
    img, _ = S.synthetic_env_image()
    S.world_image(scene, img, rotation=(0, 0, 0.5))
    S.assign(S.add_plane(scene, size=4), S.material("Ground", "DIFFUSE", (0.6, 0.6, 0.6)))
    if principled:
        metal = S.material("Metal", "PRINCIPLED", (0.9, 0.6, 0.3), Metallic=1.0,
                           Roughness=roughness, distribution=distribution)
    else:
        metal = S.material("Metal", "GLOSSY", (0.9, 0.6, 0.3), Roughness=roughness,
                           distribution=distribution)
    S.assign(S.add_uv_sphere(scene, "Ball", (0, 0, 0.7), 0.7, 48, 24), metal)
    return scene


def _ours(scene, method, k=K):
    out = []
    for i in range(k):
        out.append(S.render_planelight(scene, samples=SPP, seed=100 + i, method=method))
        S.assert_clean_render(out[-1])
    return out


@pytest.fixture(scope="module")
def cycles_ggx(planelight_addon):
    return [S.render_cycles(_scene(), samples=SPP, seed=i) for i in range(K)]


@pytest.mark.parametrize("method", ["PATH", "LIGHT", "BIDIR"])
def test_rough_metal_matches_cycles_ggx(cycles_ggx, method):
    z, ma, mb, se = S.agreement(_ours(_scene(), method), cycles_ggx, 3, 4)
    assert z.max() < Z_MAX, (method, z.max(), ma, mb)


def test_rough_metal_check_catches_alpha_equal_roughness(cycles_ggx):
    # alpha = 0.35 instead of 0.35^2: the exporter sees roughness sqrt(0.35).
    z, *_ = S.agreement(_ours(_scene(roughness=np.sqrt(ROUGH)), "PATH"), cycles_ggx, 3, 4)
    assert z.max() > 3 * Z_MAX, z.max()
