"""Blender depsgraph -> ``SceneData`` (DESIGN.md sec. 2): the only exporter.

Everything Blender-specific happens here; the result is plain numpy arrays.
Decisions (each also visible as a warning to the user when it applies):

- Geometry: every mesh instance of the evaluated depsgraph (modifiers and
  instancing applied; curves, surfaces, text and metaballs arrive as the
  mesh instances Blender evaluates them to), triangulated with ``loop_triangles``,
  with Blender's corner normals (flat and smooth shading, custom normals,
  "auto smooth" all come out right), moved to world space by the instance
  matrix; normals by the inverse transpose, renormalised.  A mirroring
  matrix (negative determinant) swaps the winding so the geometric normal
  keeps pointing to the same side as the shading normals.
- Triangles with a non-finite vertex or zero area are dropped (counted in a
  warning); an empty scene is valid (background only, warning).
- Hair curves, point clouds and volumes: warned about and ignored.
- Sun lamps are light sources (direction, Strength as irradiance in W/m^2,
  Color, Angle; engine/core/lights.py); every other lamp type is warned about and
  ignored.
- Cameras: perspective and orthographic (``calc_matrix_camera`` gives either
  projection; the core's camera handles both).  Panoramic cameras raise
  ``SceneError``; rendering them as a pinhole would silently give a
  different picture.  Depth of field is ignored (pinhole), with a warning.
  The viewport passes a camera of its own (``camera=``).
- Materials: Diffuse BSDF -> DIFFUSE(color); Glossy BSDF -> MIRROR(color)
  at roughness < MIN_ROUGHNESS, else GLOSSY(color, roughness): single-scattering
  GGX, the colour a plain multiplier as in Cycles' Glossy BSDF (Beckmann and
  Ashikhmin-Shirley warned, rendered as GGX; Multiscatter GGX warned, rendered
  single-scattering); Glass BSDF -> GLASS(color, IOR) (roughness > 0 warned,
  smooth); Principled BSDF: Transmission Weight > 0.5 -> GLASS(base color, IOR),
  Metallic > 0.5 -> MIRROR / GLOSSY(base color, roughness) as the Glossy BSDF
  (Cycles' F82-tint Fresnel of the metal is not modelled: the base colour is
  the reflectance at every angle), else DIFFUSE(base color).  Linked (textured) inputs use
  the socket's own value, with a warning.  Anything else: warning + gray 0.8.
- World: Background (or Emission) into the active World Output, with an
  optional Environment Texture fed by an optional Mapping node.  The
  ``mapping`` matrix is built so that the texture is looked up in direction
  ``mapping @ w`` exactly as Cycles evaluates the Mapping node on the
  default (Generated = view direction) coordinate.  Missing image ->
  warning, Background color alone.  No node tree -> ``world.color``
  (warning).  No world -> black (warning).
"""
from __future__ import annotations

import math
import os
import time
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

import bpy

from .core.environment import clamp_negative_texels
from .core.lights import SunData
from .core.texture import TextureData
from .core.smallmat import inverse
from .core.scene_data import (DIFFUSE, GLASS, GLOSSY, MIRROR, CameraData, EnvironmentData, Materials,
                         SceneData, SceneError)

# Curve, surface, text and metaball objects appear in ``object_instances``
# twice: as themselves and as an instance of type MESH holding their
# evaluated mesh, so only MESH entries are read.  These have no mesh at all:
UNSUPPORTED_GEOMETRY = {"CURVES": "hair curves", "POINTCLOUD": "point cloud", "VOLUME": "volume"}
DEFAULT_GRAY = (0.8, 0.8, 0.8)
DEFAULT_IOR = 1.45
MIN_ROUGHNESS = 0.01     # below: alpha < 1e-4, a perfect mirror (GGX would be a spike)


class ExportCancelled(Exception):
    """The user pressed Esc while the scene was being exported."""


# ---------------------------------------------------------------------------
# small helpers

class _Warnings:
    """Ordered, de-duplicated list of messages for the user."""

    def __init__(self):
        self.items: List[str] = []
        self._seen = set()

    def add(self, msg: str):
        if msg not in self._seen:
            self._seen.add(msg)
            self.items.append(msg)


def _matrix_np(m) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


def _rgb(socket) -> np.ndarray:
    return np.array(socket.default_value[:3], dtype=np.float64)


def _upstream(socket):
    """The node feeding ``socket`` (through reroutes), or None."""
    seen = 0
    while socket is not None and socket.is_linked and seen < 64:
        link = socket.links[0]
        if not link.is_valid or link.is_muted:
            return None
        node = link.from_node
        if node.type == "REROUTE":
            socket = node.inputs[0]
            seen += 1
            continue
        return node
    return None


def _active_output(node_tree, output_type: str):
    """The active output node (target All or Cycles) of a node tree."""
    outs = [n for n in node_tree.nodes if n.type == output_type]
    if not outs:
        return None
    for n in outs:
        if n.is_active_output and getattr(n, "target", "ALL") in ("ALL", "CYCLES"):
            return n
    for n in outs:
        if getattr(n, "target", "ALL") in ("ALL", "CYCLES"):
            return n
    return outs[0]


# ---------------------------------------------------------------------------
# materials

class _MaterialTable:
    def __init__(self, warn: _Warnings):
        self.warn = warn
        self.kind: List[int] = []
        self.color: List[Tuple[float, float, float]] = []
        self.ior: List[float] = []
        self.roughness: List[float] = []
        self.texture: List[int] = []
        self.names: List[str] = []
        self._index: Dict[object, int] = {}
        self.textures: List[TextureData] = []          # core texture records
        self._tex_index: Dict[tuple, int] = {}
        self.uv_name: Dict[int, Optional[str]] = {}    # material index -> UV map it names
        self._pending_tex = -1
        self._pending_uv: Optional[str] = None

    def _add(self, key, name, kind, color, ior, roughness=0.0):
        self._index[key] = len(self.kind)
        self.uv_name[len(self.kind)] = self._pending_uv
        self.texture.append(self._pending_tex)
        self._pending_tex, self._pending_uv = -1, None
        self.kind.append(int(kind))
        self.roughness.append(float(roughness))
        self.color.append(tuple(float(c) for c in np.clip(color, 0.0, None)))
        self.ior.append(float(ior))
        self.names.append(name)
        return self._index[key]

    def default(self) -> int:
        key = ("<default gray>",)
        if key not in self._index:
            self._add(key, "<default gray>", DIFFUSE, DEFAULT_GRAY, DEFAULT_IOR)
        return self._index[key]

    def index(self, material) -> int:
        if material is None:
            return self.default()
        key = material.name_full
        if key not in self._index:
            kind, color, ior, *rough = self._convert(material)
            self._add(key, material.name, kind, color, ior, *rough)
        return self._index[key]

    def _color_value(self, mat, node, name):
        """The colour input ``name``: an Image Texture feeding it becomes the
        material's texture (``_pending_tex``); otherwise the socket's value."""
        sock = node.inputs[name]
        src = _upstream(sock)
        if sock.is_linked and src is not None and src.type == "TEX_IMAGE":
            tid, uv_name = self._texture(mat, src, sock)
            if tid >= 0:
                self._pending_tex, self._pending_uv = tid, uv_name
                return np.array(sock.default_value[:3], dtype=np.float64)
            v = sock.default_value
            return np.array(v[:3], dtype=np.float64)
        return self._socket_value(mat, node, name)

    def _texture(self, mat, node, sock) -> Tuple[int, Optional[str]]:
        """(texture index or -1, UV map name or None) for an Image Texture node."""
        where = f"Material '{mat.name}'"
        link = sock.links[0]
        if link.from_socket.name != "Color":
            self.warn.add(f"{where}: the '{link.from_socket.name}' output of Image Texture "
                          f"'{node.name}' is used as a colour; Planelight uses the input's own "
                          f"value instead")
            return -1, None
        img = node.image
        if img is None:
            self.warn.add(f"{where}: Image Texture '{node.name}' has no image; using the "
                          f"input's own value")
            return -1, None
        if node.projection != "FLAT":
            self.warn.add(f"{where}: Image Texture '{node.name}' projection {node.projection} "
                          f"is read as Flat")
        # The coordinates: [Mapping <-] (UV Map | Texture Coordinate.UV) or the default UV.
        mapping = np.eye(3, 4)
        uv_name = None
        vec = node.inputs["Vector"]
        up = _upstream(vec) if vec.is_linked else None
        if up is not None and up.type == "MAPPING":
            mapping = uv_mapping_matrix(up, self.warn, where)
            inner = up.inputs["Vector"]
            up = _upstream(inner) if inner.is_linked else None
            if up is None:
                self.warn.add(f"{where}: Mapping node feeding '{node.name}' has no vector "
                              f"input; using the UV map")
        if up is not None:
            if up.type == "UVMAP":
                uv_name = up.uv_map or None
            elif up.type == "TEX_COORD":
                for o in up.outputs:
                    if o.is_linked and o.name != "UV":
                        self.warn.add(f"{where}: Texture Coordinate output '{o.name}' is not "
                                      f"supported; using UV")
            elif up.type != "MAPPING":
                self.warn.add(f"{where}: node '{up.name}' ({up.bl_idname}) as texture "
                              f"coordinates is not supported; using the UV map")
        key = (img.name_full, node.interpolation, node.extension, mapping.tobytes())
        if key in self._tex_index:
            return self._tex_index[key], uv_name
        data = read_texture(img, self.warn, where)
        if data is None:
            return -1, None
        interp = node.interpolation
        if interp not in ("Closest", "Linear"):
            self.warn.add(f"{where}: Image Texture '{node.name}' interpolation {interp} is "
                          f"rendered as Linear")
            interp = "Linear"
        ext = node.extension
        if ext not in ("REPEAT", "EXTEND", "CLIP"):
            self.warn.add(f"{where}: Image Texture '{node.name}' extension {ext} is rendered "
                          f"as Repeat")
            ext = "REPEAT"
        texels, srgb = data
        self.textures.append(TextureData(texels=texels, interpolation=interp, extension=ext,
                                         srgb_encoded=srgb, mapping=mapping, name=img.name))
        self._tex_index[key] = len(self.textures) - 1
        return len(self.textures) - 1, uv_name

    def _socket_value(self, mat, node, name):
        sock = node.inputs[name]
        if sock.is_linked:
            self.warn.add(f"Material '{mat.name}': input '{name}' of node '{node.name}' is "
                          f"linked; Planelight uses the socket's own value instead")
        v = sock.default_value
        return np.array(v[:3], dtype=np.float64) if hasattr(v, "__len__") else float(v)

    def _convert(self, mat):
        gray = (DIFFUSE, DEFAULT_GRAY, DEFAULT_IOR)
        tree = mat.node_tree
        out = _active_output(tree, "OUTPUT_MATERIAL") if tree is not None else None
        if out is None:
            self.warn.add(f"Material '{mat.name}' has no node tree / Material Output node; "
                          f"using gray diffuse 0.8")
            return gray
        node = _upstream(out.inputs["Surface"])
        if node is None:
            self.warn.add(f"Material '{mat.name}': nothing connected to the Material Output "
                          f"surface; using gray diffuse 0.8")
            return gray
        if node.type == "BSDF_DIFFUSE":
            return DIFFUSE, self._color_value(mat, node, "Color"), DEFAULT_IOR
        if node.type == "BSDF_GLOSSY":
            return self._metal(mat, node, self._color_value(mat, node, "Color"))
        if node.type == "BSDF_GLASS":
            rough = self._socket_value(mat, node, "Roughness")
            if rough > 0.0:
                self.warn.add(f"Material '{mat.name}': Glass BSDF '{node.name}' has roughness "
                              f"{rough:.3g}; rendered as smooth glass")
            return (GLASS, self._socket_value(mat, node, "Color"),
                    self._socket_value(mat, node, "IOR"))
        if node.type == "BSDF_PRINCIPLED":
            base = self._color_value(mat, node, "Base Color")
            if self._socket_value(mat, node, "Transmission Weight") > 0.5:
                return GLASS, base, self._socket_value(mat, node, "IOR")
            if self._socket_value(mat, node, "Metallic") > 0.5:
                return self._metal(mat, node, base)
            return DIFFUSE, base, DEFAULT_IOR
        self.warn.add(f"Material '{mat.name}': node '{node.name}' ({node.bl_idname}) is not "
                      f"supported; using gray diffuse 0.8")
        return gray

    def _metal(self, mat, node, color):
        """MIRROR or GLOSSY (GGX) for a Glossy BSDF or a metallic Principled BSDF."""
        rough = float(np.clip(np.nan_to_num(self._socket_value(mat, node, "Roughness")), 0, 1))
        if rough < MIN_ROUGHNESS:
            return MIRROR, color, DEFAULT_IOR
        dist = getattr(node, "distribution", "GGX")
        if dist == "MULTI_GGX":
            self.warn.add(f"Material '{mat.name}': '{node.name}' uses Multiscatter GGX; "
                          f"Planelight renders single-scattering GGX (darker at high roughness)")
        elif dist != "GGX":
            self.warn.add(f"Material '{mat.name}': '{node.name}' uses the {dist} distribution; "
                          f"rendered as single-scattering GGX")
        return GLOSSY, color, DEFAULT_IOR, rough

    def build(self) -> Materials:
        if not self.kind:
            return Materials.default_gray()
        return Materials(kind=np.array(self.kind, np.int32),
                         color=np.array(self.color, np.float64).reshape(-1, 3),
                         ior=np.array(self.ior, np.float64), names=list(self.names),
                         roughness=np.array(self.roughness, np.float64),
                         texture=np.array(self.texture, np.int32))


# ---------------------------------------------------------------------------
# meshes

def _read_uvs(mesh, loops, uv_name):
    """(T, 3, 2) float32 corner UVs of the named (else the render-active) UV map, or None."""
    layers = mesh.uv_layers
    if not len(layers):
        return None
    layer = layers.get(uv_name) if uv_name else None
    if layer is None:
        layer = next((l for l in layers if l.active_render), layers[0])
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    if hasattr(layer, "uv"):                            # Blender 3.5+
        layer.uv.foreach_get("vector", uv)
    else:
        layer.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2)[loops].reshape(-1, 3, 2)


def _read_mesh(obj, uv_name=None, want_uv=False):
    """Local-space arrays of an evaluated object, or None if it has no triangles.

    Returns (co (V,3) f64, tris (T,3) i32, normals (T,3,3) f64, slot (T,) i32,
    uvs (T,3,2) f32 or None).  UVs are read when ``want_uv``: the map named
    ``uv_name`` if the mesh has it, else the render-active one.
    """
    try:
        mesh = obj.to_mesh()
    except RuntimeError:
        return None
    if mesh is None:
        return None
    try:
        mesh.calc_loop_triangles()
        nv, nt = len(mesh.vertices), len(mesh.loop_triangles)
        if nt == 0:
            return None
        co = np.empty(nv * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        tris = np.empty(nt * 3, np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
        slot = np.empty(nt, np.int32)
        mesh.loop_triangles.foreach_get("material_index", slot)
        loops = np.empty(nt * 3, np.int32)
        mesh.loop_triangles.foreach_get("loops", loops)
        uvs = _read_uvs(mesh, loops, uv_name) if want_uv else None
        if hasattr(mesh, "corner_normals"):          # Blender 4.1+
            cn = np.empty(len(mesh.corner_normals) * 3, np.float32)
            mesh.corner_normals.foreach_get("vector", cn)
            nrm = cn.reshape(-1, 3)[loops]
        else:
            nrm = np.empty(nt * 9, np.float32)
            mesh.loop_triangles.foreach_get("split_normals", nrm)
        return (co.reshape(-1, 3).astype(np.float64), tris.reshape(-1, 3),
                nrm.reshape(-1, 3, 3).astype(np.float64), slot, uvs)
    finally:
        obj.to_mesh_clear()


def _to_world(local, m: np.ndarray):
    co, tris, nrm, slot, uvs = local
    lin, t = m[:3, :3], m[:3, 3]
    with np.errstate(all="ignore"):
        wco = co @ lin.T + t
        try:
            nmat = inverse(lin).T                        # (core/smallmat.py)
        except np.linalg.LinAlgError:                    # flattened by a zero scale
            nmat = np.linalg.pinv(lin).T
        wn = nrm @ nmat.T
    if np.linalg.det(lin) < 0.0:                         # mirrored: keep winding vs normals
        tris = tris[:, [0, 2, 1]]
        wn = wn[:, [0, 2, 1]]
        uvs = uvs[:, [0, 2, 1]] if uvs is not None else None
    return wco, tris, wn, slot, uvs


def _clean_triangles(co, tris, nrm):
    """Masks and repaired normals: drop non-finite and zero-area triangles.

    Returns (keep (T,) bool, n_nonfinite, n_degenerate, normals).
    """
    p = co[tris]                                                  # (T,3,3)
    finite = np.isfinite(p).all(axis=(1, 2))
    with np.errstate(all="ignore"):
        e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        ng = np.cross(e1, e2)
        area2 = np.linalg.norm(ng, axis=1)
        scale2 = np.maximum((e1 * e1).sum(1), (e2 * e2).sum(1))
        # zero area, up to float32 round-off of the vertex positions
        degenerate = finite & ~(area2 > 1e-7 * scale2)
        keep = finite & ~degenerate
        ln = np.linalg.norm(nrm, axis=2, keepdims=True)
        nrm = nrm / ln
        gn = ng / area2[:, None]
    bad = ~np.isfinite(nrm).all(axis=2) | (ln[..., 0] < 1e-12)
    if bad.any():                                                  # fall back to the face normal
        nrm = np.where(bad[..., None], gn[:, None, :], nrm)
    return keep, int((~finite).sum()), int(degenerate.sum()), nrm


# ---------------------------------------------------------------------------
# camera

def _export_sun(obj, inst, warn: _Warnings):
    """A Sun lamp as ``lights.SunData`` (None for other lamp types): direction
    from the instance matrix (the lamp shines along its local -Z), Strength in
    W/m^2, Color, Angle.  A lamp node tree is ignored, with a warning."""
    lamp = obj.data
    if lamp.type != "SUN":
        return None
    m = _matrix_np(inst.matrix_world)
    d = m[:3, 2].astype(np.float64)
    if getattr(lamp, "use_nodes", False) and lamp.node_tree is not None:
        warn.add(f"Sun '{obj.name}': its node tree is ignored; Strength and Color are used")
    return SunData(direction=d, color=np.array(lamp.color[:3], np.float64),
                   strength=float(lamp.energy), angle=float(lamp.angle), name=obj.name)


def render_size(scene) -> Tuple[int, int]:
    """Final image size in pixels, resolution percentage included (as Blender)."""
    r = scene.render
    return (max(1, r.resolution_x * r.resolution_percentage // 100),
            max(1, r.resolution_y * r.resolution_percentage // 100))


def export_camera(depsgraph, scene, warn: Optional[_Warnings] = None) -> CameraData:
    cam_obj = scene.camera
    if cam_obj is None:
        raise SceneError("Scene has no camera: add a camera and make it the active scene camera")
    cam_eval = cam_obj.evaluated_get(depsgraph)
    if cam_eval.type != "CAMERA":
        raise SceneError(f"Scene camera '{cam_obj.name}' is a {cam_eval.type.lower()} object, "
                         f"not a camera")
    if cam_eval.data.type not in ("PERSP", "ORTHO"):
        kind = {"PANO": "panoramic"}.get(cam_eval.data.type, cam_eval.data.type.lower())
        raise SceneError(f"Camera '{cam_obj.name}' is {kind}; Planelight "
                         f"renders perspective and orthographic cameras only")
    dof = getattr(cam_eval.data, "dof", None)
    if warn is not None and dof is not None and dof.use_dof:
        warn.add(f"Camera '{cam_obj.name}' has depth of field enabled (f-stop "
                 f"{dof.aperture_fstop:.3g}); ignored: Planelight renders a pinhole camera, "
                 f"everything in focus")
    w, h = render_size(scene)
    r = scene.render
    proj = cam_eval.calc_matrix_camera(depsgraph, x=w, y=h,
                                       scale_x=r.pixel_aspect_x, scale_y=r.pixel_aspect_y)
    loc, rot, _scale = cam_eval.matrix_world.decompose()
    c2w = np.eye(4)
    c2w[:3, :3] = _matrix_np(rot.to_matrix())
    c2w[:3, 3] = tuple(loc)
    return CameraData(cam_to_world=c2w, projection=_matrix_np(proj), width=w, height=h)


# ---------------------------------------------------------------------------
# world

def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _image_label(image) -> str:
    path = bpy.path.abspath(image.filepath) if image.filepath else ""
    return f"'{image.name}'" + (f" ({path})" if path else "")


def _image_pixels(image) -> Optional[np.ndarray]:
    """``image.pixels`` as (h, w, channels) float32, rows bottom-up; None if
    the image has no pixels (missing or unreadable file)."""
    try:
        w, h = image.size
        n = len(image.pixels) if w * h > 0 else 0
    except (RuntimeError, ReferenceError):
        w = h = n = 0
    if w * h == 0 or n == 0:
        return None
    px = np.empty(n, np.float32)
    image.pixels.foreach_get(px)
    return px.reshape(h, w, n // (w * h))


LINEAR_SPACES = ("Non-Color", "Linear Rec.709", "Linear", "Raw")


def _display_encoded(image, warn: _Warnings, prefix: str) -> bool:
    """True if ``image.pixels`` holds sRGB-encoded values: an 8-bit image in an
    sRGB space, or in a space Planelight does not know (warned, read as sRGB).
    Float images and linear spaces are scene-linear as stored."""
    if image.is_float:
        return False
    space = image.colorspace_settings.name
    if space.lower().startswith("srgb"):
        return True
    if space not in LINEAR_SPACES:
        warn.add(f"{prefix}: color space '{space}' is read as sRGB")
        return True
    return False


def _nonfinite_to_black(texels: np.ndarray, warn: _Warnings, prefix: str) -> np.ndarray:
    bad = ~np.isfinite(texels).all(axis=2)
    if not bad.any():
        return texels
    warn.add(f"{prefix}: {int(bad.sum())} NaN/Inf texel(s) are treated as black")
    return np.nan_to_num(texels, nan=0.0, posinf=0.0, neginf=0.0)


def read_image(image, warn: _Warnings) -> Optional[np.ndarray]:
    """(h, w, 3) float32 scene-linear, row 0 the top row; None if unusable."""
    label = _image_label(image)
    px = _image_pixels(image)
    if px is None:
        warn.add(f"Environment image {label} could not be loaded (missing or unreadable "
                 f"file); using the Background color alone")
        return None
    h, w, ch = px.shape
    if ch >= 3:
        rgb = px[..., :3]
    else:
        rgb = np.repeat(px[..., :1], 3, axis=2)
    # ``image.pixels`` holds scene-linear floats for float images, but the raw
    # (display-encoded) values for 8-bit images.
    prefix = f"Environment image {label}"
    if _display_encoded(image, warn, prefix):
        rgb = _srgb_to_linear(rgb.astype(np.float64))
    rgb = _nonfinite_to_black(np.asarray(rgb, np.float32), warn, prefix)
    rgb, msg = clamp_negative_texels(rgb)
    if msg:
        warn.add(f"Environment image {label}: {msg}")
    return np.ascontiguousarray(rgb[::-1])                # bottom-up -> row 0 at the top


def read_texture(image, warn: _Warnings, where: str):
    """(texels (h, w, 4) float32 row 0 at the bottom, srgb_encoded) of a surface
    image, or None (warned) if it cannot be read.

    8-bit images in an sRGB colour space keep their encoded values: the lookup
    interpolates them and decodes afterwards, as Cycles does.  Float images are
    scene-linear as stored; Non-Color and linear spaces are used as stored."""
    label = _image_label(image)
    px = _image_pixels(image)
    if px is None:
        warn.add(f"{where}: image {label} could not be loaded (missing or unreadable file); "
                 f"using the input's own value")
        return None
    h, w, ch = px.shape
    rgba = np.ones((h, w, 4), np.float32)
    if ch >= 3:
        rgba[..., :3] = px[..., :3]
    else:
        rgba[..., :3] = px[..., :1]
    alpha_mode = getattr(image, "alpha_mode", "STRAIGHT")
    if ch == 4 and alpha_mode in ("STRAIGHT", "PREMUL"):
        rgba[..., 3] = px[..., 3]
        if alpha_mode == "PREMUL":            # the lookup premultiplies: store straight
            a = rgba[..., 3:4]
            rgba[..., :3] = np.where(a > 0, rgba[..., :3] / np.where(a > 0, a, 1), 0)
    prefix = f"{where}: image {label}"
    srgb = _display_encoded(image, warn, prefix)
    return np.ascontiguousarray(_nonfinite_to_black(rgba, warn, prefix)), srgb


def uv_mapping_matrix(node, warn: _Warnings, where: str) -> np.ndarray:
    """3x4 affine matrix of a Mapping node on a texture coordinate (u, v, 0)
    (Cycles' svm_mapping): POINT = T + R S p, TEXTURE = S^-1 R^-1 (p - T),
    VECTOR = R S p; NORMAL (normalised) is warned about and read as VECTOR."""
    def val(name, default):
        sk = node.inputs.get(name)
        if sk is None:
            return np.array(default, np.float64)
        if sk.is_linked:
            warn.add(f"{where}: input '{name}' of Mapping node '{node.name}' is linked; "
                     f"using its own value")
        return np.array(sk.default_value[:3], dtype=np.float64)

    vtype = node.vector_type
    R = _euler_xyz(*val("Rotation", (0, 0, 0)))
    S = np.diag(val("Scale", (1, 1, 1)))
    T = val("Location", (0, 0, 0))
    M = np.zeros((3, 4))
    with np.errstate(all="ignore"):
        if vtype == "POINT":
            M[:, :3], M[:, 3] = R @ S, T
        elif vtype == "TEXTURE":
            A = np.diag(1.0 / np.where(np.diag(S) == 0, np.inf, np.diag(S))) @ R.T
            M[:, :3], M[:, 3] = A, -A @ T
        else:
            if vtype == "NORMAL":
                warn.add(f"{where}: Mapping node '{node.name}' of type Normal is read as Vector")
            M[:, :3] = R @ S
    if not np.isfinite(M).all():
        warn.add(f"{where}: Mapping node '{node.name}' has a zero scale; ignored")
        return np.eye(3, 4)
    return M


def _euler_xyz(rx, ry, rz) -> np.ndarray:
    """Rz @ Ry @ Rx, Blender's (and Cycles') XYZ Euler convention."""
    cx, sx, cy, sy, cz, sz = (math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry),
                              math.cos(rz), math.sin(rz))
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def mapping_matrix(node, warn: _Warnings, where: str) -> np.ndarray:
    """3x3 matrix M of a Mapping node acting on a direction: lookup = M @ w.

    Cycles (svm_mapping): POINT = T R S v, VECTOR = R S v,
    TEXTURE = S^-1 R^-1 (v - T), NORMAL = normalize(R S^-1 v).  Translation
    has no meaning for a direction (the lookup normalises), so it is dropped
    with a warning; scale is kept (a negative scale mirrors the map).  The
    core normalises ``M @ w`` before the lookup.
    """
    def val(name):
        s = node.inputs.get(name)
        if s is None:
            return None
        if s.is_linked:
            warn.add(f"{where}: input '{name}' of Mapping node '{node.name}' is linked; "
                     f"using its own value")
        return np.array(s.default_value[:3], dtype=np.float64)

    vtype = node.vector_type
    rot = val("Rotation")
    scale = val("Scale")
    loc = val("Location")
    R = _euler_xyz(*rot) if rot is not None else np.eye(3)
    S = np.diag(scale) if scale is not None else np.eye(3)
    if loc is not None and vtype in ("POINT", "TEXTURE") and np.any(np.abs(loc) > 0):
        warn.add(f"{where}: Mapping node '{node.name}' location is ignored for an "
                 f"environment direction")
    with np.errstate(all="ignore"):
        if vtype in ("POINT", "VECTOR"):
            M = R @ S
        elif vtype == "TEXTURE":
            M = np.diag(1.0 / np.where(np.diag(S) == 0, np.inf, np.diag(S))) @ R.T
        else:                                                      # NORMAL
            M = R @ np.diag(1.0 / np.where(np.diag(S) == 0, np.inf, np.diag(S)))
    if not np.isfinite(M).all() or abs(np.linalg.det(M)) < 1e-12:
        warn.add(f"{where}: Mapping node '{node.name}' has a zero scale; ignored")
        return np.eye(3)
    return M


def export_environment(scene, warn: _Warnings) -> EnvironmentData:
    world = scene.world
    if world is None:
        warn.add("Scene has no world: the environment is black (no light)")
        return EnvironmentData(color=np.zeros(3), strength=0.0)
    tree = world.node_tree
    out = _active_output(tree, "OUTPUT_WORLD") if tree is not None else None
    if out is None:
        warn.add(f"World '{world.name}' has no nodes (no World Output); using its "
                 f"Viewport Display color {tuple(round(c, 4) for c in world.color)}")
        return EnvironmentData(color=np.array(world.color[:3], np.float64), strength=1.0)
    where = f"World '{world.name}'"
    node = _upstream(out.inputs["Surface"])
    if node is None:
        warn.add(f"{where}: nothing connected to the World Output surface; the "
                 f"environment is black")
        return EnvironmentData(color=np.zeros(3), strength=0.0)
    if node.type not in ("BACKGROUND", "EMISSION"):
        warn.add(f"{where}: node '{node.name}' ({node.bl_idname}) is not supported as world "
                 f"surface; using the world color {tuple(round(c, 4) for c in world.color)}")
        return EnvironmentData(color=np.array(world.color[:3], np.float64), strength=1.0)

    strength_sock = node.inputs["Strength"]
    if strength_sock.is_linked:
        warn.add(f"{where}: Strength of '{node.name}' is linked; using its own value")
    strength = float(strength_sock.default_value)
    color_sock = node.inputs["Color"]
    env = EnvironmentData(color=_rgb(color_sock), strength=strength)
    if not color_sock.is_linked:
        return env
    tex = _upstream(color_sock)
    if tex is None or tex.type != "TEX_ENVIRONMENT":
        name = "?" if tex is None else f"'{tex.name}' ({tex.bl_idname})"
        warn.add(f"{where}: node {name} feeding the Background color is not supported; "
                 f"using the Background color {tuple(round(c, 4) for c in env.color)}")
        return env
    if tex.image is None:
        warn.add(f"{where}: Environment Texture '{tex.name}' has no image; using the "
                 f"Background color")
        return env
    if tex.projection != "EQUIRECTANGULAR":
        warn.add(f"{where}: Environment Texture '{tex.name}' projection {tex.projection} is "
                 f"read as equirectangular")
    interp = tex.interpolation
    if interp not in ("Linear", "Closest"):
        warn.add(f"{where}: Environment Texture '{tex.name}' interpolation {interp} is "
                 f"rendered as Linear")
        interp = "Linear"
    mapping = np.eye(3)
    vec = tex.inputs["Vector"]
    if vec.is_linked:
        src = _upstream(vec)
        if src is not None and src.type == "MAPPING":
            mapping = mapping_matrix(src, warn, where)
            coord = _upstream(src.inputs["Vector"])
            if coord is None:
                warn.add(f"{where}: Vector input of Mapping node '{src.name}' is not linked; "
                         f"using the view direction (Generated)")
        else:
            coord = src
        if coord is not None and not (coord.type == "TEX_COORD" and _linked_output(
                coord, vec if src is coord else src.inputs["Vector"]) == "Generated"):
            warn.add(f"{where}: node '{coord.name}' ({coord.bl_idname}) as texture "
                     f"coordinate is not supported; using the view direction (Generated)")
    image = read_image(tex.image, warn)
    if image is None:
        return env
    env.image = image
    env.color = np.ones(3)
    env.mapping = mapping
    env.interpolation = interp
    return env


def _linked_output(node, to_socket) -> Optional[str]:
    """Name of the output of ``node`` that reaches ``to_socket`` (through reroutes)."""
    sock = to_socket
    for _ in range(64):
        if not sock.is_linked:
            return None
        link = sock.links[0]
        if link.from_node == node:
            return link.from_socket.name
        if link.from_node.type != "REROUTE":
            return None
        sock = link.from_node.inputs[0]
    return None


# ---------------------------------------------------------------------------
# the scene

def export_scene(depsgraph, scene=None, cancel: Optional[Callable[[], bool]] = None,
                 progress: Optional[Callable[[float, str], None]] = None,
                 camera: Optional[CameraData] = None) -> SceneData:
    """Read the evaluated scene into a ``SceneData``.

    cancel() -> bool is polled between objects (raises ``ExportCancelled``);
    progress(fraction, "4/23 objects") is called as objects are converted.
    Raises ``SceneError`` for input that cannot be rendered at all.
    camera: use this camera instead of the scene's (the 3D viewport's view).
    """
    scene = scene if scene is not None else depsgraph.scene
    warn = _Warnings()
    if camera is None:
        camera = export_camera(depsgraph, scene, warn)
    environment = export_environment(scene, warn)

    mats = _MaterialTable(warn)
    verts: List[np.ndarray] = []
    tris: List[np.ndarray] = []
    norms: List[np.ndarray] = []
    uv_parts: List[Optional[np.ndarray]] = []
    mat_ids: List[np.ndarray] = []
    obj_ids: List[np.ndarray] = []
    names: List[str] = []
    cache: Dict[tuple, object] = {}      # (object, mesh) -> local arrays, for instancing
    lamps: List[str] = []
    suns: list = []
    unsupported: List[str] = []
    n_nonfinite = n_degenerate = 0
    n_vert = 0
    total = max(1, len(depsgraph.objects))
    done = 0
    last_report = 0.0

    for inst in depsgraph.object_instances:
        if cancel is not None and cancel():
            raise ExportCancelled()
        obj = inst.object
        if not inst.is_instance:
            done += 1
        now = time.monotonic()
        if progress is not None and now - last_report > 0.1:
            last_report = now
            progress(min(done / total, 1.0), f"{done}/{total} objects")
        if obj.type == "LIGHT":
            sun = _export_sun(obj, inst, warn)
            if sun is None:
                lamps.append(f"'{obj.name}' ({obj.data.type.lower()})")
            else:
                suns.append(sun)
            continue
        if obj.type in UNSUPPORTED_GEOMETRY:
            unsupported.append(f"'{obj.name}' ({UNSUPPORTED_GEOMETRY[obj.type]})")
            continue
        if obj.type != "MESH" or not inst.show_self:
            continue
        # Geometry-nodes instances share the object and even the mesh *name*
        # ("Mesh"), but not the evaluated mesh itself: key on its address, which
        # is stable while the depsgraph is being iterated.
        key = (obj.name_full, obj.data.as_pointer())
        if key not in cache:
            slots = [s.material for s in obj.material_slots]
            slot_ids = [mats.index(m) for m in slots]
            textured = [i for i in slot_ids if mats.texture[i] >= 0]
            names_uv = {mats.uv_name[i] for i in textured}
            uv_name = next((nm for nm in (mats.uv_name[i] for i in textured) if nm), None)
            if len(names_uv) > 1:
                warn.add(f"Object '{obj.name}': its materials name different UV maps; "
                         f"Planelight uses '{uv_name}' for all of them")
            local = _read_mesh(obj, uv_name, want_uv=True)   # UVs even untextured: the viewport reuses the BVH
            if local is not None and textured and local[4] is None:
                warn.add(f"Object '{obj.name}' has an image texture but no UV map; "
                         f"its texture is looked up at UV (0, 0)")
            cache[key] = None if local is None else (local, slot_ids)
        entry = cache[key]
        if entry is None:
            continue
        local, slot_mats = entry
        if cancel is not None and cancel():         # a big mesh: Esc between stages
            raise ExportCancelled()
        co, t, n, slot, uv = _to_world(local, _matrix_np(inst.matrix_world))
        if cancel is not None and cancel():
            raise ExportCancelled()
        keep, bad_f, bad_d, n = _clean_triangles(co, t, n)
        n_nonfinite += bad_f
        n_degenerate += bad_d
        if not keep.any():
            continue
        t, n, slot = t[keep], n[keep], slot[keep]
        uv = uv[keep] if uv is not None else None
        if slot_mats:
            lut = np.array(slot_mats, np.int32)
            mid = lut[np.clip(slot, 0, len(lut) - 1)]
        else:
            mid = np.full(len(t), mats.default(), np.int32)
        co = np.where(np.isfinite(co), co, 0.0)         # unreferenced bad vertices
        parent = inst.parent.name if inst.is_instance and inst.parent else obj.name
        name = obj.name if parent == obj.name else f"{obj.name} (instance of {parent})"
        verts.append(co.astype(np.float32))
        tris.append((t + n_vert).astype(np.int32))
        norms.append(n.astype(np.float32))
        uv_parts.append(uv)
        mat_ids.append(mid)
        obj_ids.append(np.full(len(t), len(names), np.int32))
        names.append(name)
        n_vert += len(co)
    if progress is not None:
        progress(1.0, f"{done}/{total} objects")

    if lamps:
        shown = ", ".join(lamps[:5]) + (" ..." if len(lamps) > 5 else "")
        warn.add(f"{len(lamps)} lamp(s) ignored ({shown}): Planelight lights the scene with "
                 f"the world and Sun lamps only")
    if unsupported:
        shown = ", ".join(unsupported[:5]) + (" ..." if len(unsupported) > 5 else "")
        warn.add(f"{len(unsupported)} object(s) ignored, their geometry type is not "
                 f"supported: {shown}")
    if n_nonfinite:
        warn.add(f"Dropped {n_nonfinite} triangle(s) with NaN or infinite vertices")
    if n_degenerate:
        warn.add(f"Dropped {n_degenerate} degenerate (zero-area) triangle(s)")
    if tris:
        vertices = np.concatenate(verts)
        triangles = np.concatenate(tris)
        normals = np.concatenate(norms)
        uvs = None
        if any(u is not None for u in uv_parts):
            uvs = np.concatenate([u if u is not None else np.zeros((len(t_), 3, 2), np.float32)
                                  for u, t_ in zip(uv_parts, tris)]).astype(np.float32)
        material = np.concatenate(mat_ids)
        object_id = np.concatenate(obj_ids)
    else:
        warn.add("scene has no geometry: only the background is rendered")
        vertices = np.zeros((0, 3), np.float32)
        triangles = np.zeros((0, 3), np.int32)
        normals = np.zeros((0, 3, 3), np.float32)
        uvs = None
        material = np.zeros(0, np.int32)
        object_id = np.zeros(0, np.int32)
    return SceneData(vertices=vertices, triangles=triangles, normals=normals,
                     material=material, object_id=object_id, object_names=names,
                     materials=mats.build(), camera=camera, environment=environment,
                     warnings=warn.items, uvs=uvs, textures=list(mats.textures), suns=suns)
