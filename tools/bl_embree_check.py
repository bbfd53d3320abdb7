"""Inside a real Blender: which Embree does the installed Planelight use?

    blender --background --python tools/bl_embree_check.py [-- --render]

Imports ``engine.core.embree_info`` from the *installed* extension (the package
Blender imported as ``bl_ext.<repo>.planelight`` when it enabled it; the
repository is not on sys.path), prints its report (libraries mapped, their
versions, where embreex's ``rtc*`` calls are bound) and runs its known-answer
ray queries.  With ``--render`` it also renders a one-triangle scene with
PLANELIGHT in this process (an end-to-end call through the same bindings).

Last line: ``EMBREE {json}``.  Exit status 1 if the extension is not enabled
or a known-answer check fails.
"""
import importlib
import json
import os
import sys
import traceback

import bpy


def installed_package():
    for name in sorted(bpy.context.preferences.addons.keys()):
        if name.startswith("bl_ext.") and name.endswith(".planelight"):
            return name
    return None


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    out = {"blender": bpy.app.version_string, "python": sys.version.split()[0]}
    pkg = installed_package()
    out["package"] = pkg
    if pkg is None:
        out["error"] = "Planelight extension not enabled"
        print("EMBREE " + json.dumps(out), flush=True)
        sys.exit(1)
    info = importlib.import_module(pkg + ".engine.core.embree_info")
    out["embree_info_file"] = info.__file__
    out["pid"] = os.getpid()       # the linker log of this process (render workers write their own)
    import numpy
    out["numpy"] = numpy.__version__
    try:
        out["checks"] = info.known_answer_checks()
    except Exception as err:                      # keep the report, fail below
        out["checks"] = {"ok": False, "failures": [traceback.format_exc()], "error": repr(err)}
    rep = info.report()
    out["report"] = rep
    out["summary"] = info.summary(rep)
    import embreex
    out["embreex_file"] = embreex.__file__
    if "--render" in argv:
        out["render"] = tiny_render()
    print(out["summary"], flush=True)
    print("EMBREE " + json.dumps(out), flush=True)
    if not out["checks"]["ok"] or (out.get("render") and not out["render"]["ok"]):
        sys.exit(1)


def tiny_render():
    """One big triangle filling the view centre, uniform grey world."""
    import numpy as np
    scene = bpy.context.scene
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob)
    me = bpy.data.meshes.new("Tri")
    me.from_pydata([(-5, -5, 0), (5, -5, 0), (0, 5, 0)], [], [(0, 1, 2)])
    ob = bpy.data.objects.new("Tri", me)
    scene.collection.objects.link(ob)
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    cam.location = (0, 0, 5)
    scene.collection.objects.link(cam)
    scene.camera = cam
    world = bpy.data.worlds.new("W")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.5, 0.5, 0.5, 1)
    scene.world = world
    scene.render.engine = "PLANELIGHT"
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.render.resolution_percentage = 100
    scene.planelight.samples = 64
    bpy.ops.render.render()
    path = bpy.app.tempdir + "embree_check.exr"
    scene.render.image_settings.file_format = "OPEN_EXR"
    bpy.data.images["Render Result"].save_render(path, scene=scene)
    img = bpy.data.images.load(path)
    px = np.array(img.pixels[:], np.float32).reshape(16, 16, 4)
    c = px[4:12, 4:12, :3].mean()
    # default grey (albedo 0.8) diffuse plane under a uniform 0.5 sky: 0.4; the
    # 64-pixel mean at 64 samples is within about 0.01 of it (256 samples: 0.3997)
    return {"ok": bool(np.isfinite(px).all() and abs(c - 0.4) < 0.03), "centre": float(c),
            "expected": 0.4}


if __name__ == "__main__":
    try:
        main()
    except SystemExit:
        raise
    except Exception:
        traceback.print_exc()
        sys.exit(1)
