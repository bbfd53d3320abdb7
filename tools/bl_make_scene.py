"""Build the `make test-blender` scene with the Blender that will render it.

Run by a Blender (executable or bpy module) with the Planelight extension
enabled, so that ``scene.planelight`` exists:

    blender --background --python tools/bl_make_scene.py -- OUT.blend \
        [--seeds K] [--samples N] [--size W H] [--methods PATH,LIGHT]

Writes, next to OUT.blend:

- ``env.exr``: a procedural HDR environment (equirect, 128 x 64, linear):
  a sky gradient, a warm "sun" blob of peak ~40 and a cool patch, so any
  flip, rotation or missing importance sampling changes the picture;
- ``OUT.blend``: camera, diffuse ground and cube, a mirror sphere (Glossy
  BSDF, roughness 0), a glass sphere (Glass BSDF, IOR 1.5), world =
  Background(Environment Texture(//env.exr));
- ``OUT_<METHOD>_s<k>.blend`` for each method and k < K: the same scene
  with ``scene.planelight.method`` = METHOD and ``seed`` = k, to be
  rendered with ``blender -b FILE -E PLANELIGHT -o //out_ -F OPEN_EXR -f 1``.

The files are saved with the render engine set to Cycles on purpose: only
``-E PLANELIGHT`` on the command line selects Planelight, so a render that
did not go through Planelight cannot pass for one.  Output settings are
OPEN_EXR, 32-bit float, Standard view transform, no compositing.

Prints ``SCENE {json}`` (paths, settings, Blender version) as its last line.
"""
import json
import math
import os
import sys

import bpy
from mathutils import Vector

ENV_W, ENV_H = 128, 64


def _args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    if not argv:
        raise SystemExit("usage: blender -b --python bl_make_scene.py -- OUT.blend [options]")
    out = os.path.abspath(argv[0])
    opts = {"seeds": 4, "samples": 16, "size": (64, 48), "methods": ("PATH", "LIGHT")}
    i = 1
    while i < len(argv):
        a = argv[i]
        if a == "--seeds":
            opts["seeds"] = int(argv[i + 1]); i += 2
        elif a == "--samples":
            opts["samples"] = int(argv[i + 1]); i += 2
        elif a == "--size":
            opts["size"] = (int(argv[i + 1]), int(argv[i + 2])); i += 3
        elif a == "--methods":
            opts["methods"] = tuple(argv[i + 1].split(",")); i += 2
        else:
            raise SystemExit(f"unknown option {a}")
    return out, opts


def env_pixels():
    """Flat RGBA list, bottom row first (Blender's image.pixels order)."""
    px = []
    sun = Vector((0.6, -0.5, 0.62)).normalized()
    cool = Vector((-0.7, 0.6, 0.2)).normalized()
    for row in range(ENV_H):                       # row 0 = bottom = -Z
        theta = math.pi * (1.0 - (row + 0.5) / ENV_H)
        for col in range(ENV_W):
            u = (col + 0.5) / ENV_W
            phi = (0.5 - u) * 2.0 * math.pi
            d = Vector((math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                        math.cos(theta)))
            up = max(d.z, 0.0)
            r = 0.25 + 0.35 * up + 0.1 * u
            g = 0.3 + 0.45 * up
            b = 0.45 + 0.6 * up if d.z > 0 else 0.12 + 0.05 * u   # darker "ground" half
            s = max(d.dot(sun), 0.0) ** 64 * 40.0
            c = max(d.dot(cool), 0.0) ** 8 * 2.0
            px += [r + s, g + 0.8 * s, b + 0.5 * s + c, 1.0]
    return px


def make_env(folder):
    path = os.path.join(folder, "env.exr")
    img = bpy.data.images.new("env_build", ENV_W, ENV_H, alpha=True, float_buffer=True)
    img.pixels.foreach_set(env_pixels())
    img.filepath_raw = path
    img.file_format = "OPEN_EXR"
    img.save()
    bpy.data.images.remove(img)
    img = bpy.data.images.load(path)
    img.name = "env"
    img.colorspace_settings.name = "Linear Rec.709"
    img.filepath = "//env.exr"
    return img


def mesh_object(scene, name, verts, faces, location=(0, 0, 0), smooth=False):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    for p in me.polygons:
        p.use_smooth = smooth
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    scene.collection.objects.link(ob)
    return ob


def uv_sphere(scene, name, location, radius, seg=32, rings=16):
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
    return mesh_object(scene, name, verts, faces, location, smooth=True)


def box(scene, name, location, s):
    v = [(-s, -s, -s), (s, -s, -s), (s, s, -s), (-s, s, -s),
         (-s, -s, s), (s, -s, s), (s, s, s), (-s, s, s)]
    f = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return mesh_object(scene, name, v, f, location)


def material(name, idname, color, **inputs):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True                     # needed before Blender 5; a no-op after
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    bsdf = nt.nodes.new(idname)
    bsdf.inputs["Color"].default_value = (*color, 1.0)
    for k, v in inputs.items():
        bsdf.inputs[k].default_value = v
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    return mat


def assign(ob, mat):
    ob.data.materials.append(mat)


def build(folder, opts):
    # Start from an empty file without touching the preferences (the factory
    # settings operator would also disable the extension in a real Blender).
    for coll in (bpy.data.objects, bpy.data.meshes, bpy.data.materials, bpy.data.cameras,
                 bpy.data.lights, bpy.data.worlds, bpy.data.images):
        for block in list(coll):
            coll.remove(block)
    scene = bpy.context.scene
    r = scene.render
    r.resolution_x, r.resolution_y = opts["size"]
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.film_transparent = False
    r.use_compositing = False
    r.use_sequencer = False
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.image_settings.exr_codec = "ZIP"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.frame_start = scene.frame_end = scene.frame_current = 1

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = (0.0, -7.0, 2.6)
    cam.rotation_euler = (Vector((0, 0, 0.7)) - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = 32.0
    scene.camera = cam

    s = 6.0
    ground = mesh_object(scene, "Ground", [(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)],
                         [(0, 1, 2, 3)])
    assign(ground, material("Ground", "ShaderNodeBsdfDiffuse", (0.6, 0.6, 0.55)))
    cube = box(scene, "Cube", (-2.1, 0.6, 0.7), 0.7)
    cube.rotation_euler = (0.0, 0.0, 0.5)
    assign(cube, material("Red", "ShaderNodeBsdfDiffuse", (0.75, 0.2, 0.15)))
    mirror = uv_sphere(scene, "Mirror", (0.1, 0.9, 1.0), 1.0)
    assign(mirror, material("Mirror", "ShaderNodeBsdfGlossy", (0.9, 0.9, 0.9), Roughness=0.0))
    glass = uv_sphere(scene, "Glass", (2.0, -0.6, 0.8), 0.8)
    assign(glass, material("Glass", "ShaderNodeBsdfGlass", (1.0, 1.0, 1.0),
                           Roughness=0.0, IOR=1.5))

    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    nt = world.node_tree
    nt.nodes.clear()
    wout = nt.nodes.new("ShaderNodeOutputWorld")
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = 1.0
    tex = nt.nodes.new("ShaderNodeTexEnvironment")
    tex.image = make_env(folder)
    tex.interpolation = "Linear"
    nt.links.new(tex.outputs["Color"], bg.inputs["Color"])
    nt.links.new(bg.outputs[0], wout.inputs["Surface"])
    scene.world = world

    pl = scene.planelight
    pl.samples = opts["samples"]
    pl.max_bounces = 8
    pl.time_limit = 0.0
    pl.threads = 0
    r.engine = "CYCLES"                       # see the module docstring
    return scene


def main():
    out, opts = _args()
    folder = os.path.dirname(out)
    os.makedirs(folder, exist_ok=True)
    if not hasattr(bpy.types.Scene, "planelight"):
        raise SystemExit("scene.planelight is missing: the Planelight extension is not enabled")
    scene = build(folder, opts)
    pl = scene.planelight
    pl.method, pl.seed = "PATH", 0
    bpy.ops.wm.save_as_mainfile(filepath=out, compress=False)
    stem = os.path.splitext(out)[0]
    files = {}
    for method in opts["methods"]:
        for k in range(opts["seeds"]):
            pl.method, pl.seed = method, k
            path = f"{stem}_{method}_s{k}.blend"
            bpy.ops.wm.save_as_mainfile(filepath=path, compress=False, copy=True)
            files.setdefault(method, []).append(os.path.basename(path))
    info = {"blend": out, "variants": files, "samples": opts["samples"],
            "size": list(opts["size"]), "seeds": opts["seeds"],
            "blender": bpy.app.version_string, "python": sys.version.split()[0]}
    print("SCENE " + json.dumps(info), flush=True)


if __name__ == "__main__":
    main()
