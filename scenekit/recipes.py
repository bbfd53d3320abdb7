"""Whole scenes, each a function that fills a scene (objects, materials, camera,
world); the caller makes the empty file and the render settings
(``primitives.new_scene``, or ``clear_file`` + ``set_resolution``).

- ``BENCH``: the eleven scenes of the bench suite (``bench/scenes.py`` says
  what each is meant to break).  The committed references in
  ``bench/references/`` were rendered from exactly these scenes: a change of
  geometry, material, camera or map here makes them stale;
- ``demo``: the default scene of ``make demo``;
- ``blender_check``: the scene of ``make test-blender``.
"""
from __future__ import annotations

import math
import os

import bpy

from . import maps
from . import primitives as P


# ---------------------------------------------------------------------------
# the bench suite

def _ground_and_red_ball(scene):
    P.plane(scene, "Ground", 6.0, P.material("ground", "DIFFUSE", (0.5, 0.5, 0.5)))
    _ball(scene, "Sphere", (-0.7, 0.3, 0.6), 0.6, P.material("red", "DIFFUSE", (0.8, 0.25, 0.2)))


def _diffuse_objects(scene, world_map, strength=1.0):
    """The shared 'diffuse objects' scene under ``world_map``: ground, a
    sphere and a cube, seen from the usual view."""
    P.world_image(scene, world_map, strength=strength)
    _ground_and_red_ball(scene)
    P.box(scene, "Cube", (0.8, -0.1, 0.45), 0.45, P.material("green", "DIFFUSE", (0.3, 0.7, 0.3)))
    _usual_view(scene)


def _usual_view(scene):
    P.camera(scene, (0.5, -5.5, 2.4), (0, 0, 0.4))


def _ball(scene, name, center, radius, mat):
    """The bench's sphere: 48 segments, 24 rings, smooth."""
    return P.uv_sphere(scene, name, center, radius, segments=48, rings=24, material=mat)


def _glass(name, ior=1.5):
    return P.material(name, "GLASS", (1.0, 1.0, 1.0), Roughness=0.0, IOR=ior)


def bench_furnace(scene):
    P.world_color(scene, (1.0, 1.0, 1.0), 1.0)
    _ball(scene, "Sphere", (0, 0, 0), 1.0, P.material("albedo08", "DIFFUSE", (0.8, 0.8, 0.8)))
    P.camera(scene, (0, -4.5, 0.0), (0, 0, 0), lens=50)


def bench_sky_sun(scene):
    _diffuse_objects(scene, maps.bench_map_path("sky_sun"))


# The sky_sun map's sun as a Sun lamp: same direction, radius 1.5 deg (angle
# 3 deg), and the irradiance of its disc, 1e3 (1, 0.92, 0.8) pi sin^2(1.5 deg).
SKY_SUN_DIR = (0.5, -0.4, 0.75)
SKY_SUN_ANGLE_DEG = 3.0
SKY_SUN_STRENGTH = 1e3 * math.pi * math.sin(math.radians(1.5)) ** 2


def bench_sky_sun_lamp(scene):
    """sky_sun with its sun as a real Sun lamp (the HDRI keeps the sky only)."""
    _diffuse_objects(scene, maps.bench_map_path("sky"))
    P.sun(scene, SKY_SUN_DIR, SKY_SUN_STRENGTH, (1.0, 0.92, 0.8), SKY_SUN_ANGLE_DEG)


def bench_caustic(scene):
    P.world_image(scene, maps.bench_map_path("caustic"))
    # a 3 x 3 m plate; the ball lens (IOR 1.5, focal length 1.5 R from its
    # centre) floats so that the sun's image falls on the plate: a small,
    # very bright caustic that a camera path only finds by chance
    P.plane(scene, "Ground", 1.5, P.material("ground", "DIFFUSE", (0.7, 0.7, 0.7)))
    _ball(scene, "Glass", (0, 0, 0.8), 0.5, _glass("glass", 1.5))
    P.camera(scene, (0.0, -3.6, 2.6), (0, 0.1, 0.25))


# bench_caustic's caustic lies around (-0.22, -0.31, 0): the ball lens's
# centre moved along the sun direction (0.25, 0.35, 0.9) down to the plate.
CAUSTIC_CENTRE = (-0.222, -0.311, 0.0)
VIEWER_RADIUS = 0.3
VIEWER_DISTANCE = 2.0 * VIEWER_RADIUS     # from the caustic, towards the camera


def bench_caustic_glass(scene):
    """bench_caustic's plate, ball lens and sun, plus a second glass ball
    (radius 0.3) on the line from the caustic to the camera, 0.6 from the
    caustic: a ball lens of focal length 1.5 R (IOR 1.5) at 2 R from the
    caustic images it about 3x magnified and inverted, so the view through
    the viewer ball is mostly the caustic (camera, glass, plate, glass, sun:
    S D S paths, issue 13).  The viewer ball is below the light from the
    lens and in front of the caustic, so it shades neither."""
    bench_caustic(scene)
    cam = (0.0, -3.6, 2.6)                                     # bench_caustic's camera
    v = [c - p for c, p in zip(cam, CAUSTIC_CENTRE)]
    n = math.sqrt(sum(x * x for x in v))
    centre = tuple(p + VIEWER_DISTANCE * x / n for p, x in zip(CAUSTIC_CENTRE, v))
    _ball(scene, "Viewer", centre, VIEWER_RADIUS, _glass("viewer", 1.5))


def bench_mirror(scene):
    P.world_image(scene, maps.bench_map_path("soft"))
    P.plane(scene, "Ground", 6.0, P.material("ground", "DIFFUSE", (0.5, 0.5, 0.5)))
    # a vertical mirror behind the objects, facing the camera (-Y)
    m = P.material("mirror", "MIRROR", (0.9, 0.9, 0.9))
    P.mesh(scene, "Mirror", [(-1.8, 1.2, 0.02), (1.8, 1.2, 0.02), (1.8, 1.2, 2.0),
                             (-1.8, 1.2, 2.0)], [(0, 3, 2, 1)], m)
    _ball(scene, "Sphere", (-0.5, 0.0, 0.5), 0.5, P.material("red", "DIFFUSE", (0.8, 0.25, 0.2)))
    P.box(scene, "Cube", (0.7, -0.4, 0.35), 0.35, P.material("green", "DIFFUSE", (0.3, 0.7, 0.3)))
    P.camera(scene, (0.8, -4.5, 1.4), (0, 0.8, 0.7))


def bench_sparse(scene):
    P.world_image(scene, maps.bench_map_path("sky_sun"))
    g = P.material("tile", "DIFFUSE", (0.6, 0.6, 0.6))
    for k, x in enumerate((-5.0, 5.0)):
        P.plane(scene, f"Tile{k}", 0.7, g, z=0.0, center=(x, 0.0))
        _ball(scene, f"Ball{k}", (x, 0.0, 0.35), 0.35,
              P.material(f"ball{k}", "DIFFUSE", ((0.8, 0.3, 0.2), (0.2, 0.4, 0.8))[k]))
    P.camera(scene, (0.0, -11.0, 3.0), (0, 0, 0.3), lens=35)


def bench_flat(scene):
    P.world_image(scene, maps.bench_map_path("sky_sun"))
    P.plane(scene, "Quad", 1.5, P.material("quad", "DIFFUSE", (0.7, 0.6, 0.5)))
    P.camera(scene, (0.6, -4.0, 2.5), (0, 0, 0), lens=35)


def bench_hdr(scene):
    _diffuse_objects(scene, maps.bench_map_path("hdr"), strength=0.1)   # sky ~0.05-0.1, sun ~1e4


def bench_interior(scene):
    P.world_image(scene, maps.bench_map_path("window"), strength=4.0)
    wall = P.material("wall", "DIFFUSE", (0.7, 0.7, 0.7))
    hx, hy, hz = 2.0, 2.0, 1.25          # room 4 x 4 x 2.5, centred at z = hz
    # floor, ceiling and three walls (normals point inwards)
    P.mesh(scene, "Floor", [(-hx, -hy, 0), (hx, -hy, 0), (hx, hy, 0), (-hx, hy, 0)],
           [(0, 1, 2, 3)], P.material("floor", "DIFFUSE", (0.6, 0.5, 0.4)))
    P.mesh(scene, "Ceiling", [(-hx, -hy, 2 * hz), (-hx, hy, 2 * hz), (hx, hy, 2 * hz),
                              (hx, -hy, 2 * hz)], [(0, 1, 2, 3)], wall)
    P.mesh(scene, "WallPosY", [(-hx, hy, 0), (hx, hy, 0), (hx, hy, 2 * hz), (-hx, hy, 2 * hz)],
           [(0, 1, 2, 3)], wall)
    P.mesh(scene, "WallPosX", [(hx, -hy, 0), (hx, -hy, 2 * hz), (hx, hy, 2 * hz), (hx, hy, 0)],
           [(0, 1, 2, 3)], wall)
    P.mesh(scene, "WallNegX", [(-hx, -hy, 0), (-hx, hy, 0), (-hx, hy, 2 * hz),
                               (-hx, -hy, 2 * hz)], [(0, 1, 2, 3)], wall)
    # the -Y wall with a 1.6 x 1.2 m window (x in [-0.8, 0.8], z in [0.8, 2.0]), faces the sun
    xs, zs = (-hx, -0.8, 0.8, hx), (0.0, 0.8, 2.0, 2 * hz)
    verts = [(x, -hy, z) for z in zs for x in xs]
    faces = []
    for i in range(3):
        for j in range(3):
            if i == 1 and j == 1:
                continue                                   # the window
            a = i * 4 + j
            faces.append((a, a + 4, a + 5, a + 1))
    P.mesh(scene, "WallNegY", verts, faces, wall)
    P.box(scene, "Block", (0.3, 0.6, 0.4), (0.4, 0.4, 0.4),
          P.material("block", "DIFFUSE", (0.3, 0.5, 0.8)))
    P.camera(scene, (-1.6, -1.7, 1.6), (0.3, 0.6, 0.3), lens=20)


def bench_sunrise(scene):
    _diffuse_objects(scene, P.shipped_world_map("sunrise.exr"))


def bench_courtyard(scene):
    P.world_image(scene, P.shipped_world_map("courtyard.exr"))
    _ground_and_red_ball(scene)
    _ball(scene, "Chrome", (0.8, 0.0, 0.5), 0.5, P.material("chrome", "MIRROR", (0.9, 0.9, 0.9)))
    _usual_view(scene)


def _tiles(name="Tiles"):
    """The code-made tile image (8-bit sRGB, packed)."""
    return P.byte_image(name, maps.tile_texture())


TEXTURED_SUN_DIR = (0.6, 0.25, 0.76)       # high on the right: shadows fall to the left
TEXTURED_SUN_STRENGTH = 2.0                # W/m^2
TEXTURED_SUN_ANGLE_DEG = 2.0


def bench_textured(scene):
    """sunrise.exr and a Sun lamp (2 W/m^2, 2 deg, high on the
    right) over a tiled (image-textured) ground, a rough GGX metal sphere and
    an image-textured Principled cube: the three inputs of real scenes at once."""
    P.world_image(scene, P.shipped_world_map("sunrise.exr"))
    P.sun(scene, TEXTURED_SUN_DIR, TEXTURED_SUN_STRENGTH, (1.0, 0.95, 0.88),
          TEXTURED_SUN_ANGLE_DEG)
    ground = P.plane(scene, "Ground", 6.0)
    P.add_uvs(ground, "PLANAR")
    P.assign(ground, P.textured_material("tiles", _tiles(), "DIFFUSE", "Linear", "REPEAT",
                                         mapping={"vector_type": "POINT",
                                                  "Scale": (6.0, 6.0, 1.0)}))
    _ball(scene, "Metal", (-0.7, 0.3, 0.6), 0.6,
          P.material("rough_gold", "GLOSSY", (0.9, 0.65, 0.3), distribution="GGX",
                     Roughness=0.3))
    cube = P.box(scene, "Cube", (0.8, -0.1, 0.45), 0.45)
    P.add_uvs(cube, "PLANAR")
    P.assign(cube, P.textured_material("tiled_cube", _tiles("Tiles2"), "PRINCIPLED", "Closest",
                                       "REPEAT"))
    _usual_view(scene)


BENCH = {"furnace": bench_furnace, "sky_sun": bench_sky_sun, "caustic": bench_caustic,
         "mirror": bench_mirror, "sparse": bench_sparse, "flat": bench_flat, "hdr": bench_hdr,
         "interior": bench_interior, "sunrise": bench_sunrise, "courtyard": bench_courtyard,
         "caustic_glass": bench_caustic_glass, "textured": bench_textured,
         "sky_sun_lamp": bench_sky_sun_lamp}


# ---------------------------------------------------------------------------
# the demo

DEMO_MAP = "sunrise.exr"
DEMO_SUN_DIR = (-0.5, 0.6, 0.8)
DEMO_SUN_STRENGTH = 2.0


def demo(scene):
    """The default Planelight scene: a few diffuse objects, a mirror sphere, a
    glass sphere, a rough (GGX) copper sphere and an image-textured cube (its
    tile image made by code) on a ground plane, lit by a Sun lamp (2 W/m^2,
    3 deg, high in the back left) and by ``sunrise.exr``, one of the
    CC0 Poly Haven HDRIs that Blender ships.  Its sun (about 3.5e4) stands
    low in the east-south-east (azimuth -36 deg, elevation 8 deg in Blender's
    world frame), so the camera looks along +Y with the sun in front-right:
    long shadows to the back left, and the glass sphere's caustic lies on the
    ground inside its shadow.  The view transform is left as the factory
    file has it (AgX), for the PNG."""
    P.plane(scene, "Ground", 15.0, P.material("Ground", "DIFFUSE", (0.55, 0.55, 0.5)))
    P.box(scene, "Cube", (-2.4, 0.9, 0.6), 0.6, rotation_z=0.5,
          material=P.material("Terracotta", "PRINCIPLED", (0.7, 0.25, 0.12)))
    P.uv_sphere(scene, "Ball", (-1.0, -1.1, 0.55), 0.55, segments=48, rings=24,
                material=P.material("Blue", "DIFFUSE", (0.1, 0.25, 0.7)))
    P.cylinder(scene, "Pillar", (2.9, 1.8, 0.9), 0.45, 1.8,
               material=P.material("Yellow", "DIFFUSE", (0.8, 0.65, 0.15)))
    P.ico_sphere(scene, "Ico", (-3.4, -0.9, 0.4), 0.45,
                 material=P.material("White", "DIFFUSE", (0.8, 0.8, 0.8)))
    P.uv_sphere(scene, "Copper", (3.3, -0.6, 0.6), 0.6, segments=48, rings=24,
                material=P.material("RoughCopper", "GLOSSY", (0.95, 0.6, 0.45),
                                    distribution="GGX", Roughness=0.3))
    tiles = P.box(scene, "TiledCube", (-0.2, -2.4, 0.4), 0.4, rotation_z=-0.4)
    P.add_uvs(tiles, "PLANAR")
    P.assign(tiles, P.textured_material("Tiled", _tiles(), "DIFFUSE", "Linear", "REPEAT"))
    P.uv_sphere(scene, "Mirror", (0.4, 1.4, 1.0), 1.0, segments=48, rings=24,
                material=P.material("Chrome", "MIRROR", (0.9, 0.9, 0.9)))
    P.uv_sphere(scene, "Glass", (1.6, -0.9, 0.7), 0.7, segments=48, rings=24,
                material=_glass("Glass", 1.5))
    P.camera(scene, (0.0, -9.0, 3.2), (0.0, 0.0, 0.6), lens=36.0)
    P.world_image(scene, P.shipped_world_map(DEMO_MAP), name="Sunrise")
    # a Sun lamp with the HDRI: high in the back left, a soft 3-degree disc
    P.sun(scene, DEMO_SUN_DIR, DEMO_SUN_STRENGTH, (1.0, 0.95, 0.85), 3.0, name="Sun")
    return scene


# ---------------------------------------------------------------------------
# the real-Blender test (make test-blender)

CHECK_MAP_SIZE = (128, 64)


def check_env_image(folder: str):
    """``maps.check_map`` saved by this Blender as ``folder/env.exr`` and loaded
    back with the relative path ``//env.exr`` (the .blend files go into
    ``folder`` too, so the renders and bpy read the very same file)."""
    path = os.path.join(folder, "env.exr")
    img = P.image_from_pixels("env_build", maps.check_map(*CHECK_MAP_SIZE), pack=False)
    img.filepath_raw = path
    img.file_format = "OPEN_EXR"
    img.save()
    bpy.data.images.remove(img)
    img = P.load_image(path)
    img.name = "env"
    img.filepath = "//env.exr"
    return img


def blender_check(scene, folder: str):
    """Camera, a diffuse ground and cube, a mirror sphere (Glossy, roughness 0),
    a glass sphere (Glass, IOR 1.5), world = Background(Environment
    Texture(//env.exr)) written into ``folder`` (see ``check_env_image``)."""
    P.camera(scene, (0.0, -7.0, 2.6), (0, 0, 0.7), lens=32.0)
    P.plane(scene, "Ground", 6.0, P.material("Ground", "DIFFUSE", (0.6, 0.6, 0.55)))
    P.box(scene, "Cube", (-2.1, 0.6, 0.7), 0.7, rotation_z=0.5,
          material=P.material("Red", "DIFFUSE", (0.75, 0.2, 0.15)))
    P.uv_sphere(scene, "Mirror", (0.1, 0.9, 1.0), 1.0,
                material=P.material("Mirror", "MIRROR", (0.9, 0.9, 0.9)))
    P.uv_sphere(scene, "Glass", (2.0, -0.6, 0.8), 0.8, material=_glass("Glass", 1.5))
    P.world_image(scene, check_env_image(folder))
    return scene
