"""Everything a render needs, built once from SceneData: BVH, camera, world.

Building can take seconds on big inputs (the Embree BVH of millions of
triangles, the tables of a 4k map), so Esc is polled between the stages.
"""
from __future__ import annotations

import numpy as np

from .accel import Accel
from .camera import Camera
from .environment import Environment, sample_uniform_sphere
from .lights import LightSet, Sun
from .scene_data import GLOSSY, SceneData
from .settings import RenderSettings


class Cancelled(Exception):
    """Raised when the user cancelled the render."""


class RenderContext:
    def __init__(self, scene: SceneData, settings: RenderSettings, cancel=None, accel=None):
        """accel: an ``Accel`` already built from this scene's triangles (the
        viewport keeps one across restarts that do not change geometry)."""
        self._cancel = cancel
        self.settings = settings.validated()
        self.scene = scene
        self.check_cancel()
        self.camera = Camera(scene.camera)
        self.accel = accel if accel is not None else Accel(scene)
        self.check_cancel()
        self.accel.commit()                  # the BVH build, which holds the GIL
        self.check_cancel()
        self.env = Environment(scene.environment)
        self.check_cancel()
        mats = scene.materials
        self.mat_kind = np.asarray(mats.kind, np.int64)
        self.mat_color = np.clip(np.nan_to_num(np.asarray(mats.color, np.float64)), 0.0, 1.0)
        self.mat_ior = np.asarray(mats.ior, np.float64)
        self.mat_ior = np.where(np.isfinite(self.mat_ior) & (self.mat_ior > 1e-3), self.mat_ior, 1.45)
        rough = np.nan_to_num(mats.roughness_or_zero(), nan=0.0)
        # GGX alpha = roughness^2 (Blender), kept away from 0 where a delta lobe takes over.
        self.mat_alpha = np.clip(rough, 0.0, 1.0) ** 2
        self.mat_alpha = np.where(self.mat_kind == GLOSSY, np.maximum(self.mat_alpha, 1e-4), self.mat_alpha)
        self.warnings = list(self.accel.warnings) + list(self.env.warnings)
        from .texture import Texture
        self.textures = [Texture(t) for t in getattr(scene, "textures", []) or []]
        tex = mats.texture if mats.texture is not None else np.full(len(self.mat_kind), -1)
        tex = np.asarray(tex, np.int64)
        self.mat_texture = np.where((tex >= 0) & (tex < len(self.textures)), tex, -1)
        self.env_sampler = self.env.sampler("LUMINANCE")
        self.suns = [Sun(d) for d in getattr(scene, "suns", [])]
        for sun in self.suns:
            self.warnings += sun.warnings
        if any(s.power() > 0 for s in self.suns):       # the suns light the scene
            self.warnings = [w for w in self.warnings if not w.startswith("The environment is black")]
        self.lights = LightSet(self.env, self.env_sampler, self.suns)
        # Test hook (tests/test_glass_split.py): a deliberately wrong Fresnel
        # split in this context's camera paths (bsdf.sample3's ``split_flaw``).
        self.split_flaw = None
        self.check_cancel()
        inside = self._camera_enclosed()
        if inside is not None:
            self.warnings.append(f"The camera is inside object '{inside}': every ray from it "
                                 "hits that object's back faces, so no light can reach it.")

    def check_cancel(self):
        if self._cancel is not None and self._cancel():
            raise Cancelled()

    def _camera_enclosed(self, n=64):
        """Name of the object around the camera, if all camera-centred rays hit its back faces."""
        if not self.accel.num_prims:
            return None
        d = sample_uniform_sphere(*np.random.default_rng(0).random((2, n)))
        o = np.broadcast_to(self.camera.origin, d.shape)
        h = self.accel.intersect(o, d)
        if not h.hit.all():
            return None
        ng = self.accel.ng.take(h.prim, axis=0)
        obj = self.accel.object_id[h.prim]
        if (np.einsum("ij,ij->i", d, ng) > 0).all() and (obj == obj[0]).all():
            names = self.scene.object_names
            k = int(obj[0])
            return names[k] if k < len(names) else str(k)
        return None
