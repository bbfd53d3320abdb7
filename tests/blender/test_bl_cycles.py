"""Planelight against Cycles (bundled in bpy) on the same Blender scene.

Both render K independent seeds; region means are compared with their
combined standard error, |a - b| < 4 sqrt(se_a^2 + se_b^2) (DESIGN.md sec. 8,
plus the small texture-filtering floor explained in ``bl_scene.REL_FLOOR``).
Each comparison is also run against a deliberately wrong Planelight variant
that must fail the same check (for max_bounces: Planelight one bounce off).  Cycles: CPU, BOX filter width 1, no
denoising, no clamping, no adaptive sampling, bounces matching ours.
"""
import os
import tempfile

import numpy as np
import pytest

import bpy

import bl_scene as S

Z_MAX = 4.0
K = 4


_PNG_DIR = tempfile.mkdtemp(prefix="pl_env_png_")


def _png_env(rgb):
    """The synthetic map as an 8-bit sRGB PNG file, loaded back from disk."""
    path = os.path.join(_PNG_DIR, "env.png")
    if not os.path.exists(path):
        h, w = rgb.shape[:2]
        img = bpy.data.images.new("env_png_src", w, h, alpha=True, float_buffer=False)
        rgba = np.ones((h, w, 4), np.float32)
        rgba[..., :3] = np.clip(rgb[::-1] / rgb.max(), 0, 1)
        img.pixels.foreach_set(rgba.reshape(-1))
        img.filepath_raw, img.file_format = path, "PNG"
        img.save()
    return bpy.data.images.load(path, check_existing=True)


def _bg_scene(rotation=None, vector_type="POINT", interpolation="Linear", flip=False,
              hdri=None, png=False):
    scene = S.fresh(64, 32)
    S.add_camera(scene, (0, 0, 0), (1, 0.3, 0.4), lens=12)      # wide: sees sky and ground
    if png:
        img = _png_env(S.synthetic_env_image()[1])
        assert not img.is_float and img.colorspace_settings.name == "sRGB"
        S.world_image(scene, img, interpolation=interpolation)
        return scene
    if hdri is not None:                      # one of Blender's own studio HDRIs
        path = os.path.join(bpy.utils.system_resource("DATAFILES"), "studiolights", "world",
                            hdri)
        S.world_image(scene, bpy.data.images.load(path, check_existing=True),
                      rotation=rotation, vector_type=vector_type)
        return scene
    img, rgb = S.synthetic_env_image()
    if flip:                                 # the classic bug: rows upside down
        flipped = np.ones((rgb.shape[0], rgb.shape[1], 4), np.float32)
        flipped[..., :3] = rgb                # rows top-first written as if bottom-first
        img.pixels.foreach_set(flipped.reshape(-1))
        img.pack()
    S.world_image(scene, img, rotation=rotation, vector_type=vector_type,
                  interpolation=interpolation)
    return scene


def _renders(scene, engine, samples, k=K, seed0=0):
    fn = S.render_planelight if engine == "planelight" else S.render_cycles
    return [fn(scene, samples=samples, seed=seed0 + i) for i in range(k)]


def _assert_agree(ours, cycles, ny, nx, what):
    z, ma, mb, se = S.agreement(ours, cycles, ny, nx)
    worst = np.unravel_index(np.argmax(z), z.shape)
    assert z.max() < Z_MAX, (f"{what}: region {worst[:2]} channel {worst[2]}: "
                             f"planelight {ma[worst]:.5g} cycles {mb[worst]:.5g} "
                             f"se {se[worst]:.3g} z {z.max():.1f}")
    return z


def _assert_disagree(ours, cycles, ny, nx, what):
    z, *_ = S.agreement(ours, cycles, ny, nx)
    assert z.max() > 3 * Z_MAX, f"{what}: the wrong variant was not detected (z {z.max():.1f})"


# ---------------------------------------------------------------------------
# (a) the background alone: orientation, interpolation, Mapping rotation

BG_CASES = {
    "plain": dict(),
    "closest": dict(interpolation="Closest"),
    "rotation_point": dict(rotation=(0.3, 0.2, 1.0)),
    "rotation_texture": dict(rotation=(0.0, 0.4, -0.7), vector_type="TEXTURE"),
    # 8-bit sRGB file: decoded to linear by the exporter.  Closest only: for
    # 8-bit sRGB textures Cycles interpolates the encoded values and decodes
    # afterwards (we interpolate linear values), which differs by ~2 % on
    # gradients with Linear interpolation.
    "png_srgb_closest": dict(png=True, interpolation="Closest"),
    # the real thing: sunrise.exr, its sun (3.5e4) in view, rotated
    "sunrise": dict(hdri="sunrise.exr", rotation=(0.0, 0.0, 0.3)),
}


@pytest.fixture(scope="module")
def cycles_background(planelight_addon):
    out = {}
    for name, kw in BG_CASES.items():
        out[name] = _renders(_bg_scene(**kw), "cycles", 16)
    return out


@pytest.mark.parametrize("case", list(BG_CASES))
def test_background_matches_cycles(cycles_background, case):
    ours = _renders(_bg_scene(**BG_CASES[case]), "planelight", 16)
    _assert_agree(ours, cycles_background[case], 4, 8, f"background {case}")


def test_background_check_catches_a_flipped_map(cycles_background):
    ours = _renders(_bg_scene(flip=True), "planelight", 16)
    _assert_disagree(ours, cycles_background["plain"], 4, 8, "flipped environment")


def test_background_check_catches_a_wrong_rotation(cycles_background):
    ours = _renders(_bg_scene(rotation=(0.3, 0.2, -1.0)), "planelight", 16)
    _assert_disagree(ours, cycles_background["rotation_point"], 4, 8, "wrong rotation sign")


# ---------------------------------------------------------------------------
# (b) a mirror sphere: reflected environment

def _mirror_scene(color=(0.9, 0.8, 0.7)):
    scene = S.fresh(48, 36)
    S.add_camera(scene, (0, -4, 0.5), (0, 0, 0), lens=35)
    img, _ = S.synthetic_env_image()
    S.world_image(scene, img, rotation=(0, 0, 0.5))
    S.assign(S.add_uv_sphere(scene, "Ball", (0, 0, 0), 1.0, 64, 32),
             S.material("Chrome", "GLOSSY", color, Roughness=0.0))
    return scene


@pytest.fixture(scope="module")
def cycles_mirror(planelight_addon):
    return _renders(_mirror_scene(), "cycles", 16, k=6)


def test_mirror_sphere_matches_cycles(cycles_mirror):
    ours = _renders(_mirror_scene(), "planelight", 16, k=6)
    _assert_agree(ours, cycles_mirror, 3, 4, "mirror sphere")
    _assert_agree(ours, cycles_mirror, 6, 8, "mirror sphere (fine regions)")


def test_mirror_check_catches_a_wrong_reflectance(cycles_mirror):
    ours = _renders(_mirror_scene(color=(0.9 * 1.1, 0.8 * 1.1, 0.7 * 1.1)), "planelight", 16, k=6)
    _assert_disagree(ours, cycles_mirror, 3, 4, "mirror color x1.1")


# ---------------------------------------------------------------------------
# (c) diffuse + mirror + glass on a ground plane

def _small_scene(albedo_scale=1.0):
    a = albedo_scale
    scene = S.fresh(48, 36)
    S.add_camera(scene, (0, -7, 3), (0, 0, 0.6), lens=40)
    img, _ = S.synthetic_env_image()
    S.world_image(scene, img)
    S.assign(S.add_plane(scene, size=4), S.material("Ground", "DIFFUSE", (0.6 * a,) * 3))
    S.assign(S.add_uv_sphere(scene, "Diffuse", (-1.6, 0, 0.7), 0.7),
             S.material("Clay", "DIFFUSE", (0.8 * a, 0.3 * a, 0.2 * a)))
    S.assign(S.add_uv_sphere(scene, "Mirror", (0, 0.8, 0.7), 0.7),
             S.material("Chrome", "GLOSSY", (0.9, 0.9, 0.9), Roughness=0.0))
    S.assign(S.add_uv_sphere(scene, "Glass", (1.6, 0, 0.7), 0.7),
             S.material("Glass", "GLASS", (1, 1, 1), IOR=1.5, Roughness=0.0))
    return scene


@pytest.fixture(scope="module")
def cycles_small(planelight_addon):
    return _renders(_small_scene(), "cycles", 64, k=6)


def test_small_scene_matches_cycles(cycles_small):
    ours = _renders(_small_scene(), "planelight", 64, k=6)
    _assert_agree(ours, cycles_small, 3, 4, "diffuse+mirror+glass")
    _assert_agree(ours, cycles_small, 6, 8, "diffuse+mirror+glass (fine regions)")


def test_small_scene_check_catches_albedo_times_1_2(cycles_small):
    ours = _renders(_small_scene(albedo_scale=1.2), "planelight", 64, k=6)
    _assert_disagree(ours, cycles_small, 3, 4, "albedo x1.2")


# ---------------------------------------------------------------------------
# the plane-sampled light tracer (LIGHT) on the same scene, through Blender

@pytest.mark.parametrize("domain,directions", [("HULL", "PRODUCT"), ("BOXES", "LUMINANCE"),
                                               ("DISK", "UNIFORM")])
def test_small_scene_light_tracer_matches_cycles(cycles_small, domain, directions):
    scene = _small_scene()
    scene.planelight.plane_domain = domain
    scene.planelight.direction_sampling = directions
    ours = [S.render_planelight(scene, samples=64, seed=k, method="LIGHT") for k in range(6)]
    _assert_agree(ours, cycles_small, 3, 4, f"LIGHT {domain}/{directions}")
    _assert_agree(ours, cycles_small, 6, 8, f"LIGHT {domain}/{directions} (fine regions)")


# ---------------------------------------------------------------------------
# (d) max_bounces with Cycles' meaning (0 = direct light only): a room open to
# the sky, where each bounce between the walls adds light

BOUNCES = (0, 1, 3)


def _room_scene():
    scene = S.fresh(32, 24)
    S.add_camera(scene, (-0.5, -0.6, 0.8), (0.6, 0.7, -0.8), lens=20)
    S.world_color(scene, (1.0, 0.9, 0.8))
    room = S.add_open_box(scene, "Room", half=1.0)
    S.assign(room, S.material("Wall", "DIFFUSE", (0.8, 0.8, 0.8)))
    room.data.materials.append(S.material("RedWall", "DIFFUSE", (0.8, 0.3, 0.2)))
    room.data.polygons[2].material_index = 1           # one wall red: colour bleeding
    return scene


def _room_renders(engine, max_bounces, k=K, samples=64):
    scene = _room_scene()
    fn = S.render_planelight if engine == "planelight" else S.render_cycles
    return [fn(scene, samples=samples, seed=i, max_bounces=max_bounces) for i in range(k)]


@pytest.fixture(scope="module")
def cycles_room(planelight_addon):
    return {b: _room_renders("cycles", b) for b in BOUNCES}


@pytest.fixture(scope="module")
def planelight_room(planelight_addon):
    return {b: _room_renders("planelight", b) for b in range(max(BOUNCES) + 2)}


@pytest.mark.parametrize("max_bounces", BOUNCES)
def test_max_bounces_matches_cycles(cycles_room, planelight_room, max_bounces):
    z = _assert_agree(planelight_room[max_bounces], cycles_room[max_bounces], 3, 4,
                      f"open room, max_bounces {max_bounces}")
    print(f"[cycles] room max_bounces {max_bounces}: z max {z.max():.2f}")


@pytest.mark.parametrize("max_bounces,off", [(b, o) for b in BOUNCES for o in (-1, 1)
                                              if b + o >= 0])
def test_max_bounces_check_catches_off_by_one(cycles_room, planelight_room, max_bounces, off):
    """Planelight at max_bounces B + off against Cycles at B must fail the check
    (the smallest error: B = 3 rendered with 4 bounces)."""
    z, *_ = S.agreement(planelight_room[max_bounces + off], cycles_room[max_bounces], 3, 4)
    print(f"[cycles] room Cycles {max_bounces} vs ours {max_bounces + off}: z max {z.max():.1f}")
    assert z.max() > Z_MAX, f"bounce count off by {off} not detected (z {z.max():.1f})"
