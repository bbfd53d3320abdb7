"""Build the `make test-blender` scene with the Blender that will render it.

Run by a Blender (executable or bpy module) with the Planelight extension
enabled, so that ``scene.planelight`` exists:

    blender --background --python tools/bl_make_scene.py -- OUT.blend \
        [--seeds K] [--samples N] [--size W H] [--methods PATH,LIGHT]

The scene is ``scenekit.recipes.blender_check`` (``scenekit/`` is found
beside this script, where ``tools/test_blender.sh`` copies it, or one folder
up, in the repository).  Writes, next to OUT.blend:

- ``env.exr``: a procedural HDR environment (``scenekit.maps.check_map``,
  equirect, 128 x 64, linear): a sky gradient, a warm "sun" blob of peak ~40
  and a cool patch, so any flip, rotation or missing importance sampling
  changes the picture;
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
import os
import sys

import bpy

# scenekit/ stands beside this script in test-blender's run folder, and one
# folder up in the repository.
_HERE = os.path.dirname(os.path.abspath(__file__))
for _p in (_HERE, os.path.dirname(_HERE)):
    if os.path.isfile(os.path.join(_p, "scenekit", "recipes.py")):
        sys.path.insert(0, _p)
        break
from scenekit import primitives, recipes  # noqa: E402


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


def build(folder, opts):
    # Start from an empty file without touching the preferences (the factory
    # settings operator would also disable the extension in a real Blender).
    scene = primitives.clear_file()
    primitives.set_resolution(scene, *opts["size"])
    primitives.linear_output(scene)
    r = scene.render
    r.use_compositing = False
    r.use_sequencer = False
    r.image_settings.exr_codec = "ZIP"
    scene.frame_start = scene.frame_end = scene.frame_current = 1
    recipes.blender_check(scene, folder)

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
