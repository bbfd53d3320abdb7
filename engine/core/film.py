"""The film: float64 accumulators for camera samples and light-tracer splats.

The image is the sum of two unbiased estimates (DESIGN.md sec. 6):
camera samples averaged per pixel, and splats divided by the number of light
paths emitted (the N of sec. 5).  Rows run bottom to top.

Non-finite estimates are counted where they enter, never silently hidden: a
camera sample that is NaN or Inf is dropped (it adds nothing, but still counts
as a sample, like a path that found no light), and the light tracer drops its
non-finite splats before binning and passes their count to ``add_light``.
The final guard in ``image()`` counts the pixels that still end up non-finite
(overflow of finite sums).  ``warnings()`` turns the counts into a message for
the user; the renderer puts the counts in its stats.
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
        self.nonfinite_samples = 0       # camera samples that were NaN or Inf (dropped)
        self.nonfinite_splats = 0        # light splats that were NaN or Inf (dropped)

    def add_camera(self, pixels: np.ndarray, radiance: np.ndarray, passes: int = 1):
        """One camera sample per pixel, or with ``passes`` > 1 the sums of that
        many (the renderer's pass groups): (pixels, 4) rows, the fourth column
        the pixel's samples already dropped as non-finite."""
        r = radiance
        if passes > 1:
            self.nonfinite_samples += int(r[:, 3].sum())
            radiance = r[:, :3]
        bad = ~(np.isfinite(r[:, 0]) & np.isfinite(r[:, 1]) & np.isfinite(r[:, 2]))
        if bad.any():
            self.nonfinite_samples += int(bad.sum()) * passes
            radiance = np.where(bad[:, None], 0.0, radiance)
        n = len(pixels)
        if n and int(pixels[-1]) - int(pixels[0]) == n - 1 and (
                n < 3 or (np.diff(pixels) == 1).all()):
            # a batch is a run of consecutive pixels: slices, not a gather
            # and a scatter (the same sums, 10x cheaper in the parent)
            cut = slice(int(pixels[0]), int(pixels[0]) + n)
            self.camera_sum[cut] += radiance
            self.camera_count[cut] += passes
        else:
            self.camera_sum[pixels] += radiance
            self.camera_count[pixels] += passes

    def add_light(self, splats: np.ndarray, paths: int, nonfinite: int = 0, pixels=None):
        """``nonfinite``: splats of these paths the tracer dropped as NaN or Inf.
        ``pixels``: ``splats`` are the rows of these distinct pixels (the others
        add 0), else the whole image."""
        if pixels is None:
            self.light_sum += splats
        else:
            self.light_sum[pixels] += splats
        self.light_paths += int(paths)
        self.nonfinite_splats += int(nonfinite)

    def warnings(self) -> list:
        """Say how many estimates were NaN or Inf (each one is a bug somewhere)."""
        out = []
        if self.nonfinite_samples or self.nonfinite_splats:
            parts = []
            if self.nonfinite_samples:
                parts.append(f"{self.nonfinite_samples} of {int(self.camera_count.sum())} "
                             f"camera samples")
            if self.nonfinite_splats:
                parts.append(f"{self.nonfinite_splats} light-path splats")
            out.append(f"{' and '.join(parts)} were NaN or infinite and were dropped, so "
                       f"the image is too dark where they fell. This is a bug in the "
                       f"renderer or its input: please report it with the scene.")
        if self.nonfinite:
            out.append(f"{self.nonfinite} pixels were NaN or infinite and were set to black.")
        return out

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
