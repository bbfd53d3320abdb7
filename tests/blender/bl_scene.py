"""Scene builders and render helpers shared by the Blender tests (bpy module).

Every test starts from an empty factory file (``fresh()``), builds exactly
what it needs by code, and reads renders back through an EXR file, the way a
user would get them out of Blender.
"""
import math
import os
import tempfile

import numpy as np

import bpy
from mathutils import Euler, Vector

ENV_W, ENV_H = 64, 32


def fresh(width=48, height=36, engine="PLANELIGHT"):
    """An empty scene with a render size; the add-on stays registered."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    r = scene.render
    r.engine = engine
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    return scene


def add_camera(scene, location, target=(0, 0, 0), lens=35.0, name="Camera"):
    cam = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    scene.collection.objects.link(cam)
    cam.location = location
    direction = Vector(target) - Vector(location)
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = lens
    scene.camera = cam
    return cam


def _mesh_object(scene, name, verts, faces, smooth=False):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    for p in me.polygons:
        p.use_smooth = smooth
    ob = bpy.data.objects.new(name, me)
    scene.collection.objects.link(ob)
    return ob


def add_uv_sphere(scene, name, location=(0, 0, 0), radius=1.0, segments=32, rings=16,
                  smooth=True):
    verts = [(0.0, 0.0, radius)]
    for i in range(1, rings):
        th = math.pi * i / rings
        for j in range(segments):
            ph = 2 * math.pi * j / segments
            verts.append((radius * math.sin(th) * math.cos(ph),
                          radius * math.sin(th) * math.sin(ph), radius * math.cos(th)))
    verts.append((0.0, 0.0, -radius))
    faces = []
    for j in range(segments):
        faces.append((0, 1 + j, 1 + (j + 1) % segments))
    for i in range(rings - 2):
        a, b = 1 + i * segments, 1 + (i + 1) * segments
        for j in range(segments):
            k = (j + 1) % segments
            faces.append((a + j, b + j, b + k, a + k))
    last = len(verts) - 1
    base = 1 + (rings - 2) * segments
    for j in range(segments):
        faces.append((base + j, last, base + (j + 1) % segments))
    ob = _mesh_object(scene, name, verts, faces, smooth)
    ob.location = location
    return ob


def add_cube(scene, name="Cube", location=(0, 0, 0), size=1.0, smooth=False):
    s = size
    verts = [(-s, -s, -s), (s, -s, -s), (s, s, -s), (-s, s, -s),
             (-s, -s, s), (s, -s, s), (s, s, s), (-s, s, s)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    ob = _mesh_object(scene, name, verts, faces, smooth)
    ob.location = location
    return ob


def add_open_box(scene, name="Room", half=1.0):
    """A cube of half-size ``half`` around the origin without its top (+Z)
    face: a room open to the sky, where light bounces between the walls."""
    ob = add_cube(scene, name, size=half)
    me = ob.data
    # drop the +Z face (index 1 in add_cube's face order)
    verts = [tuple(v.co) for v in me.vertices]
    faces = [tuple(p.vertices) for p in me.polygons if p.index != 1]
    me.clear_geometry()
    me.from_pydata(verts, [], faces)
    me.update()
    return ob


def add_plane(scene, name="Ground", size=10.0, z=0.0):
    s = size
    return _mesh_object(scene, name, [(-s, -s, z), (s, -s, z), (s, s, z), (-s, s, z)],
                        [(0, 1, 2, 3)])


def material(name, kind, color=(0.8, 0.8, 0.8), **inputs):
    """A node material whose surface is a single BSDF node of ``kind``
    ('DIFFUSE', 'GLOSSY', 'GLASS', 'PRINCIPLED', or a node idname)."""
    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    idname = {"DIFFUSE": "ShaderNodeBsdfDiffuse", "GLOSSY": "ShaderNodeBsdfGlossy",
              "GLASS": "ShaderNodeBsdfGlass", "PRINCIPLED": "ShaderNodeBsdfPrincipled"}.get(kind, kind)
    bsdf = nt.nodes.new(idname)
    col = "Base Color" if bsdf.type == "BSDF_PRINCIPLED" else "Color"
    if col in bsdf.inputs:
        bsdf.inputs[col].default_value = (*color, 1.0)
    for k, v in inputs.items():
        bsdf.inputs[k].default_value = v
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    return mat


def assign(ob, mat):
    ob.data.materials.clear()
    ob.data.materials.append(mat)
    return ob


def synthetic_env_image(name="env", w=ENV_W, h=ENV_H):
    """An asymmetric, smooth-ish equirect map made in memory (no file).

    Red grows left to right, green from the bottom row to the top row, blue is
    a bump around the +Y direction: any flip or rotation shows.
    Returns (image, pixels (h, w, 3) with row 0 at the TOP).
    """
    u = (np.arange(w) + 0.5) / w
    t = (np.arange(h) + 0.5) / h                         # from the top row
    U, T = np.meshgrid(u, t)
    phi = (0.5 - U) * 2 * np.pi                           # atan2(y, x)
    theta = T * np.pi
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    rgb = np.empty((h, w, 3), np.float32)
    rgb[..., 0] = 0.2 + 0.8 * U
    rgb[..., 1] = 0.2 + 0.8 * (1 - T)
    rgb[..., 2] = 0.1 + 1.5 * np.maximum(d[..., 1], 0) ** 4
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.colorspace_settings.name = "Linear Rec.709"
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = rgb[::-1]                             # image.pixels: bottom row first
    img.pixels.foreach_set(rgba.reshape(-1))
    img.pack()
    return img, rgb


def world_color(scene, color=(0.5, 0.5, 0.5), strength=1.0):
    w = bpy.data.worlds.new("World")
    nt = w.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputWorld")
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*color, 1.0)
    bg.inputs["Strength"].default_value = strength
    nt.links.new(bg.outputs[0], out.inputs["Surface"])
    scene.world = w
    return w


def world_image(scene, image, strength=1.0, rotation=None, vector_type="POINT",
                scale=None, interpolation="Linear"):
    """World = Background(Environment Texture(image)); optional Mapping node fed
    by Texture Coordinate Generated."""
    w = world_color(scene, (1, 1, 1), strength)
    nt = w.node_tree
    bg = next(n for n in nt.nodes if n.type == "BACKGROUND")
    tex = nt.nodes.new("ShaderNodeTexEnvironment")
    tex.image = image
    tex.interpolation = interpolation
    nt.links.new(tex.outputs["Color"], bg.inputs["Color"])
    if rotation is not None or scale is not None:
        mp = nt.nodes.new("ShaderNodeMapping")
        mp.vector_type = vector_type
        if rotation is not None:
            mp.inputs["Rotation"].default_value = rotation
        if scale is not None:
            mp.inputs["Scale"].default_value = scale
        tc = nt.nodes.new("ShaderNodeTexCoord")
        nt.links.new(tc.outputs["Generated"], mp.inputs["Vector"])
        nt.links.new(mp.outputs["Vector"], tex.inputs["Vector"])
    return w


# ---------------------------------------------------------------------------
# rendering

def _read_render_result(scene):
    from planelight.engine.exr_io import read_exr
    path = os.path.join(tempfile.mkdtemp(prefix="pl_render_"), "render.exr")
    bpy.data.images["Render Result"].save_render(path, scene=scene)
    return read_exr(path), path


def render_planelight(scene, samples=16, seed=0, max_bounces=8, method="PATH"):
    """(H, W, 3) float32 linear, row 0 bottom."""
    scene.render.engine = "PLANELIGHT"
    pl = scene.planelight
    pl.samples, pl.seed, pl.max_bounces, pl.method = samples, seed, max_bounces, method
    pl.time_limit = 0.0
    bpy.ops.render.render()
    return _read_render_result(scene)[0]


def setup_cycles(scene, samples=64, seed=0, max_bounces=8):
    """Cycles as the bench compares with it (one definition, bench/references.py),
    plus a small world importance map for the tiny test maps."""
    from bench.references import cycles_setup
    cycles_setup(scene, samples, seed, max_bounces)
    if scene.world is not None:
        # Cycles builds its world importance map at this resolution on every
        # render (2.6 s at the default 1024); the test maps are 64 x 32.
        scene.world.cycles.sampling_method = "MANUAL"
        scene.world.cycles.sample_map_resolution = 64


def render_cycles(scene, samples=64, seed=0, max_bounces=8):
    setup_cycles(scene, samples, seed, max_bounces)
    bpy.ops.render.render()
    return _read_render_result(scene)[0]


# ---------------------------------------------------------------------------
# statistics (DESIGN.md sec. 8)

def region_means(img, ny=3, nx=4):
    """(ny, nx, 3) means over a grid of regions of an (H, W, 3) image."""
    H, W = img.shape[:2]
    ys = np.linspace(0, H, ny + 1).astype(int)
    xs = np.linspace(0, W, nx + 1).astype(int)
    return np.array([[img[ys[i]:ys[i + 1], xs[j]:xs[j + 1]].reshape(-1, 3).mean(0)
                      for j in range(nx)] for i in range(ny)])


def mean_and_se(images, ny=3, nx=4):
    """Region means over K independent renders and their standard errors.

    The standard error of a region mean is pooled from the per-pixel sample
    variances across the K renders, se^2 = sum_p s_p^2 / (N^2 K) over the N
    pixels of the region: pixels are independent within a render (checked:
    this agrees with the spread of the K region means, ratio 1.0-1.1), and
    with N (K - 1) degrees of freedom instead of K - 1 the 4-sigma test does
    not flake with K = 4..6.
    """
    x = np.stack([np.asarray(im, np.float64) for im in images])   # (K, H, W, 3)
    k, H, W = x.shape[:3]
    m, v = x.mean(0), x.var(0, ddof=1)
    ys = np.linspace(0, H, ny + 1).astype(int)
    xs = np.linspace(0, W, nx + 1).astype(int)
    mean = np.empty((ny, nx, 3))
    se = np.empty((ny, nx, 3))
    for i in range(ny):
        for j in range(nx):
            blk = (slice(ys[i], ys[i + 1]), slice(xs[j], xs[j + 1]))
            n = m[blk].shape[0] * m[blk].shape[1]
            mean[i, j] = m[blk].reshape(-1, 3).mean(0)
            se[i, j] = np.sqrt(v[blk].reshape(-1, 3).sum(0) / (n * n * k))
    return mean, se


# Cycles and Planelight filter the environment texture in slightly different
# float arithmetic: on the background alone (no noise to speak of) region means
# differ by at most 0.07 % (measured).  Regions that show only background have
# a standard error near zero, so the z-test gets an error floor of 0.2 % of the
# region mean; the deliberately wrong estimators miss by 5 % or more.
REL_FLOOR = 2e-3


def agreement(a_images, b_images, ny=3, nx=4, rel_floor=REL_FLOOR):
    """z-scores |a - b| / sqrt(se_a^2 + se_b^2 + (rel_floor * b)^2) per region
    and channel (DESIGN.md sec. 8; pass when all are below 4)."""
    ma, sa = mean_and_se(a_images, ny, nx)
    mb, sb = mean_and_se(b_images, ny, nx)
    se = np.sqrt(sa ** 2 + sb ** 2 + (rel_floor * np.abs(mb)) ** 2)
    return np.abs(ma - mb) / np.maximum(se, 1e-12), ma, mb, se


def assert_clean_render(img=None):
    """The last Planelight render counted no NaN/Inf camera sample, light splat
    or pixel (``render_engine.LAST_STATS``), and ``img`` is finite.  A finite
    image alone proves nothing: the core drops non-finite estimates."""
    from planelight.engine.render_engine import LAST_STATS
    from stats import assert_clean
    assert_clean(dict(LAST_STATS), image=img)
