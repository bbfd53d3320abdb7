"""Everything a render needs, built once from SceneData: BVH, camera, world."""
from __future__ import annotations

import numpy as np

from .accel import Accel
from .camera import Camera
from .environment import Environment
from .scene_data import SceneData
from .settings import RenderSettings


class Cancelled(Exception):
    """Raised inside a batch when the user cancelled the render."""


class RenderContext:
    def __init__(self, scene: SceneData, settings: RenderSettings, cancel=None):
        self.settings = settings.validated()
        self.scene = scene
        self.accel = Accel(scene)
        self.camera = Camera(scene.camera)
        self.env = Environment(scene.environment)
        mats = scene.materials
        self.mat_kind = np.asarray(mats.kind, np.int64)
        self.mat_color = np.clip(np.nan_to_num(np.asarray(mats.color, np.float64)), 0.0, 1.0)
        self.mat_ior = np.asarray(mats.ior, np.float64)
        self.mat_ior = np.where(np.isfinite(self.mat_ior) & (self.mat_ior > 1e-3), self.mat_ior, 1.45)
        self.warnings = list(self.accel.warnings) + list(self.env.warnings)
        self.env_sampler = self.env.sampler("LUMINANCE")
        self._cancel = cancel

    def check_cancel(self):
        if self._cancel is not None and self._cancel():
            raise Cancelled()
