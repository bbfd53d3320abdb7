"""bpy building blocks of every scene made by code.

An empty file (``new_scene``, or ``clear_file`` inside a real Blender),
output settings, a camera aimed at a point, meshes from vertex lists (UV
sphere, box, plane; ico sphere and cylinder through bmesh), node materials
with a single BSDF, worlds (a colour, or an Environment Texture with an
optional Mapping node) and images from numpy pixels.

Runs in the bpy module (5.0) and in Blender 4.3: the one difference met here
is ``use_nodes`` (see ``node_tree``).
"""
from __future__ import annotations

import math
import os

import bmesh
import bpy
import numpy as np
from mathutils import Vector

# Blender 4.x creates materials and worlds without a node tree until
# ``use_nodes`` is set; Blender 5.0 always gives them one and deprecates the
# property (setting it prints a DeprecationWarning).
NEEDS_USE_NODES = bpy.app.version < (5, 0, 0)

LINEAR = "Linear Rec.709"          # the scene-linear colour space (Blender 4.0+)


def node_tree(idblock):
    """The node tree of a new material or world, in every Blender version."""
    if NEEDS_USE_NODES:
        idblock.use_nodes = True
    return idblock.node_tree


# ---------------------------------------------------------------------------
# the file and the render settings

def new_scene(width: int, height: int, engine: str | None = None, linear: bool = True):
    """Reset to an empty factory file and return its scene, ``width x height``
    at 100 %; ``linear``: see ``linear_output``.

    For the bpy module only: in a real Blender the factory reset also resets
    the preferences and so disables installed extensions (use ``clear_file``).
    An add-on registered by the script itself stays registered."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    set_resolution(scene, width, height)
    if linear:
        linear_output(scene)
    if engine:
        scene.render.engine = engine
    return scene


def clear_file():
    """Remove the objects, meshes, materials, cameras, lights, worlds and images
    of the open file, keeping the preferences; returns the current scene."""
    for coll in (bpy.data.objects, bpy.data.meshes, bpy.data.materials, bpy.data.cameras,
                 bpy.data.lights, bpy.data.worlds, bpy.data.images):
        for block in list(coll):
            coll.remove(block)
    return bpy.context.scene


def set_resolution(scene, width: int, height: int) -> None:
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = int(width), int(height), 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0


def linear_output(scene) -> None:
    """Renders as the tests and the bench read them back: an opaque film saved
    as 32-bit float OpenEXR, and the Standard view transform (no look,
    exposure 0, gamma 1), so the saved pixels are the linear radiance."""
    r = scene.render
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.film_transparent = False
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0


# ---------------------------------------------------------------------------
# camera and meshes

def camera(scene, location, target=(0.0, 0.0, 0.0), lens: float = 35.0, name: str = "Camera"):
    """A perspective camera at ``location`` looking at ``target`` (up = +Z), the scene's camera."""
    cam = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    scene.collection.objects.link(cam)
    cam.location = location
    cam.rotation_euler = (Vector(target) - Vector(location)).to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = lens
    cam.data.sensor_fit = "AUTO"
    scene.camera = cam
    return cam


def _link(scene, name, me, material, location):
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    scene.collection.objects.link(ob)
    if material is not None:
        me.materials.append(material)
    return ob


def mesh(scene, name, verts, faces, material=None, smooth=False, location=(0.0, 0.0, 0.0)):
    """A mesh object from a vertex list and faces (index tuples), linked to the scene."""
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(map(float, v)) for v in verts], [], [tuple(f) for f in faces])
    me.update()
    for p in me.polygons:
        p.use_smooth = smooth
    return _link(scene, name, me, material, location)


def uv_sphere(scene, name, location=(0.0, 0.0, 0.0), radius=1.0, segments=32, rings=16,
              smooth=True, material=None):
    """A UV sphere: a vertex at each pole, ``rings - 1`` rings of ``segments``
    vertices; triangles at the poles, quads between."""
    verts = [(0.0, 0.0, radius)]
    for i in range(1, rings):
        th = math.pi * i / rings
        for j in range(segments):
            ph = 2 * math.pi * j / segments
            verts.append((radius * math.sin(th) * math.cos(ph),
                          radius * math.sin(th) * math.sin(ph), radius * math.cos(th)))
    verts.append((0.0, 0.0, -radius))
    seg = segments
    faces = [(0, 1 + j, 1 + (j + 1) % seg) for j in range(seg)]
    for i in range(rings - 2):
        a, b = 1 + i * seg, 1 + (i + 1) * seg
        faces += [(a + j, b + j, b + (j + 1) % seg, a + (j + 1) % seg) for j in range(seg)]
    last, base = len(verts) - 1, 1 + (rings - 2) * seg
    faces += [(base + j, last, base + (j + 1) % seg) for j in range(seg)]
    return mesh(scene, name, verts, faces, material, smooth=smooth, location=location)


def add_uvs(ob, projection="PLANAR", lo=(0.0, 0.0), hi=(1.0, 1.0), name="UVMap"):
    """Give ``ob`` a UV map (render-active if it is the first): PLANAR maps the
    local x, y bounds of the mesh onto [lo, hi]; SPHERE is a latitude-longitude
    unwrap about the local origin (u from the azimuth, v = 0 at the bottom pole),
    with the seam faces kept continuous."""
    me = ob.data
    layer = me.uv_layers.new(name=name)
    co = np.array([v.co[:] for v in me.vertices], np.float64)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    uv = np.zeros((len(me.loops), 2))
    if projection == "PLANAR":
        a, b = co[:, :2].min(axis=0), co[:, :2].max(axis=0)
        per_vert = lo + (co[:, :2] - a) / np.maximum(b - a, 1e-12) * (hi - lo)
        for lp in me.loops:
            uv[lp.index] = per_vert[lp.vertex_index]
    else:
        r = np.linalg.norm(co, axis=1)
        u = np.mod(0.5 + np.arctan2(co[:, 1], co[:, 0]) / (2 * np.pi), 1.0)
        v = 0.5 + np.arcsin(np.clip(co[:, 2] / np.maximum(r, 1e-12), -1, 1)) / np.pi
        for poly in me.polygons:
            idx = list(poly.loop_indices)
            vs = [me.loops[i].vertex_index for i in idx]
            pole = [abs(abs(co[k, 2]) - r[k]) < 1e-9 * max(r[k], 1) for k in vs]
            us = np.array([u[k] for k in vs])
            if np.ptp(us[~np.array(pole)]) > 0.5:
                us = np.where(us < 0.5, us + 1.0, us)
            mid = us[~np.array(pole)].mean()
            for i, k, uu, pl in zip(idx, vs, us, pole):
                uv[i] = (mid if pl else uu, v[k])
        uv = lo + uv * (hi - lo)
    layer.uv.foreach_set("vector", uv.astype(np.float32).reshape(-1))
    return layer


def box(scene, name="Cube", location=(0.0, 0.0, 0.0), half=1.0, material=None, smooth=False,
        rotation_z=0.0):
    """A box of half extents ``half`` (a number or (hx, hy, hz)) centred at
    ``location``, turned by ``rotation_z`` about its centre; normals outwards."""
    hx, hy, hz = half if hasattr(half, "__len__") else (half,) * 3
    v = [(-hx, -hy, -hz), (hx, -hy, -hz), (hx, hy, -hz), (-hx, hy, -hz),
         (-hx, -hy, hz), (hx, -hy, hz), (hx, hy, hz), (-hx, hy, hz)]
    f = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    ob = mesh(scene, name, v, f, material, smooth=smooth, location=location)
    if rotation_z:
        ob.rotation_euler = (0.0, 0.0, rotation_z)
    return ob


def plane(scene, name="Ground", half=10.0, material=None, z=0.0, center=(0.0, 0.0)):
    """A horizontal square of half side ``half`` at height ``z``, normal +Z."""
    cx, cy = center
    return mesh(scene, name, [(cx - half, cy - half, z), (cx + half, cy - half, z),
                              (cx + half, cy + half, z), (cx - half, cy + half, z)],
                [(0, 1, 2, 3)], material)


def _from_bmesh(scene, name, bm, material, location):
    me = bpy.data.meshes.new(name)
    bm.to_mesh(me)
    bm.free()
    return _link(scene, name, me, material, location)


def ico_sphere(scene, name, location, radius, subdivisions=1, material=None):
    """A flat-shaded icosphere (bmesh)."""
    bm = bmesh.new()
    bmesh.ops.create_icosphere(bm, subdivisions=subdivisions, radius=radius)
    return _from_bmesh(scene, name, bm, material, location)


def cylinder(scene, name, location, radius, depth, segments=48, material=None):
    """A closed cylinder along Z (bmesh), smooth sides and flat caps."""
    bm = bmesh.new()
    bmesh.ops.create_cone(bm, cap_ends=True, segments=segments, radius1=radius,
                          radius2=radius, depth=depth)
    ob = _from_bmesh(scene, name, bm, material, location)
    for p in ob.data.polygons:                   # shade by face normal direction
        p.use_smooth = abs(p.normal.z) < 0.5
    return ob


# ---------------------------------------------------------------------------
# materials

# kind -> (BSDF node idname, inputs set unless given)
KINDS = {
    "DIFFUSE": ("ShaderNodeBsdfDiffuse", {}),
    "GLOSSY": ("ShaderNodeBsdfGlossy", {}),
    "MIRROR": ("ShaderNodeBsdfGlossy", {"Roughness": 0.0}),
    "GLASS": ("ShaderNodeBsdfGlass", {}),
    "PRINCIPLED": ("ShaderNodeBsdfPrincipled", {}),
}


def material(name, kind="DIFFUSE", color=(0.8, 0.8, 0.8), distribution=None, **inputs):
    """A node material whose surface is a single BSDF node: ``kind`` is a key
    of ``KINDS`` (MIRROR = Glossy with roughness 0) or a shader node idname;
    ``color`` goes to its Color (Principled: Base Color) input if it has one,
    ``inputs`` to the inputs of those names; ``distribution`` (e.g. 'GGX',
    'MULTI_GGX') sets the node's microfacet distribution.  The viewport colour
    is ``color``."""
    idname, defaults = KINDS.get(kind, (kind, {}))
    mat = bpy.data.materials.new(name)
    nt = node_tree(mat)
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    bsdf = nt.nodes.new(idname)
    bsdf.location = (-250, 0)
    col = "Base Color" if bsdf.type == "BSDF_PRINCIPLED" else "Color"
    if col in bsdf.inputs:
        bsdf.inputs[col].default_value = (*color, 1.0)
    for k, v in {**defaults, **inputs}.items():
        bsdf.inputs[k].default_value = v
    if distribution is not None:
        bsdf.distribution = distribution
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    mat.diffuse_color = (*color, 1.0)
    return mat


def textured_material(name, image, kind="DIFFUSE", interpolation="Linear", extension="REPEAT",
                      mapping=None, uv_map=None, **inputs):
    """``material(kind)`` with an Image Texture on its colour input.  ``mapping``:
    dict(vector_type=, Location=, Rotation=, Scale=) for a Mapping node fed by
    Texture Coordinate UV (or by a UV Map node naming ``uv_map``)."""
    mat = material(name, kind, **inputs)
    nt = mat.node_tree
    bsdf = next(n for n in nt.nodes if n.type.startswith("BSDF"))
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.location = (-550, 0)
    tex.image = image
    tex.interpolation = interpolation
    tex.extension = extension
    col = "Base Color" if bsdf.type == "BSDF_PRINCIPLED" else "Color"
    nt.links.new(tex.outputs["Color"], bsdf.inputs[col])
    src = None
    if uv_map is not None:
        uvn = nt.nodes.new("ShaderNodeUVMap")
        uvn.uv_map = uv_map
        src = uvn.outputs["UV"]
    if mapping is not None:
        mp = nt.nodes.new("ShaderNodeMapping")
        mp.vector_type = mapping.get("vector_type", "POINT")
        for k in ("Location", "Rotation", "Scale"):
            if k in mapping:
                mp.inputs[k].default_value = mapping[k]
        if src is None:
            src = nt.nodes.new("ShaderNodeTexCoord").outputs["UV"]
        nt.links.new(src, mp.inputs["Vector"])
        src = mp.outputs["Vector"]
    if src is not None:
        nt.links.new(src, tex.inputs["Vector"])
    return mat


def byte_image(name: str, rgb, colorspace: str = "sRGB", pack: bool = True):
    """An 8-bit image from ``(h, w, 3)`` values in [0, 1] (stored as they are,
    i.e. display-encoded for sRGB), row 0 the TOP row, saved as PNG into a
    temporary folder and loaded back (a real file image), packed unless ``pack``
    is False."""
    import tempfile
    rgb = np.clip(np.asarray(rgb, np.float32), 0, 1)
    h, w = rgb.shape[:2]
    img = bpy.data.images.new(name + "_src", w, h, alpha=True, float_buffer=False)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = rgb[::-1]
    img.pixels.foreach_set(rgba.reshape(-1))
    path = os.path.join(tempfile.mkdtemp(prefix="pl_tex_"), name + ".png")
    img.filepath_raw, img.file_format = path, "PNG"
    img.save()
    bpy.data.images.remove(img)
    out = bpy.data.images.load(path)
    out.name = name
    out.colorspace_settings.name = colorspace
    if pack:
        out.pack()
    return out


def assign(ob, mat):
    """Make ``mat`` the only material of ``ob``; returns ``ob``."""
    ob.data.materials.clear()
    ob.data.materials.append(mat)
    return ob


# ---------------------------------------------------------------------------
# images and worlds

def shipped_world_map(filename: str) -> str:
    """Path of one of the CC0 HDRIs Blender ships (``datafiles/studiolights/world``)."""
    return os.path.join(bpy.utils.system_resource("DATAFILES"), "studiolights", "world",
                        filename)


def load_image(path: str, colorspace: str = LINEAR):
    """An image file, loaded once per file (an HDR map: scene-linear by default)."""
    img = bpy.data.images.load(path, check_existing=True)
    img.colorspace_settings.name = colorspace
    return img


def image_from_pixels(name: str, rgb, pack: bool = True):
    """A float image from ``(h, w, 3)`` scene-linear pixels, row 0 the TOP row
    (``maps`` convention), alpha 1; packed into the file unless ``pack`` is False."""
    rgb = np.asarray(rgb, np.float32)
    h, w = rgb.shape[:2]
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.colorspace_settings.name = LINEAR
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = rgb[::-1]                            # image.pixels: bottom row first
    img.pixels.foreach_set(rgba.reshape(-1))
    if pack:
        img.pack()
    return img


def world_color(scene, color=(0.5, 0.5, 0.5), strength=1.0, name="World"):
    """World = Background(color, strength), the scene's world."""
    w = bpy.data.worlds.new(name)
    nt = node_tree(w)
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputWorld")
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*color, 1.0)
    bg.inputs["Strength"].default_value = strength
    nt.links.new(bg.outputs[0], out.inputs["Surface"])
    scene.world = w
    return w


def world_image(scene, image, strength=1.0, rotation=None, vector_type="POINT", scale=None,
                interpolation="Linear", name="World"):
    """World = Background(Environment Texture(image), strength); ``image`` is an
    image or a file path (``load_image``).  With ``rotation`` or ``scale``, a
    Mapping node fed by Texture Coordinate Generated turns the lookup."""
    if isinstance(image, str):
        image = load_image(image)
    w = world_color(scene, (1.0, 1.0, 1.0), strength, name)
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
# lamps

def sun(scene, direction=(0.0, 0.0, 1.0), strength=1.0, color=(1.0, 1.0, 1.0), angle_deg=0.0,
        name="Sun"):
    """A Sun lamp: ``direction`` points from the scene towards the sun (the
    lamp shines along its local -Z, so its +Z is turned onto ``direction``);
    ``strength`` is irradiance in W/m^2, ``angle_deg`` the disk's full angle."""
    from mathutils import Vector
    ld = bpy.data.lights.new(name, "SUN")
    ld.energy = float(strength)
    ld.color = tuple(color)
    ld.angle = math.radians(angle_deg)
    ob = bpy.data.objects.new(name, ld)
    ob.rotation_mode = "QUATERNION"
    ob.rotation_quaternion = Vector(direction).normalized().to_track_quat("Z", "Y")
    scene.collection.objects.link(ob)
    return ob
