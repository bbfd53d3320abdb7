"""Pinhole camera from Blender's own projection (DESIGN.md sec. 2 and 5).

Pixel coordinates are continuous, x in [0, W) left to right and y in [0, H)
bottom to top, matching ``CameraData`` and the film.  The image plane at
distance 1 from the pinhole maps ndc [-1, 1]^2 linearly, so a uniform jitter in
a pixel is uniform on the image plane: the box filter of width 1.
"""
from __future__ import annotations

import numpy as np

from .scene_data import CameraData, SceneError


class Camera:
    def __init__(self, data: CameraData):
        m = np.asarray(data.cam_to_world, np.float64)
        P = np.asarray(data.projection, np.float64)
        if not (np.isfinite(m).all() and np.isfinite(P).all()):
            raise SceneError("The camera matrix is not finite.")
        if abs(P[3, 2] + 1.0) > 1e-6 or abs(P[3, 3]) > 1e-9:
            raise SceneError("Only perspective (pinhole) cameras are supported.")
        self.width, self.height = int(data.width), int(data.height)
        if self.width < 1 or self.height < 1:
            raise SceneError("The render resolution is empty.")
        R = m[:3, :3]
        # Remove any scale so R is a rotation (columns: right, up, back).
        R = R / np.linalg.norm(R, axis=0, keepdims=True)
        self.R = R
        self.origin = m[:3, 3].copy()
        self.P = P
        # ndc = A @ (x, y) + b for a camera-space point (x, y, -1); invert it.
        self._A = P[:2, :2]
        self._b = P[:2, 3] - P[:2, 2]
        if abs(np.linalg.det(self._A)) < 1e-20:
            raise SceneError("The camera projection is degenerate.")
        self._Ainv = np.linalg.inv(self._A)
        # Area of one pixel on the image plane at distance 1.
        self.pixel_area = abs(4.0 / np.linalg.det(self._A)) / (self.width * self.height)
        self.forward = -R[:, 2]

    @property
    def num_pixels(self) -> int:
        return self.width * self.height

    def generate_rays(self, px: np.ndarray, py: np.ndarray):
        """World-space rays through continuous pixel coordinates."""
        ndc = np.stack([2.0 * px / self.width - 1.0, 2.0 * py / self.height - 1.0], axis=-1)
        xy = (ndc - self._b) @ self._Ainv.T
        d_cam = np.concatenate([xy, -np.ones((xy.shape[0], 1))], axis=1)
        d = d_cam @ self.R.T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(self.origin, d.shape)
        return np.ascontiguousarray(o), d

    def project(self, p: np.ndarray):
        """Project world points onto the film.

        Returns (pixel index y*W + x, inside mask, cos_theta of the camera
        axis with c->p, distance |p - c|, unit direction p -> c).
        """
        v = p - self.origin
        dist = np.linalg.norm(v, axis=1)
        safe = np.maximum(dist, 1e-30)
        pc = v @ self.R                     # camera space
        z = -pc[:, 2]                       # depth along the forward axis
        ok = z > 1e-9 * np.maximum(dist, 1e-30)
        zs = np.where(ok, z, 1.0)
        ndc = (pc[:, :2] / zs[:, None]) @ self._A.T + self._b
        fx = (ndc[:, 0] + 1.0) * 0.5 * self.width
        fy = (ndc[:, 1] + 1.0) * 0.5 * self.height
        ok &= (fx >= 0) & (fx < self.width) & (fy >= 0) & (fy < self.height)
        ix = np.clip(fx, 0, self.width - 1).astype(np.int64)
        iy = np.clip(fy, 0, self.height - 1).astype(np.int64)
        cos_theta = np.where(ok, z / safe, 0.0)
        to_cam = -v / safe[:, None]
        return iy * self.width + ix, ok, cos_theta, dist, to_cam
