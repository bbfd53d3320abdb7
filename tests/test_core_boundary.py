"""The bpy-free core is a package of its own (issue 11): ``engine/core/``.

Two checks, each with a variant that must fail:

- statically, no module of ``engine/core`` imports ``bpy``, ``gpu``,
  ``bpy_extras`` or ``mathutils``, nor reaches outside its package with a
  ``from ..`` import (the Blender side lives beside it, in ``engine/``);
- in a fresh Python where importing ``bpy`` raises, every module of the core
  loads under the top-level name ``planelight_core`` (as a worker loads it),
  so relative imports work outside the extension too.
"""
import ast
import os
import subprocess
import sys
import textwrap

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
CORE = os.path.join(os.path.dirname(HERE), "engine", "core")
BLENDER_ONLY = ("bpy", "gpu", "bpy_extras", "mathutils", "gpu_extras")


def core_modules():
    return sorted(f[:-3] for f in os.listdir(CORE) if f.endswith(".py") and f != "__init__.py")


def boundary_violations(source, name="<src>"):
    """Imports in ``source`` that a bpy-free core may not make."""
    bad = []
    for node in ast.walk(ast.parse(source, name)):
        if isinstance(node, ast.Import):
            bad += [a.name for a in node.names if a.name.split(".")[0] in BLENDER_ONLY]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and (node.module or "").split(".")[0] in BLENDER_ONLY:
                bad.append(node.module)
            elif node.level > 1:
                bad.append("." * node.level + (node.module or ""))
    return bad


def test_core_modules_import_nothing_of_blender():
    mods = core_modules()
    assert {"renderer", "workers", "worker_main", "accel", "bidir"} <= set(mods)
    for m in mods:
        with open(os.path.join(CORE, m + ".py")) as f:
            assert boundary_violations(f.read(), m) == [], m


@pytest.mark.parametrize("src", ["import bpy", "import gpu.types", "from mathutils import Vector",
                                 "def f():\n    from bpy_extras import view3d_utils",
                                 "from ..export import export_scene"])
def test_checker_catches_a_blender_import(src):
    assert boundary_violations(src) != []


def test_checker_passes_the_core_own_imports():
    assert boundary_violations("import numpy as np\nfrom .accel import Accel\nfrom . import bsdf") == []


LOAD_ALL = textwrap.dedent("""
    import importlib, importlib.abc, importlib.util, os, sys
    class NoBlender(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {blocked!r}:
                raise ImportError("bpy-free core imported " + name)
    sys.meta_path.insert(0, NoBlender())
    core = {core!r}
    spec = importlib.util.spec_from_file_location(
        "planelight_core", os.path.join(core, "__init__.py"), submodule_search_locations=[core])
    pkg = importlib.util.module_from_spec(spec)
    sys.modules["planelight_core"] = pkg
    spec.loader.exec_module(pkg)
    for m in {mods!r}:
        importlib.import_module("planelight_core." + m)
    assert not any(n.split(".")[0] in {blocked!r} for n in sys.modules)
    assert "engine" not in sys.modules
    print("loaded", len({mods!r}))
""")


def _load_all(core, mods):
    code = LOAD_ALL.format(blocked=BLENDER_ONLY, core=core, mods=mods)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd="/", timeout=300)


def test_core_loads_as_its_own_package_without_bpy():
    mods = core_modules()
    r = _load_all(CORE, mods)
    assert r.returncode == 0, r.stderr
    assert f"loaded {len(mods)}" in r.stdout


def test_loader_fails_on_a_core_that_imports_bpy(tmp_path):
    """The wrong variant: a copy of the core where one module imports bpy."""
    import shutil
    copy = tmp_path / "core"
    shutil.copytree(CORE, copy)
    target = copy / "film.py"
    target.write_text(target.read_text() + "\nimport bpy\n")
    r = _load_all(str(copy), core_modules())
    assert r.returncode != 0 and "bpy-free core imported bpy" in r.stderr
