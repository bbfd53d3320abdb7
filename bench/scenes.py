"""The benchmark scene suite, built from code with bpy (issue 4).

Every scene is made from nothing: meshes from vertex lists, node materials,
and a world that is either a plain color, a procedural equirectangular HDR
map written with OpenEXR into a cache folder, or one of the CC0 maps Blender
ships in ``datafiles/studiolights/world``.  Nothing is downloaded.

Each entry of ``SUITE`` says, in one line, which method it is meant to break,
and whether it has caustics (then the reference is made with LIGHT and there
is no Cycles reference; otherwise PATH, cross-checked with Cycles).

API:
    build(name, width, height) -> bpy.types.Scene   (the current scene, rebuilt)
    export(name, width, height) -> SceneData        (cached per process)

Import with the repository root on ``sys.path`` (``bench.scenes``); the
exporter is imported as ``engine.export`` (it only uses relative imports).
"""
from __future__ import annotations

import math
import os
import sys
import tempfile
from dataclasses import dataclass

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

import bpy  # noqa: E402
from mathutils import Vector  # noqa: E402


@dataclass(frozen=True)
class SceneSpec:
    name: str
    breaks: str          # the one-line statement: which method it is meant to break
    caustics: bool       # True: reference by LIGHT, no Cycles reference


SUITE = [
    SceneSpec("furnace", "nothing should break: known answer (0.8 on the sphere, 1 elsewhere); "
              "any bias or lost energy shows as a plateau", False),
    SceneSpec("sky_sun", "baseline (diffuse objects, sky + sun ~1e3): every method converges; "
              "measures plain speed", False),
    SceneSpec("caustic", "glass ball focusing a small bright sun on a plate (E D S S L): "
              "breaks PATH", True),
    SceneSpec("mirror", "a mirror seen by the camera (E S D paths): breaks pure light tracing "
              "(LIGHT must cover it with camera rays)", False),
    SceneSpec("sparse", "two small objects far apart: a loose plane region (DISK/RECT/HULL) "
              "wastes most photons; BOXES should win", False),
    SceneSpec("flat", "a single quad, zero-thickness bounds: breaks plane regions that divide "
              "by a vanishing box side", False),
    SceneSpec("hdr", "sun 1e5 x sky in a tiny solid angle: breaks UNIFORM direction sampling",
              False),
    SceneSpec("interior", "closed room lit through one window: breaks light tracing from "
              "outside (most photons hit the outer walls)", False),
    SceneSpec("sunrise", "Blender's sunrise.exr (real sun ~3.5e4): a real sunny map; hard for "
              "UNIFORM, tests the importance samplers on real data", False),
    SceneSpec("courtyard", "Blender's courtyard.exr (soft, no dominant sun) with a mirror "
              "sphere: LIGHT's advantage vanishes, PATH should win", False),
]
SPECS = {s.name: s for s in SUITE}
NAMES = [s.name for s in SUITE]


# ---------------------------------------------------------------------------
# procedural HDR maps (equirect, row 0 = top, DESIGN.md sec. 3 mapping)

def cache_dir() -> str:
    d = os.environ.get("PLANELIGHT_BENCH_CACHE") or os.path.join(
        tempfile.gettempdir(), "planelight_bench_cache")
    os.makedirs(d, exist_ok=True)
    return d


def _texel_directions(w: int, h: int) -> np.ndarray:
    u = (np.arange(w) + 0.5) / w
    t = (np.arange(h) + 0.5) / h
    U, T = np.meshgrid(u, t)
    phi = 2.0 * np.pi * (0.5 - U)          # u = 0.5 - atan2(y, x) / 2pi
    theta = np.pi * T                      # t = acos(z) / pi from the top row
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], -1)


def sky_map(w=512, h=256, sun_dir=(0.5, -0.4, 0.75), sun_radius_deg=1.5, sun_ratio=1e3,
            glow_deg=0.0, glow_ratio=0.0) -> np.ndarray:
    """A blue-ish sky gradient (luminance ~0.5 at the horizon to ~0.8 at the
    zenith), a darker ground (0.22) below the horizon, and a uniform disc sun
    of radiance ``sun_ratio`` x (1, 0.92, 0.8), i.e. about ``sun_ratio``
    times the sky; an optional broad glow (a soft, big "sun")."""
    d = _texel_directions(w, h)
    z = d[..., 2]
    zc = np.clip(z, 0.0, 1.0)
    sky = np.stack([0.35 + 0.25 * zc, 0.5 + 0.3 * zc, 0.8 + 0.2 * zc], -1)
    ground = np.array([0.25, 0.22, 0.2])
    img = np.where((z >= 0)[..., None], sky, ground)
    sd = np.asarray(sun_dir, float)
    sd /= np.linalg.norm(sd)
    cosang = d @ sd
    if glow_ratio > 0:
        g = np.exp(-(np.degrees(np.arccos(np.clip(cosang, -1, 1))) / glow_deg) ** 2)
        img = img + glow_ratio * g[..., None] * np.array([1.0, 0.9, 0.75])
    if sun_ratio > 0:
        sun = cosang > math.cos(math.radians(sun_radius_deg))
        img[sun] = sun_ratio * np.array([1.0, 0.92, 0.8])
    return img.astype(np.float32)


def _write_map(name: str, img: np.ndarray) -> str:
    import OpenEXR
    path = os.path.join(cache_dir(), f"{name}.exr")
    if not os.path.exists(path):
        img = np.ascontiguousarray(img.astype(np.float32))
        hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        tmp = path + f".{os.getpid()}.tmp.exr"
        with OpenEXR.File(hdr, {"RGB": img}) as f:
            f.write(tmp)
        os.replace(tmp, path)
    return path


MAPS = {
    "sky_sun": lambda: sky_map(sun_ratio=1e3, sun_radius_deg=1.5),
    # sun radius 2 deg: smaller makes its glint on the ball a sub-pixel speck
    # whose aliasing noise (same for every method) would dominate the MSE
    "caustic": lambda: sky_map(w=1024, h=512, sun_dir=(0.25, 0.35, 0.9), sun_ratio=1500.0,
                               sun_radius_deg=2.0),
    "soft": lambda: sky_map(sun_ratio=0.0, glow_deg=12.0, glow_ratio=8.0,
                            sun_dir=(-0.4, -0.6, 0.7)),
    "hdr": lambda: sky_map(w=1024, h=512, sun_dir=(0.4, -0.5, 0.77), sun_ratio=1e5,
                           sun_radius_deg=0.6),
    "window": lambda: sky_map(sun_dir=(0.0, -0.75, 0.66), sun_ratio=300.0, sun_radius_deg=1.5),
}


def map_path(key: str) -> str:
    return _write_map(f"bench_{key}_v3", MAPS[key]())


def blender_map(filename: str) -> str:
    return os.path.join(bpy.utils.system_resource("DATAFILES"), "studiolights", "world",
                        filename)


# ---------------------------------------------------------------------------
# bpy helpers

def _fresh(width: int, height: int):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = int(width), int(height), 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.film_transparent = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    return scene


def _camera(scene, location, target, lens=35.0):
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = location
    cam.rotation_euler = (Vector(target) - Vector(location)).to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = lens
    cam.data.sensor_fit = "AUTO"
    scene.camera = cam
    return cam


def _mesh(scene, name, verts, faces, mat=None, smooth=False, location=(0, 0, 0)):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(map(float, v)) for v in verts], [], [tuple(f) for f in faces])
    me.update()
    for p in me.polygons:
        p.use_smooth = smooth
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    scene.collection.objects.link(ob)
    if mat is not None:
        me.materials.append(mat)
    return ob


def _sphere(scene, name, center, radius, mat, seg=48, rings=24):
    verts = [(0.0, 0.0, radius)]
    for i in range(1, rings):
        th = math.pi * i / rings
        for j in range(seg):
            ph = 2 * math.pi * j / seg
            verts.append((radius * math.sin(th) * math.cos(ph),
                          radius * math.sin(th) * math.sin(ph), radius * math.cos(th)))
    verts.append((0.0, 0.0, -radius))
    faces = [(0, 1 + j, 1 + (j + 1) % seg) for j in range(seg)]
    for i in range(rings - 2):
        a, b = 1 + i * seg, 1 + (i + 1) * seg
        faces += [(a + j, b + j, b + (j + 1) % seg, a + (j + 1) % seg) for j in range(seg)]
    last, base = len(verts) - 1, 1 + (rings - 2) * seg
    faces += [(base + j, last, base + (j + 1) % seg) for j in range(seg)]
    return _mesh(scene, name, verts, faces, mat, smooth=True, location=center)


def _box(scene, name, center, half, mat, inward=False):
    hx, hy, hz = half if hasattr(half, "__len__") else (half,) * 3
    v = [(-hx, -hy, -hz), (hx, -hy, -hz), (hx, hy, -hz), (-hx, hy, -hz),
         (-hx, -hy, hz), (hx, -hy, hz), (hx, hy, hz), (-hx, hy, hz)]
    f = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    if inward:
        f = [tuple(reversed(q)) for q in f]
    return _mesh(scene, name, v, f, mat, location=center)


def _quad(scene, name, half, mat, z=0.0, center=(0, 0)):
    cx, cy = center
    return _mesh(scene, name, [(cx - half, cy - half, z), (cx + half, cy - half, z),
                               (cx + half, cy + half, z), (cx - half, cy + half, z)],
                 [(0, 1, 2, 3)], mat)


def _material(name, kind, color=(0.8, 0.8, 0.8), ior=1.5):
    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    node = nt.nodes.new({"DIFFUSE": "ShaderNodeBsdfDiffuse", "MIRROR": "ShaderNodeBsdfGlossy",
                         "GLASS": "ShaderNodeBsdfGlass"}[kind])
    node.inputs["Color"].default_value = (*color, 1.0)
    if kind in ("MIRROR", "GLASS"):
        node.inputs["Roughness"].default_value = 0.0
    if kind == "GLASS":
        node.inputs["IOR"].default_value = ior
    nt.links.new(node.outputs[0], out.inputs["Surface"])
    return mat


def _world_color(scene, color=(1.0, 1.0, 1.0), strength=1.0):
    w = bpy.data.worlds.new("World")
    nt = w.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputWorld")
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*color, 1.0)
    bg.inputs["Strength"].default_value = strength
    nt.links.new(bg.outputs[0], out.inputs["Surface"])
    scene.world = w
    return w, bg


def _world_map(scene, path, strength=1.0):
    w, bg = _world_color(scene, (1.0, 1.0, 1.0), strength)
    tex = w.node_tree.nodes.new("ShaderNodeTexEnvironment")
    img = bpy.data.images.load(path, check_existing=True)
    img.colorspace_settings.name = "Linear Rec.709"
    tex.image = img
    tex.interpolation = "Linear"
    w.node_tree.links.new(tex.outputs["Color"], bg.inputs["Color"])
    return w


def _diffuse_set(scene, ground_half=6.0):
    """Ground + a sphere + a cube: the shared 'diffuse objects' set."""
    _quad(scene, "Ground", ground_half, _material("ground", "DIFFUSE", (0.5, 0.5, 0.5)))
    _sphere(scene, "Sphere", (-0.7, 0.3, 0.6), 0.6, _material("red", "DIFFUSE", (0.8, 0.25, 0.2)))
    _box(scene, "Cube", (0.8, -0.1, 0.45), 0.45, _material("green", "DIFFUSE", (0.3, 0.7, 0.3)))


# ---------------------------------------------------------------------------
# the scenes

def _furnace(scene):
    _world_color(scene, (1.0, 1.0, 1.0), 1.0)
    _sphere(scene, "Sphere", (0, 0, 0), 1.0, _material("albedo08", "DIFFUSE", (0.8, 0.8, 0.8)))
    _camera(scene, (0, -4.5, 0.0), (0, 0, 0), lens=50)


def _sky_sun(scene):
    _world_map(scene, map_path("sky_sun"))
    _diffuse_set(scene)
    _camera(scene, (0.5, -5.5, 2.4), (0, 0, 0.4))


def _caustic(scene):
    _world_map(scene, map_path("caustic"))
    # a 3 x 3 m plate; the ball lens (IOR 1.5, focal length 1.5 R from its
    # centre) floats so that the sun's image falls on the plate: a small,
    # very bright caustic that a camera path only finds by chance
    _quad(scene, "Ground", 1.5, _material("ground", "DIFFUSE", (0.7, 0.7, 0.7)))
    _sphere(scene, "Glass", (0, 0, 0.8), 0.5, _material("glass", "GLASS", (1, 1, 1), 1.5))
    _camera(scene, (0.0, -3.6, 2.6), (0, 0.1, 0.25))


def _mirror(scene):
    _world_map(scene, map_path("soft"))
    _quad(scene, "Ground", 6.0, _material("ground", "DIFFUSE", (0.5, 0.5, 0.5)))
    # a vertical mirror behind the objects, facing the camera (-Y)
    m = _material("mirror", "MIRROR", (0.9, 0.9, 0.9))
    _mesh(scene, "Mirror", [(-1.8, 1.2, 0.02), (1.8, 1.2, 0.02), (1.8, 1.2, 2.0), (-1.8, 1.2, 2.0)],
          [(0, 3, 2, 1)], m)
    _sphere(scene, "Sphere", (-0.5, 0.0, 0.5), 0.5, _material("red", "DIFFUSE", (0.8, 0.25, 0.2)))
    _box(scene, "Cube", (0.7, -0.4, 0.35), 0.35, _material("green", "DIFFUSE", (0.3, 0.7, 0.3)))
    _camera(scene, (0.8, -4.5, 1.4), (0, 0.8, 0.7))


def _sparse(scene):
    _world_map(scene, map_path("sky_sun"))
    g = _material("tile", "DIFFUSE", (0.6, 0.6, 0.6))
    for k, x in enumerate((-5.0, 5.0)):
        _quad(scene, f"Tile{k}", 0.7, g, z=0.0, center=(x, 0.0))
        _sphere(scene, f"Ball{k}", (x, 0.0, 0.35), 0.35,
                _material(f"ball{k}", "DIFFUSE", ((0.8, 0.3, 0.2), (0.2, 0.4, 0.8))[k]))
    _camera(scene, (0.0, -11.0, 3.0), (0, 0, 0.3), lens=35)


def _flat(scene):
    _world_map(scene, map_path("sky_sun"))
    _quad(scene, "Quad", 1.5, _material("quad", "DIFFUSE", (0.7, 0.6, 0.5)))
    _camera(scene, (0.6, -4.0, 2.5), (0, 0, 0), lens=35)


def _hdr(scene):
    _world_map(scene, map_path("hdr"), strength=0.1)       # sky ~0.05-0.1, sun ~1e4
    _diffuse_set(scene)
    _camera(scene, (0.5, -5.5, 2.4), (0, 0, 0.4))


def _interior(scene):
    _world_map(scene, map_path("window"), strength=4.0)
    wall = _material("wall", "DIFFUSE", (0.7, 0.7, 0.7))
    hx, hy, hz = 2.0, 2.0, 1.25          # room 4 x 4 x 2.5, centred at z = hz
    # floor, ceiling and three walls (normals point inwards)
    _mesh(scene, "Floor", [(-hx, -hy, 0), (hx, -hy, 0), (hx, hy, 0), (-hx, hy, 0)],
          [(0, 1, 2, 3)], _material("floor", "DIFFUSE", (0.6, 0.5, 0.4)))
    _mesh(scene, "Ceiling", [(-hx, -hy, 2 * hz), (-hx, hy, 2 * hz), (hx, hy, 2 * hz),
                             (hx, -hy, 2 * hz)], [(0, 1, 2, 3)], wall)
    _mesh(scene, "WallPosY", [(-hx, hy, 0), (hx, hy, 0), (hx, hy, 2 * hz), (-hx, hy, 2 * hz)],
          [(0, 1, 2, 3)], wall)
    _mesh(scene, "WallPosX", [(hx, -hy, 0), (hx, -hy, 2 * hz), (hx, hy, 2 * hz), (hx, hy, 0)],
          [(0, 1, 2, 3)], wall)
    _mesh(scene, "WallNegX", [(-hx, -hy, 0), (-hx, hy, 0), (-hx, hy, 2 * hz), (-hx, -hy, 2 * hz)],
          [(0, 1, 2, 3)], wall)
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
    _mesh(scene, "WallNegY", verts, faces, wall)
    _box(scene, "Block", (0.3, 0.6, 0.4), (0.4, 0.4, 0.4),
         _material("block", "DIFFUSE", (0.3, 0.5, 0.8)))
    _camera(scene, (-1.6, -1.7, 1.6), (0.3, 0.6, 0.3), lens=20)


def _sunrise(scene):
    _world_map(scene, blender_map("sunrise.exr"))
    _diffuse_set(scene)
    _camera(scene, (0.5, -5.5, 2.4), (0, 0, 0.4))


def _courtyard(scene):
    _world_map(scene, blender_map("courtyard.exr"))
    _quad(scene, "Ground", 6.0, _material("ground", "DIFFUSE", (0.5, 0.5, 0.5)))
    _sphere(scene, "Sphere", (-0.7, 0.3, 0.6), 0.6, _material("red", "DIFFUSE", (0.8, 0.25, 0.2)))
    _sphere(scene, "Chrome", (0.8, 0.0, 0.5), 0.5, _material("chrome", "MIRROR", (0.9, 0.9, 0.9)))
    _camera(scene, (0.5, -5.5, 2.4), (0, 0, 0.4))


BUILDERS = {"furnace": _furnace, "sky_sun": _sky_sun, "caustic": _caustic, "mirror": _mirror,
            "sparse": _sparse, "flat": _flat, "hdr": _hdr, "interior": _interior,
            "sunrise": _sunrise, "courtyard": _courtyard}


def build(name: str, width: int = 160, height: int = 120):
    """Reset Blender to an empty file and build scene ``name`` as the current scene."""
    if name not in BUILDERS:
        raise KeyError(f"unknown bench scene {name!r}; expected one of {NAMES}")
    scene = _fresh(width, height)
    BUILDERS[name](scene)
    bpy.context.view_layer.update()
    return scene


_EXPORTED = {}


def export(name: str, width: int = 160, height: int = 120):
    """SceneData of scene ``name`` at a resolution, cached per process."""
    key = (name, int(width), int(height))
    if key not in _EXPORTED:
        from engine.export import export_scene
        scene = build(name, width, height)
        _EXPORTED[key] = export_scene(bpy.context.evaluated_depsgraph_get(), scene)
    return _EXPORTED[key]
