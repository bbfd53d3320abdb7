"""Pinhole and orthographic cameras from Blender's own projection (DESIGN.md sec. 2 and 5).

Pixel coordinates are continuous, x in [0, W) left to right and y in [0, H)
bottom to top, matching ``CameraData`` and the film.  The image plane at
distance 1 from the pinhole maps ndc [-1, 1]^2 linearly, so a uniform jitter in
a pixel is uniform on the image plane: the box filter of width 1.

Orthographic projections (last row (0, 0, 0, 1): an orthographic camera, or
an orthographic 3D viewport) map camera-space x, y linearly to ndc.  Their
rays are parallel, along the direction that keeps ndc.xy fixed, and start on
the near clipping plane of the projection (ndc z = -1), as Blender's own
``view3d_utils.region_2d_to_origin_3d`` places them: an orthographic
viewport's near plane lies behind the view point, and so do its rays.
"""
from __future__ import annotations

import numpy as np

from .scene_data import CameraData, SceneError
from .smallmat import inverse


class Camera:
    def __init__(self, data: CameraData):
        m = np.asarray(data.cam_to_world, np.float64)
        P = np.asarray(data.projection, np.float64)
        if not (np.isfinite(m).all() and np.isfinite(P).all()):
            raise SceneError("The camera matrix is not finite.")
        perspective = abs(P[3, 2] + 1.0) <= 1e-6 and abs(P[3, 3]) <= 1e-9
        ortho = np.abs(P[3, :3]).max() <= 1e-9 and abs(P[3, 3] - 1.0) <= 1e-6
        if not (perspective or ortho):
            raise SceneError("Only perspective (pinhole) and orthographic projections "
                             "are supported.")
        self.orthographic = bool(ortho)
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
        self._Ainv = inverse(self._A)       # (not np.linalg.inv: smallmat.py)
        # Area of one pixel on the image plane at distance 1.
        self.pixel_area = abs(4.0 / np.linalg.det(self._A)) / (self.width * self.height)
        self.forward = -R[:, 2]
        if self.orthographic:
            if abs(P[2, 2]) < 1e-30:
                raise SceneError("The orthographic projection has no depth range.")
            # Near plane z (camera space) where ndc z = -1; rays run along d_cam,
            # the direction in which ndc.xy stays fixed (d_cam z = -1).
            self._z_near = (-1.0 - P[2, 3]) / P[2, 2]
            d = np.append(self._Ainv @ P[:2, 2], -1.0)
            d_world = R @ (d / np.linalg.norm(d))
            self.ray_dir = d_world / np.linalg.norm(d_world)
            self._dz = float((self.ray_dir @ R)[2])        # camera-space z of the unit ray
            # Area of one pixel in world units, perpendicular to the rays.
            self.pixel_area = (abs(4.0 / np.linalg.det(self._A)) / (self.width * self.height)
                               * abs(self._dz))

    @property
    def num_pixels(self) -> int:
        return self.width * self.height

    def generate_rays(self, px: np.ndarray, py: np.ndarray):
        """World-space rays through continuous pixel coordinates."""
        ndc = np.stack([2.0 * px / self.width - 1.0, 2.0 * py / self.height - 1.0], axis=-1)
        if self.orthographic:
            zn = self._z_near
            xy = (ndc - self.P[:2, 3] - self.P[:2, 2] * zn) @ self._Ainv.T
            o_cam = np.concatenate([xy, np.full((xy.shape[0], 1), zn)], axis=1)
            o = o_cam @ self.R.T + self.origin
            d = np.broadcast_to(self.ray_dir, o.shape)
            return np.ascontiguousarray(o), np.ascontiguousarray(d)
        xy = (ndc - self._b) @ self._Ainv.T
        d_cam = np.concatenate([xy, -np.ones((xy.shape[0], 1))], axis=1)
        d = d_cam @ self.R.T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(self.origin, d.shape)
        return np.ascontiguousarray(o), d

    def generate_rays3(self, px: np.ndarray, py: np.ndarray):
        """``generate_rays`` as lanes: origins (3,) float64 (pinhole: shared)
        or (3, n) float64 (orthographic), unit directions (3, n) float32."""
        if self.orthographic:
            o, d = self.generate_rays(px, py)
            return np.ascontiguousarray(o.T), np.ascontiguousarray(d.T, np.float32)
        # camera-space (x, y, -1) through ndc, then the rotation, in float64
        # (pixel coordinates of big images need it), normalised in float32
        A = self._Ainv
        nx = px * (2.0 / self.width) - (1.0 + self._b[0])
        ny = py * (2.0 / self.height) - (1.0 + self._b[1])
        x = A[0, 0] * nx + A[0, 1] * ny
        y = A[1, 0] * nx + A[1, 1] * ny
        R = self.R
        d = np.empty((3, len(px)), np.float32)
        for k in range(3):
            d[k] = R[k, 0] * x + R[k, 1] * y - R[k, 2]
        ln = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        d /= ln
        return self.origin.copy(), d

    def project(self, p: np.ndarray):
        """Project world points onto the film.

        Returns (pixel index y*W + x, inside mask, cos_theta of the camera
        axis with c->p, distance |p - c|, unit direction p -> c).  For an
        orthographic camera: cos_theta 1, the distance from p back to the
        near plane along the rays, and the direction -ray_dir.
        """
        if self.orthographic:
            return self._project_ortho(p)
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

    def project3(self, p: np.ndarray):
        """``project`` for lanes: p (3, n) float64.  Returns (pixel index,
        inside mask, cos_theta (float64), distance (float64), unit direction
        p -> camera (3, n) float32); the same pixels as ``project``."""
        if self.orthographic:
            pix, ok, cos_t, dist, to_cam = self._project_ortho(np.ascontiguousarray(p.T))
            return pix, ok, cos_t, dist, np.ascontiguousarray(to_cam.T, np.float32)
        o = self.origin
        R = self.R
        vx, vy, vz = p[0] - o[0], p[1] - o[1], p[2] - o[2]
        dist = vx * vx
        dist += vy * vy
        dist += vz * vz
        np.sqrt(dist, out=dist)
        # camera space: pc = R^T v
        x = R[0, 0] * vx + R[1, 0] * vy
        x += R[2, 0] * vz
        y = R[0, 1] * vx + R[1, 1] * vy
        y += R[2, 1] * vz
        z = R[0, 2] * vx + R[1, 2] * vy
        z += R[2, 2] * vz
        np.negative(z, out=z)                 # depth along the forward axis
        ok = z > 1e-9 * np.maximum(dist, 1e-30)
        zs = z * ok                           # z, and 1 where not ok (products, not
        zs += ~ok                             # np.where: see bsdf._sign3)
        x /= zs
        y /= zs
        A, b = self._A, self._b
        fx = A[0, 0] * x + A[0, 1] * y
        fx += b[0] + 1.0
        fx *= 0.5 * self.width
        fy = A[1, 0] * x + A[1, 1] * y
        fy += b[1] + 1.0
        fy *= 0.5 * self.height
        ok &= (fx >= 0) & (fx < self.width) & (fy >= 0) & (fy < self.height)
        ix = np.clip(fx, 0, self.width - 1).astype(np.int64)
        iy = np.clip(fy, 0, self.height - 1).astype(np.int64)
        safe = np.maximum(dist, 1e-30)
        cos_theta = z / safe
        cos_theta *= ok
        inv = -1.0 / safe
        to_cam = np.empty((3, len(dist)), np.float32)
        np.multiply(vx, inv, out=to_cam[0], casting="unsafe")
        np.multiply(vy, inv, out=to_cam[1], casting="unsafe")
        np.multiply(vz, inv, out=to_cam[2], casting="unsafe")
        iy *= self.width
        iy += ix
        return iy, ok, cos_theta, dist, to_cam

    def connection_tmax3(self, origin: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """``connection_tmax`` for lanes: origin (3, n) float64."""
        if self.orthographic:
            return np.maximum(dist, 0.0) * (1.0 - 1e-6)
        o = self.origin
        d = (origin[0] - o[0]) ** 2
        d += (origin[1] - o[1]) ** 2
        d += (origin[2] - o[2]) ** 2
        np.sqrt(d, out=d)
        d *= 1.0 - 1e-6
        return d

    def _project_ortho(self, p: np.ndarray):
        pc = (p - self.origin) @ self.R                 # camera space
        ndc = pc[:, :2] @ self._A.T + pc[:, 2:3] * self.P[:2, 2] + self.P[:2, 3]
        # distance back along the ray to the near plane (the ray's start)
        dist = (pc[:, 2] - self._z_near) / self._dz
        ok = dist > 0
        fx = (ndc[:, 0] + 1.0) * 0.5 * self.width
        fy = (ndc[:, 1] + 1.0) * 0.5 * self.height
        ok &= (fx >= 0) & (fx < self.width) & (fy >= 0) & (fy < self.height)
        ix = np.clip(fx, 0, self.width - 1).astype(np.int64)
        iy = np.clip(fy, 0, self.height - 1).astype(np.int64)
        cos_theta = ok.astype(np.float64)
        to_cam = np.broadcast_to(-self.ray_dir, p.shape).copy()
        return iy * self.width + ix, ok, cos_theta, np.where(ok, dist, 0.0), to_cam

    def connection_tmax(self, origin: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """Length of the shadow ray from ``origin`` (a spawned surface point) to the camera."""
        if self.orthographic:
            return np.maximum(dist, 0.0) * (1.0 - 1e-6)
        return np.linalg.norm(self.origin - origin, axis=1) * (1.0 - 1e-6)

    def importance(self, dist: np.ndarray, cos_theta: np.ndarray) -> np.ndarray:
        """Splat factor of a connection (DESIGN.md sec. 5) without the BSDF and cosine at x.

        Pinhole: 1 / (d^2 A_pix cos^3).  Orthographic: the camera sees along one
        direction only, the geometry term collapses to the cosine at x, and the
        sensor's area is the pixel's world-space area: 1 / A_pix.
        """
        if self.orthographic:
            return np.full(np.shape(dist), 1.0 / self.pixel_area)
        return 1.0 / (dist * dist * self.pixel_area * cos_theta ** 3)
