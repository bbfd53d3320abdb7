"""Install the built extension zip with Blender's own installer, render, uninstall.

The zip is ``dist/planelight-<version>.zip`` from ``tools/build_extension.py``
(the same as ``make extension``), built once per test session, and the scene
is rendered with both methods (PATH, LIGHT).  Everything
that touches Blender runs in a child process (this file, run as a script), so
the user directories can be pointed at a temporary folder *before* bpy is
imported and the pytest process's own bpy state is left alone.

In the child, the venv's own embreex / OpenEXR / Imath are hidden, so the
render can only work if Blender installed the wheels bundled in the zip (the
test checks where they were imported from).
"""
import json
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BUNDLED_MODULES = ("embreex", "OpenEXR", "Imath")
PKG_ID = "planelight"
METHODS = ("PATH", "LIGHT")


# ---------------------------------------------------------------------------
# pytest side

@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("dist")
    cmd = [sys.executable, os.path.join(REPO, "tools", "build_extension.py"),
           "--output-dir", str(out_dir)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    text = proc.stdout + proc.stderr
    if proc.returncode == 3:                # EXIT_DOWNLOAD_FAILED: wheels not cached, no network
        pytest.skip("extension zip cannot be built offline: downloading the bundled wheels "
                    "failed and wheels/ does not hold them yet:\n" + text[-2000:])
    assert proc.returncode == 0, "tools/build_extension.py failed:\n" + text[-4000:]
    zip_path = proc.stdout.strip().splitlines()[-1]
    assert os.path.isfile(zip_path), proc.stdout
    return zip_path


def test_install_render_uninstall(extension_zip, tmp_path):
    work = str(tmp_path)
    env = dict(os.environ)
    env["BLENDER_USER_RESOURCES"] = os.path.join(work, "user")
    env["BLENDER_USER_CONFIG"] = os.path.join(work, "user", "config")
    env.pop("PYTHONPATH", None)             # nothing from the repository leaks in
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), extension_zip, work],
                          capture_output=True, text=True, timeout=300, env=env, cwd=work)
    print(proc.stdout[-6000:])
    print(proc.stderr[-3000:], file=sys.stderr)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, \
        f"child failed (rc={proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    res = json.loads(lines[-1][len("RESULT "):])

    user = os.path.join(work, "user")
    # The bundled wheels were the ones used, from Blender's extension site-packages.
    for name in BUNDLED_MODULES:
        assert res["modules"][name].startswith(user), (name, res["modules"][name])
    assert res["enabled"] and res["engine_listed"]
    assert "embreex calls go to" in res["embree_summary"]
    # An EXR per method, written through Blender's output settings: finite,
    # not trivial, and the sky shows the world colour.
    for method in METHODS:
        one = res["renders"][method]
        assert not one["errors"], (method, one["errors"])
        assert one["exr_exists"], method
        assert one["exr_shape"][:2] == [res["height"], res["width"]], (method, one)
        assert one["finite"], method
        assert one["mean_rgb"] > 0.01 and one["std_rgb"] > 1e-3, (method, one)
        assert one["world_fraction_close"] > 0.2, (method, one)
    # Uninstalled cleanly.
    assert res["installed_dir_existed"] and not res["installed_dir_after"]
    assert not res["addon_after"]
    assert res["wheel_files_before"] > 0 and not res["wheel_files_after"], res


# ---------------------------------------------------------------------------
# child side: run as ``python test_install_zip.py <zip> <workdir>``

def _hide_venv_modules(allowed_root):
    """Only allow the bundled modules from under ``allowed_root``."""
    import importlib.abc
    import importlib.machinery

    class OnlyBundled(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name not in BUNDLED_MODULES:
                return None
            roots = [p for p in sys.path if os.path.abspath(p).startswith(allowed_root)]
            spec = importlib.machinery.PathFinder.find_spec(name, roots)
            if spec is None:
                raise ModuleNotFoundError(
                    f"{name}: only the copy bundled with the extension may be imported", name=name)
            return spec

    sys.meta_path.insert(0, OnlyBundled())


def _child(zip_path, work):
    import importlib
    user = os.environ["BLENDER_USER_RESOURCES"]
    _hide_venv_modules(user)

    import numpy as np
    import bpy

    res = {}
    prefs = bpy.context.preferences
    repo_index = next(i for i, r in enumerate(prefs.extensions.repos) if r.module == "user_default")
    repo_dir = prefs.extensions.repos[repo_index].directory
    assert os.path.abspath(repo_dir).startswith(user), repo_dir

    out = bpy.ops.extensions.package_install_files(
        repo="user_default", filepath=zip_path, enable_on_install=True)
    print("install:", out)
    assert out == {"FINISHED"}, out

    module = f"bl_ext.user_default.{PKG_ID}"
    pkg_dir = os.path.join(repo_dir, PKG_ID)
    res["installed_dir_existed"] = os.path.isdir(pkg_dir)
    res["enabled"] = module in prefs.addons
    res["engine_listed"] = "PLANELIGHT" in {
        getattr(e, "bl_idname", None) for e in bpy.types.RenderEngine.__subclasses__()}

    # A tiny scene: camera, a cube, a uniform world colour.
    scene = bpy.context.scene
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob)
    me = bpy.data.meshes.new("Cube")
    v = [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    f = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    me.from_pydata(v, [], f)
    me.update()
    cube = bpy.data.objects.new("Cube", me)
    scene.collection.objects.link(cube)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = (6.0, -6.0, 4.0)
    from mathutils import Vector
    cam.rotation_euler = (Vector((0, 0, 0)) - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    world = bpy.data.worlds.new("World")
    if world.node_tree is None:             # Blender < 5 (use_nodes is deprecated in 5.0)
        world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    world_rgb = (0.2, 0.4, 0.8)
    bg.inputs["Color"].default_value = (*world_rgb, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    scene.world = world

    r = scene.render
    r.engine = "PLANELIGHT"
    r.resolution_x, r.resolution_y, r.resolution_percentage = 64, 48, 100
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.use_file_extension = True
    scene.planelight.samples = 4
    scene.planelight.seed = 1
    res["width"], res["height"] = r.resolution_x, r.resolution_y
    res["renders"] = {}
    eng_name = f"{module}.engine.render_engine"
    for method in METHODS:
        scene.planelight.method = method
        r.filepath = os.path.join(work, f"render_{method}")
        out = bpy.ops.render.render(write_still=True)
        print(f"render {method}:", out)
        reports = list(getattr(sys.modules.get(eng_name), "LAST_REPORTS", []) or [])
        print("reports:", reports)
        one = {"errors": [str(x) for x in reports if "ERROR" in str(x)]}
        exr = r.filepath + ".exr"
        one["exr_exists"] = os.path.isfile(exr)
        if one["exr_exists"]:
            import OpenEXR
            with OpenEXR.File(exr) as f:
                ch = f.channels()
                print("EXR channels:", sorted(ch))
                if "RGBA" in ch or "RGB" in ch:
                    rgb = np.asarray(ch["RGBA" if "RGBA" in ch else "RGB"].pixels,
                                     np.float64)[..., :3]
                else:
                    rgb = np.stack([np.asarray(ch[c].pixels, np.float64)
                                    for c in ("R", "G", "B")], axis=-1)
            one["exr_shape"] = list(rgb.shape)
            one["finite"] = bool(np.isfinite(rgb).all())
            one["mean_rgb"] = float(np.nanmean(rgb))
            one["std_rgb"] = float(np.nanstd(rgb))
            close = np.all(np.abs(rgb - np.array(world_rgb)) < 0.05, axis=-1)
            one["world_fraction_close"] = float(close.mean())
        res["renders"][method] = one

    # The installed package's own Embree report (engine/core/embree_info.py).
    info_mod = importlib.import_module(f"{module}.engine.core.embree_info")
    res["embree_summary"] = info_mod.summary()
    print("embree_info:", res["embree_summary"])

    # Which bundled modules (and Embree libraries) were used.  The EXR was read
    # with the bundled OpenEXR: the venv's copy is hidden.
    import Imath  # noqa: F401
    res["modules"] = {n: getattr(sys.modules.get(n), "__file__", "") or "" for n in BUNDLED_MODULES}
    with open("/proc/self/maps") as fh:
        res["embree_maps"] = sorted({ln.split()[-1] for ln in fh
                                     if "libembree" in ln.lower()})
    print("modules:", res["modules"])
    print("Embree libraries mapped:", res["embree_maps"])
    site = os.path.join(os.path.dirname(repo_dir), ".local")

    def bundled_files():
        """Top-level entries of Blender's extension site-packages folder(s)."""
        found = []
        for root, dirs, _files in os.walk(site):
            if os.path.basename(root) == "site-packages":
                found += sorted(os.listdir(root))
                dirs[:] = []
        return found

    res["wheel_files_before"] = len(bundled_files())

    out = bpy.ops.extensions.package_uninstall(repo_index=repo_index, pkg_id=PKG_ID)
    print("uninstall:", out)
    res["installed_dir_after"] = os.path.exists(pkg_dir)
    res["addon_after"] = module in prefs.addons
    res["wheel_files_after"] = bundled_files()
    print("RESULT " + json.dumps(res))


if __name__ == "__main__":
    _child(os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2]))
