"""The default Planelight scene, built by code (no downloaded assets).

A few diffuse objects, a mirror sphere and a glass sphere on a ground plane,
lit only by ``sunrise.exr``, one of the CC0 Poly Haven HDRIs that Blender
ships in ``datafiles/studiolights/world``.  Its sun (about 3.5e4) stands low
in the east-south-east (azimuth -36 deg, elevation 8 deg in Blender's
world frame), so the camera looks along +Y with the sun in front-right: long
shadows to the back left, and the glass sphere's caustic lies on the ground
inside its shadow.

Usable from any bpy script: ``build_demo_scene(scene)`` fills the given
(empty) scene; ``new_demo_scene()`` starts from an empty factory file.
"""
import os

import bmesh
import bpy
from mathutils import Matrix, Vector

SUNRISE = ("studiolights", "world", "sunrise.exr")


def sunrise_path() -> str:
    return os.path.join(bpy.utils.system_resource("DATAFILES"), *SUNRISE)


def _object_from_bmesh(scene, name, bm, smooth, location):
    me = bpy.data.meshes.new(name)
    bm.to_mesh(me)
    bm.free()
    for p in me.polygons:
        p.use_smooth = smooth
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    scene.collection.objects.link(ob)
    return ob


def uv_sphere(scene, name, location, radius, smooth=True):
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=48, v_segments=24, radius=radius)
    return _object_from_bmesh(scene, name, bm, smooth, location)


def ico_sphere(scene, name, location, radius):
    bm = bmesh.new()
    bmesh.ops.create_icosphere(bm, subdivisions=1, radius=radius)
    return _object_from_bmesh(scene, name, bm, False, location)


def box(scene, name, location, size, rotation_z=0.0):
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    bmesh.ops.transform(bm, matrix=Matrix.Diagonal(Vector(size)).to_4x4(), verts=bm.verts)
    ob = _object_from_bmesh(scene, name, bm, False, location)
    ob.rotation_euler = (0.0, 0.0, rotation_z)
    return ob


def cylinder(scene, name, location, radius, depth):
    bm = bmesh.new()
    bmesh.ops.create_cone(bm, cap_ends=True, segments=48, radius1=radius, radius2=radius,
                          depth=depth)
    ob = _object_from_bmesh(scene, name, bm, False, location)
    # smooth sides, flat caps: shade by face normal direction
    for p in ob.data.polygons:
        p.use_smooth = abs(p.normal.z) < 0.5
    return ob


def plane(scene, name, half_size):
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=half_size)
    return _object_from_bmesh(scene, name, bm, False, (0.0, 0.0, 0.0))


def bsdf_material(name, idname, color, **inputs):
    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    bsdf = nt.nodes.new(idname)
    bsdf.location = (-250, 0)
    key = "Base Color" if bsdf.type == "BSDF_PRINCIPLED" else "Color"
    bsdf.inputs[key].default_value = (*color, 1.0)
    for k, v in inputs.items():
        bsdf.inputs[k].default_value = v
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    mat.diffuse_color = (*color, 1.0)            # viewport colour
    return mat


def sunrise_world(strength=1.0, rotation_z=0.0):
    world = bpy.data.worlds.new("Sunrise")
    nt = world.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputWorld")
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = strength
    env = nt.nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(sunrise_path(), check_existing=True)
    nt.links.new(env.outputs["Color"], bg.inputs["Color"])
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    if rotation_z:
        coord = nt.nodes.new("ShaderNodeTexCoord")
        mapping = nt.nodes.new("ShaderNodeMapping")
        mapping.inputs["Rotation"].default_value = (0.0, 0.0, rotation_z)
        nt.links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        nt.links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    return world


def build_demo_scene(scene, width=480, height=270):
    """Fill ``scene`` with the demo: objects, materials, camera, world."""
    ground = plane(scene, "Ground", 15.0)
    ground.data.materials.append(bsdf_material("Ground", "ShaderNodeBsdfDiffuse",
                                               (0.55, 0.55, 0.5)))

    clay = bsdf_material("Terracotta", "ShaderNodeBsdfPrincipled", (0.7, 0.25, 0.12))
    cube = box(scene, "Cube", (-2.4, 0.9, 0.6), (1.2, 1.2, 1.2), rotation_z=0.5)
    cube.data.materials.append(clay)

    blue = bsdf_material("Blue", "ShaderNodeBsdfDiffuse", (0.1, 0.25, 0.7))
    uv_sphere(scene, "Ball", (-1.0, -1.1, 0.55), 0.55).data.materials.append(blue)

    yellow = bsdf_material("Yellow", "ShaderNodeBsdfDiffuse", (0.8, 0.65, 0.15))
    cylinder(scene, "Pillar", (2.9, 1.8, 0.9), 0.45, 1.8).data.materials.append(yellow)

    white = bsdf_material("White", "ShaderNodeBsdfDiffuse", (0.8, 0.8, 0.8))
    ico_sphere(scene, "Ico", (-3.4, -0.9, 0.4), 0.45).data.materials.append(white)

    chrome = bsdf_material("Chrome", "ShaderNodeBsdfGlossy", (0.9, 0.9, 0.9), Roughness=0.0)
    uv_sphere(scene, "Mirror", (0.4, 1.4, 1.0), 1.0).data.materials.append(chrome)

    glass = bsdf_material("Glass", "ShaderNodeBsdfGlass", (1.0, 1.0, 1.0), IOR=1.5,
                          Roughness=0.0)
    uv_sphere(scene, "Glass", (1.6, -0.9, 0.7), 0.7).data.materials.append(glass)

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = (0.0, -9.0, 3.2)
    cam.rotation_euler = (Vector((0.0, 0.0, 0.6)) - cam.location).to_track_quat(
        "-Z", "Y").to_euler()
    cam.data.lens = 36.0
    scene.camera = cam

    scene.world = sunrise_world()
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
    return scene


def new_demo_scene(width=480, height=270):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return build_demo_scene(bpy.context.scene, width, height)
