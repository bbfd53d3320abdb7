"""Plain-array scene description shared by the exporter and the core.

This module is the contract between ``export.py`` (the only code that reads
Blender data) and the numpy/embreex core.  Nothing here imports ``bpy``.

Conventions (DESIGN.md sec. 3):
- world space is Blender's, Z up; directions are unit vectors;
- the film is ``(height, width, 3)`` with row 0 at the *bottom* of the image,
  which is the row order of Blender's render result and of ``image.pixels``;
  EXR files store the top row first, so ``exr_io`` flips on write/read;
- an environment image is ``(h, w, 3)`` float32 scene-linear with row 0 the
  *top* row (zenith), as stored in an EXR file.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

# Material kinds.  Explicit values: they are stored in arrays.
DIFFUSE = 0
MIRROR = 1
GLASS = 2
GLOSSY = 3          # rough conductor: GGX, colour as a plain reflectance multiplier
KIND_NAMES = {DIFFUSE: "DIFFUSE", MIRROR: "MIRROR", GLASS: "GLASS", GLOSSY: "GLOSSY"}
NON_DELTA = (DIFFUSE, GLOSSY)   # kinds with a pdf: NEE, camera connections


class SceneError(Exception):
    """Input the renderer cannot work with; the message is shown to the user."""


@dataclass
class Materials:
    kind: np.ndarray            # (M,) int32, DIFFUSE / MIRROR / GLASS
    color: np.ndarray           # (M, 3) float64, albedo / reflectance / transmittance tint
    ior: np.ndarray             # (M,) float64, used by GLASS
    names: List[str] = field(default_factory=list)
    roughness: Optional[np.ndarray] = None   # (M,) float64, used by GLOSSY (alpha = r^2)
    texture: Optional[np.ndarray] = None     # (M,) int32 index into SceneData.textures, -1: color

    def roughness_or_zero(self) -> np.ndarray:
        if self.roughness is None:
            return np.zeros(len(self.kind))
        return np.asarray(self.roughness, np.float64)

    @staticmethod
    def default_gray() -> "Materials":
        return Materials(kind=np.array([DIFFUSE], np.int32),
                         color=np.array([[0.8, 0.8, 0.8]]),
                         ior=np.array([1.45]), names=["<default gray>"])


@dataclass
class CameraData:
    """A pinhole camera exactly as Blender projects it.

    cam_to_world: 4x4 rigid transform of the camera object (scale removed);
        the camera looks down its local -Z with +Y up.
    projection: 4x4 matrix from ``Object.calc_matrix_camera`` for the final
        resolution and pixel aspect: clip = projection @ (x, y, z, 1) in camera
        space, ndc = clip.xy / clip.w in [-1, 1]^2 over the image, y up.
    """
    cam_to_world: np.ndarray
    projection: np.ndarray
    width: int
    height: int


@dataclass
class EnvironmentData:
    """World lighting: radiance = strength * color * (texture or 1).

    image: optional (h, w, 3) float32 equirectangular map, row 0 the top row.
    mapping: 3x3 matrix; the texture is looked up in direction mapping @ w
        (identity without a Mapping node).
    interpolation: 'Linear' or 'Closest' (Environment Texture node setting).
    """
    color: np.ndarray = field(default_factory=lambda: np.ones(3))
    strength: float = 1.0
    image: Optional[np.ndarray] = None
    mapping: np.ndarray = field(default_factory=lambda: np.eye(3))
    interpolation: str = "Linear"


@dataclass
class SceneData:
    vertices: np.ndarray        # (V, 3) float32, world space
    triangles: np.ndarray       # (T, 3) int32 indices into vertices
    normals: np.ndarray         # (T, 3, 3) float32 unit shading normals per corner
    material: np.ndarray        # (T,) int32 index into materials
    object_id: np.ndarray       # (T,) int32 index into object_names
    object_names: List[str]
    materials: Materials
    camera: CameraData
    environment: EnvironmentData
    warnings: List[str] = field(default_factory=list)
    uvs: Optional[np.ndarray] = None         # (T, 3, 2) float32 UV per corner (None: no UVs)
    textures: list = field(default_factory=list)   # texture.TextureData, see Materials.texture
    suns: list = field(default_factory=list)        # lights.SunData, one per Sun lamp

    @property
    def num_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def object_bounds(self) -> np.ndarray:
        """(K, 2, 3) float64 world AABB (min, max) of each object with triangles."""
        K = len(self.object_names)
        lo = np.full((K, 3), np.inf)
        hi = np.full((K, 3), -np.inf)
        if self.num_triangles:
            p = self.vertices[self.triangles].astype(np.float64)     # (T,3,3)
            tlo, thi = p.min(axis=1), p.max(axis=1)
            for a in range(3):
                np.minimum.at(lo[:, a], self.object_id, tlo[:, a])
                np.maximum.at(hi[:, a], self.object_id, thi[:, a])
        keep = np.isfinite(lo).all(axis=1)
        return np.stack([lo[keep], hi[keep]], axis=1)

    def bounds(self) -> np.ndarray:
        """(2, 3) float64 AABB of all triangles."""
        if not self.num_triangles:
            return np.zeros((2, 3))
        p = self.vertices[self.triangles.reshape(-1)].astype(np.float64)
        return np.stack([p.min(axis=0), p.max(axis=0)])
