"""Which Embree library embreex really uses, and known-answer queries through it.

Each scenario runs in a child process (this file run as a script) so that the
import order is under control and pytest's own process never loads bpy:

- ``embreex``: embreex alone (the core tests, the bench);
- ``embreex_then_bpy`` / ``bpy_then_embreex``: both orders under the bpy module;
- ``blender_executable``: bpy, then Blender's ``libembree4`` put in the global
  symbol scope (``RTLD_GLOBAL``) before embreex is imported, which is what a
  real Blender executable that links Embree does.  There embreex's calls are
  expected to go to Blender's Embree, and ``engine.core.embree_info`` must say so.

The child prints ``engine.core.embree_info.report()`` and runs a unit quad through
embreex: hits with known t, u, v and primID, misses, occlusion with and
without a blocker within tmax.  The parent checks the report against the
dynamic linker's own account (``LD_DEBUG=bindings``).
"""
import glob
import importlib.util
import json
import os
import re
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HAVE_BPY = importlib.util.find_spec("bpy") is not None
TOL = 1e-5

SCENARIOS = ["embreex", "embreex_then_bpy", "bpy_then_embreex", "blender_executable"]

# (origin, direction, primID, t, u, v) on the unit quad z = 0, triangles
# (0,1,2) and (0,2,3) of (0,0,0) (1,0,0) (1,1,0) (0,1,0).
HITS = [
    ((0.75, 0.25, 1.0), (0.0, 0.0, -1.0), 0, 1.0, 0.5, 0.25),
    ((0.25, 0.75, 2.0), (0.0, 0.0, -1.0), 1, 2.0, 0.25, 0.5),
    ((0.3, 0.2, -1.0), (0.0, 0.0, 1.0), 0, 1.0, 0.1, 0.2),          # from behind
    ((0.0, 0.25, 1.0), (0.6, 0.0, -0.8), 0, 1.25, 0.5, 0.25),       # oblique, unit dir
]
MISSES = [
    ((2.0, 2.0, 1.0), (0.0, 0.0, -1.0)),                            # beside the quad
    ((0.5, 0.5, 1.0), (0.0, 0.0, 1.0)),                             # pointing away
    ((-1.0, 0.5, 0.5), (1.0, 0.0, 0.0)),                            # parallel, above
]
# (origin, direction, tmax, occluded)
OCCLUSION = [
    ((0.75, 0.25, 1.0), (0.0, 0.0, -1.0), 2.0, True),
    ((0.75, 0.25, 1.0), (0.0, 0.0, -1.0), 0.5, False),              # blocker beyond tmax
    ((2.0, 2.0, 1.0), (0.0, 0.0, -1.0), 10.0, False),
]


# ---------------------------------------------------------------------------
# parent side

_BIND = re.compile(r"binding file (\S+) \[\d+\] to (\S+) \[\d+\]: normal symbol `(rtc\w+)'")


def _linker_bindings(ld_files):
    """{(embreex module basename, symbol): real path of the target library}."""
    out = {}
    for fn in ld_files:
        with open(fn, errors="replace") as fh:
            for line in fh:
                m = _BIND.search(line)
                if not m:
                    continue
                src = os.path.realpath(m.group(1))          # embreex's extension modules only
                if os.path.basename(os.path.dirname(src)) == "embreex":
                    mod = os.path.basename(src).split(".")[0]
                    out[(mod, m.group(3))] = os.path.realpath(m.group(2))
    return out


def _run_child(scenario, tmp_path):
    env = dict(os.environ)
    env["LD_DEBUG"] = "bindings"
    env["LD_DEBUG_OUTPUT"] = str(tmp_path / "ld")
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), scenario],
                          capture_output=True, text=True, timeout=120, env=env)
    print(proc.stdout)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, \
        f"{scenario}: child failed (rc={proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return json.loads(lines[-1][len("RESULT "):]), glob.glob(str(tmp_path / "ld.*"))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/maps (Linux)")
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_embree_library(scenario, tmp_path):
    if scenario != "embreex" and not HAVE_BPY:
        pytest.skip("bpy module not installed")
    res, ld_files = _run_child(scenario, tmp_path)

    for stage in res["stages"]:
        rep = stage["report"]
        print(f"[{scenario} / {stage['name']}] {stage['summary']}")
        libs = [x["path"] for x in rep["libraries"]]
        assert rep["embreex_own"], f"embreex's own Embree is not mapped: {libs}"
        assert all(x["version"] for x in rep["libraries"]), rep["libraries"]
        # Known answers through whatever Embree embreex is bound to.
        assert stage["checks"]["ok"], stage["checks"]
        expect_foreign = scenario == "blender_executable"
        assert rep["foreign_embree"] == expect_foreign, rep
        if scenario != "embreex" and stage["name"] != "before bpy":
            assert len(libs) == 2, f"expected Blender's and embreex's Embree: {libs}"

    # embree_info's reading of the GOT agrees with the dynamic linker.
    linker = _linker_bindings(ld_files)
    assert linker, "LD_DEBUG=bindings gave no embreex bindings"
    final = res["stages"][-1]["report"]["embreex_bindings"]
    compared = 0
    for key, target in final.items():
        mod, sym = key.split(":")
        got = linker.get((mod.split(".")[-1], sym))
        if got is not None:
            assert target and os.path.realpath(target) == got, (key, target, got)
            compared += 1
    assert compared >= 3, (final, sorted(linker))
    own = res["stages"][-1]["report"]["embreex_own"][0]
    if scenario == "blender_executable":
        assert all(t != own for t in linker.values()), linker
    else:
        assert all(t == own for t in linker.values()), linker


def test_loaded_embree_libraries_in_process():
    """The in-process API: a list of paths, embreex's copy once it is imported."""
    from engine.core import embree_info
    embree_info.embreex_bindings()                    # imports embreex
    libs = embree_info.loaded_embree_libraries()
    assert isinstance(libs, list)
    if sys.platform.startswith("linux"):
        assert any("embreex" in p for p in libs), libs
        print(embree_info.summary())


# ---------------------------------------------------------------------------
# child side: ``python test_embree_library.py <scenario>``

def _known_answer_checks():
    import numpy as np
    from embreex import mesh_construction, rtcore_scene

    scene = rtcore_scene.EmbreeScene()
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    mesh_construction.TriangleMesh(scene, V, F)
    f32 = lambda a: np.ascontiguousarray(np.array(a, np.float32))  # noqa: E731
    failures = []

    r = scene.run(f32([h[0] for h in HITS]), f32([h[1] for h in HITS]), output=True)
    for k, (_o, _d, prim, t, u, v) in enumerate(HITS):
        got = (int(r["primID"][k]), float(r["tfar"][k]), float(r["u"][k]), float(r["v"][k]))
        if got[0] != prim or max(abs(got[1] - t), abs(got[2] - u), abs(got[3] - v)) > TOL:
            failures.append(f"hit {k}: got {got}, want {(prim, t, u, v)}")
    r = scene.run(f32([m[0] for m in MISSES]), f32([m[1] for m in MISSES]), output=True)
    for k in range(len(MISSES)):
        if int(r["primID"][k]) != -1:
            failures.append(f"miss {k}: got primID {int(r['primID'][k])}")
    occ = scene.run(f32([c[0] for c in OCCLUSION]), f32([c[1] for c in OCCLUSION]),
                    dists=f32([c[2] for c in OCCLUSION]), query="OCCLUDED")
    for k, c in enumerate(OCCLUSION):
        if (int(occ[k]) != -1) != c[3]:
            failures.append(f"occlusion {k}: got {int(occ[k])}, want occluded={c[3]}")
    return {"ok": not failures, "failures": failures,
            "n": len(HITS) + len(MISSES) + len(OCCLUSION)}


def _stage(name):
    from engine.core import embree_info
    checks = _known_answer_checks()
    rep = embree_info.report()
    return {"name": name, "checks": checks, "report": rep, "summary": embree_info.summary(rep)}


def _child(scenario):
    import ctypes
    sys.path.insert(0, REPO)
    stages = []
    if scenario == "embreex":
        stages.append(_stage("embreex only"))
    elif scenario == "embreex_then_bpy":
        stages.append(_stage("before bpy"))
        import bpy  # noqa: F401
        stages.append(_stage("after bpy"))
    elif scenario in ("bpy_then_embreex", "blender_executable"):
        import bpy  # noqa: F401
        if scenario == "blender_executable":
            from engine.core import embree_info
            blender_lib = [p for p in embree_info.loaded_embree_libraries() if "embreex" not in p]
            assert blender_lib, "bpy did not load an Embree library"
            ctypes.CDLL(blender_lib[0], mode=os.RTLD_GLOBAL | os.RTLD_NOW)
        stages.append(_stage("embreex after bpy"))
    else:
        raise SystemExit(f"unknown scenario {scenario}")
    print("RESULT " + json.dumps({"scenario": scenario, "stages": stages}))


if __name__ == "__main__":
    _child(sys.argv[1])
