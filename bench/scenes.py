"""The benchmark scene suite, built from code with bpy (issue 4).

Every scene is made from nothing (``scenekit.recipes.BENCH``): meshes from
vertex lists, node materials, and a world that is either a plain color, a
procedural equirectangular HDR map written with OpenEXR into a cache folder
(``scenekit.maps``), or one of the CC0 maps Blender ships in
``datafiles/studiolights/world``.  Nothing is downloaded.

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

import os
import sys
from dataclasses import dataclass

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

import bpy  # noqa: E402

from scenekit import primitives, recipes  # noqa: E402


@dataclass(frozen=True)
class SceneSpec:
    name: str
    breaks: str          # the one-line statement: which method it is meant to break
    caustics: bool       # True: reference by LIGHT (unless ``reference``), no Cycles reference
    reference: str = ""  # reference method if not the default (LIGHT / PATH)


SUITE = [
    SceneSpec("furnace", "nothing should break: known answer (0.8 on the sphere, 1 elsewhere); "
              "any bias or lost energy shows as a plateau", False),
    SceneSpec("sky_sun", "baseline (diffuse objects, sky + sun ~1e3): every method converges; "
              "measures plain speed", False),
    SceneSpec("caustic", "glass ball focusing a small bright sun on a plate (E D S S L): "
              "breaks PATH", True, "VCM"),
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
    SceneSpec("caustic_glass", "the caustic scene with a second glass ball in front of the "
              "caustic, a 3x magnifier (E S D S L): no connection reaches it; breaks every "
              "method but VCM", True, "VCM"),
    SceneSpec("textured", "sunrise.exr and a Sun lamp (2 deg) over image-textured surfaces "
              "and a rough GGX metal sphere (glossy vertices): per-hit texel lookups, the "
              "world/sun photon split and glossy connections cost every method", False),
    SceneSpec("sky_sun_lamp", "sky_sun with its sun as a real Sun lamp (3 deg, same direction "
              "and irradiance) and the sky as the HDRI: the world/sun light choice and "
              "photon split", False),
]
SPECS = {s.name: s for s in SUITE}
NAMES = [s.name for s in SUITE]


def build(name: str, width: int = 160, height: int = 120):
    """Reset Blender to an empty file and build scene ``name`` as the current scene."""
    if name not in SPECS:
        raise KeyError(f"unknown bench scene {name!r}; expected one of {NAMES}")
    scene = primitives.new_scene(width, height)
    recipes.BENCH[name](scene)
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
