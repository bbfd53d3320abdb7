"""The film: float64 accumulators for camera samples and light-tracer splats.

The image is the sum of two unbiased estimates (DESIGN.md sec. 6):
camera samples averaged per pixel, and splats divided by the number of light
paths emitted (the N of sec. 5).  Rows run bottom to top.
"""
from __future__ import annotations

import numpy as np


class Film:
    def __init__(self, width: int, height: int):
        self.width, self.height = width, height
        n = width * height
        self.camera_sum = np.zeros((n, 3))
        self.camera_count = np.zeros(n)
        self.light_sum = np.zeros((n, 3))
        self.light_paths = 0
        self.overflowed = False          # some pixel beyond float32: clipped on output
        self.nonfinite = 0               # pixels whose estimate was NaN or Inf

    def add_camera(self, pixels: np.ndarray, radiance: np.ndarray):
        self.camera_sum[pixels] += radiance
        self.camera_count[pixels] += 1

    def add_light(self, splats: np.ndarray, paths: int):
        self.light_sum += splats
        self.light_paths += int(paths)

    def image(self) -> np.ndarray:
        img = self.camera_sum / np.maximum(self.camera_count, 1)[:, None]
        if self.light_paths:
            img = img + self.light_sum / self.light_paths
        bad = ~np.isfinite(img).all(axis=1)
        self.nonfinite = int(bad.sum())      # reported in the stats, then zeroed for display
        img = np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0)
        top = float(np.finfo(np.float32).max)
        if (np.abs(img) > top).any():
            self.overflowed = True
            img = np.clip(img, -top, top)
        return img.reshape(self.height, self.width, 3).astype(np.float32)
