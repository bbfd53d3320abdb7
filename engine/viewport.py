"""Rendered viewport shading: ``view_update`` / ``view_draw`` (issue 14).

Blender calls both on the main thread:
- ``view_update(context, depsgraph)`` after the depsgraph changed (and once
  when Rendered shading starts): the scene is exported *here*, on the main
  thread, the only thread that may read bpy data;
- ``view_draw(context, depsgraph)`` whenever the region redraws: it reads the
  view (``region_data`` matrices, the camera frame and border), restarts the
  render if the view changed, and draws the latest image.

The render itself runs on one worker thread per viewport (``ViewportSession``)
through the core's ``renderer.render`` with a camera built from the view's own
matrices (``CameraData`` takes Blender's projection as it is, perspective or
orthographic, DESIGN.md sec. 2).  It starts at reduced resolution (each side
divided by a power of two until the image has at most ``PREVIEW_PIXELS``),
one sample per pixel, halves the divisor stage by stage, and ends at full
resolution with the viewport sample count (``scene.planelight.preview_samples``).
The worker never touches bpy data: it hands finished frames (plain float32
RGBA) to the main thread under a lock and calls ``tag_redraw()``.

Restarts: any depsgraph update and any view change cancel the running job
and start a new one; the Embree BVH is rebuilt only when geometry may have
changed (an Object, Mesh or Collection update with geometry or transform,
or exported triangles that differ from the last build).

Stopping: leaving Rendered shading or changing engines frees the engine
(``__del__``); closing or loading a file (``load_pre``) and ``unregister``
stop every session.  Stopping cancels the job, joins the thread and drops
the scene, the BVH and the frames.
"""
from __future__ import annotations

import collections
import dataclasses
import os
import threading
import time
import weakref
from typing import Optional, Tuple

import numpy as np

import bpy

from .export import ExportCancelled, export_scene
from .core.scene_data import CameraData, SceneError
from .core.smallmat import inverse

PREVIEW_PIXELS = 1 << 16    # largest first image (pixels) before refining
REDRAW_INTERVAL = 0.05      # seconds: frames closer together than this are skipped
JOIN_TIMEOUT = 10.0         # seconds to wait for the worker when stopping
# Set PLANELIGHT_VIEWPORT_LOG=1 to print the viewport's events (the GUI test reads them).
LOG_TO_STDOUT = bool(os.environ.get("PLANELIGHT_VIEWPORT_LOG"))

_SESSIONS: "weakref.WeakSet[ViewportSession]" = weakref.WeakSet()


def log(msg: str):
    if LOG_TO_STDOUT:
        print(f"PLANELIGHT-VIEWPORT {time.monotonic():.3f} {msg}", flush=True)


# ---------------------------------------------------------------------------
# the view -> a camera for the core (no lens math of our own)

def _np(m) -> np.ndarray:
    return np.array([list(r) for r in m], np.float64)


def sub_window(P: np.ndarray, width: int, height: int, rect) -> np.ndarray:
    """The projection of the pixel rectangle ``rect`` = (x0, y0, x1, y1) of a
    ``width`` x ``height`` region, so that ndc [-1, 1]^2 covers just the rectangle.

    ndc' = (ndc - c) / h is linear in ndc, hence a matrix on clip coordinates:
    x' = (x - c_x w) / h_x; it holds for perspective and orthographic P alike.
    """
    x0, y0, x1, y1 = rect
    hx, hy = (x1 - x0) / width, (y1 - y0) / height
    cx, cy = (x0 + x1) / width - 1.0, (y0 + y1) / height - 1.0
    S = np.array([[1 / hx, 0, 0, -cx / hx], [0, 1 / hy, 0, -cy / hy], [0, 0, 1, 0], [0, 0, 0, 1]])
    return S @ P


def camera_frame_rect(region, rv3d, scene):
    """Pixel rectangle (x0, y0, x1, y1) of the scene camera's frame in a camera
    view, from Blender's own projection of the frame's corners."""
    from bpy_extras.view3d_utils import location_3d_to_region_2d
    cam = scene.camera
    corners = [cam.matrix_world @ v for v in cam.data.view_frame(scene=scene)]
    pts = [location_3d_to_region_2d(region, rv3d, c) for c in corners]
    pts = [p for p in pts if p is not None]
    if len(pts) < 4:
        return None
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    return min(xs), min(ys), max(xs), max(ys)


def view_rect(region, rv3d, space, scene):
    """Pixels (x0, y0, x1, y1) of the region to render, y from the bottom.

    The whole region, or its render border: in a camera view the scene's
    Render Region (``render.use_border``) inside the camera frame, as F12
    renders it; in other views the viewport's own ``use_render_border``.
    """
    W, H = int(region.width), int(region.height)
    rect = (0.0, 0.0, float(W), float(H))
    if rv3d.view_perspective == "CAMERA" and scene.camera is not None:
        if scene.render.use_border:
            frame = camera_frame_rect(region, rv3d, scene)
            if frame is not None:
                fx0, fy0, fx1, fy1 = frame
                r = scene.render
                rect = (fx0 + r.border_min_x * (fx1 - fx0), fy0 + r.border_min_y * (fy1 - fy0),
                        fx0 + r.border_max_x * (fx1 - fx0), fy0 + r.border_max_y * (fy1 - fy0))
    elif space is not None and getattr(space, "use_render_border", False):
        rect = (space.render_border_min_x * W, space.render_border_min_y * H,
                space.render_border_max_x * W, space.render_border_max_y * H)
    # whole pixels, inside the region, never empty
    x0 = min(max(int(np.floor(rect[0])), 0), W - 1)
    y0 = min(max(int(np.floor(rect[1])), 0), H - 1)
    x1 = min(max(int(np.ceil(rect[2])), x0 + 1), W)
    y1 = min(max(int(np.ceil(rect[3])), y0 + 1), H)
    return x0, y0, x1, y1


def view_camera(region, rv3d, space, scene) -> Tuple[CameraData, tuple]:
    """``CameraData`` of what the viewport shows (full resolution), and its
    pixel rectangle in the region.

    The projection is the region's ``window_matrix`` (perspective, orthographic,
    or the camera view with its zoom and offset, all as Blender draws them),
    restricted to the rectangle; the pose is the inverse ``view_matrix``.
    """
    W, H = int(region.width), int(region.height)
    rect = view_rect(region, rv3d, space, scene)
    P = sub_window(_np(rv3d.window_matrix), W, H, rect)
    c2w = inverse(_np(rv3d.view_matrix))          # (core/smallmat.py)
    c2w[:3, :3] /= np.linalg.norm(c2w[:3, :3], axis=0, keepdims=True)
    x0, y0, x1, y1 = rect
    return CameraData(cam_to_world=c2w, projection=P, width=x1 - x0, height=y1 - y0), rect


def scaled(cam: CameraData, divisor: int) -> CameraData:
    """The same view at 1/divisor of the resolution (the projection maps ndc, so it stays)."""
    return dataclasses.replace(cam, width=max(1, -(-cam.width // divisor)),
                               height=max(1, -(-cam.height // divisor)))


def first_divisor(num_pixels: int, limit: int = PREVIEW_PIXELS) -> int:
    d = 1
    while num_pixels > limit * d * d:
        d *= 2
    return d


def to_rgba(image: np.ndarray) -> np.ndarray:
    """(h, w, 3) running estimate -> (h, w, 4) float32, alpha 1, non-finite -> 0."""
    h, w = image.shape[:2]
    out = np.ones((h, w, 4), np.float32)
    out[..., :3] = np.nan_to_num(np.asarray(image, np.float32)[..., :3],
                                 nan=0.0, posinf=0.0, neginf=0.0)
    return out


def geometry_changed(depsgraph) -> bool:
    """Could this depsgraph update have moved, added or removed triangles?"""
    kinds = (bpy.types.Object, bpy.types.Mesh, bpy.types.Collection)
    for u in depsgraph.updates:
        if isinstance(u.id, kinds) and (u.is_updated_geometry or u.is_updated_transform):
            return True
        if isinstance(u.id, bpy.types.Collection):      # objects linked or unlinked
            return True
    return False


# ---------------------------------------------------------------------------
# the worker

@dataclasses.dataclass
class Frame:
    serial: int             # increases with every new frame
    generation: int         # which request it belongs to
    rgba: np.ndarray        # (h, w, 4) float32
    rect: tuple             # region pixels it covers
    samples: int            # samples per pixel so far at this resolution
    divisor: int            # resolution divisor of this frame (1 = full)
    time: float             # seconds since the request


@dataclasses.dataclass
class Request:
    generation: int
    scene: object           # SceneData (camera replaced per stage)
    settings: object        # RenderSettings (samples = viewport samples)
    camera: CameraData      # full-resolution view camera
    rect: tuple
    geometry: int           # geometry generation: a new one means a new BVH
    t0: float


class ViewportSession:
    """One viewport's render thread: the newest request wins, older ones are cancelled."""

    def __init__(self, redraw, render_fn=None):
        self._redraw = redraw                 # called from the worker after a new frame
        self._render_fn = render_fn           # the core's render(); injectable for tests
        self._cond = threading.Condition()
        self._request: Optional[Request] = None
        self._cancel = threading.Event()      # cancels the job that runs now
        self._stopping = False
        self._frame: Optional[Frame] = None
        self._serial = 0
        self.generation = 0
        self.geometry = 0
        self.view_key = None                  # view of the last request (main thread)
        self.scene = None                     # last exported SceneData (main thread)
        self.settings = None
        self.error: Optional[str] = None
        self.warnings: list = []
        self.bvh_builds = 0
        self.jobs_started = 0
        self.jobs_finished = 0                # ran to the last sample
        self.busy = False                     # a job is rendering now
        self.events: list = []                # (time, text): first image, stage ends, stops
        self.draws = collections.deque(maxlen=1024)   # (time, frame serial) of view_draw calls
        self._accel = None                    # (geometry generation, Accel, key arrays)
        self._last_redraw = 0.0
        self._thread = threading.Thread(target=self._run, name="planelight-viewport",
                                        daemon=True)
        self._thread.start()
        _SESSIONS.add(self)

    # -- main thread --------------------------------------------------------
    def restart(self, camera: CameraData, rect, scene=None, settings=None,
                new_geometry=False):
        """Cancel what runs and render again (new scene and/or new view)."""
        if scene is not None:
            self.scene = scene
        if settings is not None:
            self.settings = settings
        if new_geometry:
            self.geometry += 1
        if self.scene is None or self.settings is None:
            return
        with self._cond:
            if self._stopping:
                return
            self.generation += 1
            self._cancel.set()
            self._request = Request(self.generation, self.scene, self.settings, camera, rect,
                                    self.geometry, time.monotonic())
            self._cond.notify_all()
        log(f"restart generation {self.generation} {camera.width}x{camera.height}"
            f"{' new geometry' if new_geometry else ''}")

    def frame(self) -> Optional[Frame]:
        with self._cond:
            return self._frame

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout: float = JOIN_TIMEOUT):
        """Cancel, end the thread, free the scene, the BVH and the frames."""
        with self._cond:
            self._stopping = True
            self._cancel.set()
            self._request = None
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        with self._cond:
            self._frame = None
            self._accel = None
        self.scene = self.settings = None
        _SESSIONS.discard(self)
        log(f"stopped (thread alive: {self._thread.is_alive()})")

    # -- worker thread ------------------------------------------------------
    def _event(self, text):
        self.events.append((time.monotonic(), text))
        del self.events[:-64]
        log(text)

    def _run(self):
        while True:
            with self._cond:
                while self._request is None and not self._stopping:
                    self._cond.wait()
                if self._stopping:
                    break
                req, self._request = self._request, None
                self._cancel = cancel = threading.Event()
            self.busy = True
            self.jobs_started += 1
            try:
                self._job(req, cancel)
            except Exception as err:              # keep the viewport alive, say why
                self.error = f"render failed: {type(err).__name__}: {err}"
                self._event(f"error {self.error}")
            finally:
                self.busy = False
        self.busy = False
        self._event("worker exit")

    def _accel_for(self, req: Request):
        from .core.accel import Accel
        sc = req.scene
        key = (sc.vertices, sc.triangles, sc.material)
        cached = self._accel
        if cached is not None and cached[0] == req.geometry:
            return cached[1]
        if cached is not None and all(a.shape == b.shape and np.array_equal(a, b)
                                      for a, b in zip(cached[2], key)):
            self._accel = (req.geometry, cached[1], key)       # flagged, but unchanged
            return cached[1]
        accel = Accel(sc)
        accel.commit()
        self.bvh_builds += 1
        self._accel = (req.geometry, accel, key)
        return accel

    def _job(self, req: Request, cancel: threading.Event):
        render = self._render_fn
        if render is None:
            from .core.renderer import render
        accel = self._accel_for(req)
        if cancel.is_set():
            return
        full = req.camera
        d = first_divisor(full.width * full.height)
        while True:
            cam = scaled(full, d) if d > 1 else full
            scene = dataclasses.replace(req.scene, camera=cam)
            settings = dataclasses.replace(req.settings, samples=1 if d > 1 else
                                           req.settings.samples, time_limit=0.0)
            passes = [0]

            def update(image, d=d):
                passes[0] += 1
                if cancel.is_set():
                    return
                self._publish(req, to_rgba(image), passes[0], d, final=False)

            out = render(scene, settings, cancel=cancel.is_set, update=update, accel=accel)
            if cancel.is_set() or out.cancelled:
                self._event(f"cancelled generation {req.generation} at 1/{d}")
                return
            self.warnings = list(getattr(out, "warnings", []) or [])
            self._publish(req, to_rgba(out.image), int(out.passes), d, final=True)
            self._event(f"generation {req.generation} 1/{d} done: {out.passes} spp "
                        f"{cam.width}x{cam.height} at {time.monotonic() - req.t0:.3f} s")
            if d == 1:
                self.jobs_finished += 1
                return
            d //= 2

    def _publish(self, req, rgba, samples, divisor, final):
        now = time.monotonic()
        with self._cond:
            if req.generation != self.generation:
                return                              # superseded meanwhile
            first = self._frame is None or self._frame.generation != req.generation
            self._serial += 1
            self._frame = Frame(self._serial, req.generation, rgba, req.rect, samples, divisor,
                                now - req.t0)
        if first:
            self._event(f"first image generation {req.generation} at {now - req.t0:.3f} s")
        if final or first or now - self._last_redraw >= REDRAW_INTERVAL:
            self._last_redraw = now
            self._redraw()


def stop_all():
    for s in list(_SESSIONS):
        s.stop()


# ---------------------------------------------------------------------------
# the RenderEngine side (mixed into PlanelightRenderEngine)

def _redraw_callback(engine) -> callable:
    """tag_redraw() through a weak reference: the worker must not keep the
    engine alive (Blender frees it when Rendered shading ends, and __del__
    then stops the session).  A freed engine raises ReferenceError."""
    ref = weakref.ref(engine)

    def redraw():
        e = ref()
        if e is None:
            return
        try:
            e.tag_redraw()
        except ReferenceError:
            pass
    return redraw


class ViewportMixin:
    """view_update / view_draw for a RenderEngine subclass."""

    def _vp_session(self) -> ViewportSession:
        s = self.__dict__.get("_planelight_vp")
        if s is None:
            s = ViewportSession(_redraw_callback(self))
            self.__dict__["_planelight_vp"] = s
        return s

    def view_update(self, context, depsgraph):
        s = self._vp_session()
        scene = depsgraph.scene
        new_geometry = s.scene is None or geometry_changed(depsgraph)
        camera, rect = view_camera(context.region, context.region_data, context.space_data, scene)
        try:
            data = export_scene(depsgraph, scene, camera=camera)
            settings = scene.planelight.to_render_settings()
            settings.samples = int(scene.planelight.preview_samples)
            settings = settings.validated()
        except (SceneError, ExportCancelled, ValueError) as err:
            s.error = str(err)
            self.update_stats("", f"Planelight | {err}")
            return
        s.error = None
        s.view_key = self._vp_view_key(context, camera, rect)
        s.restart(camera, rect, scene=data, settings=settings, new_geometry=new_geometry)

    @staticmethod
    def _vp_view_key(context, camera, rect):
        return (camera.projection.round(12).tobytes(), camera.cam_to_world.round(12).tobytes(),
                tuple(rect), context.region.width, context.region.height)

    def view_draw(self, context, depsgraph):
        s = self._vp_session()
        scene = depsgraph.scene
        camera, rect = view_camera(context.region, context.region_data, context.space_data, scene)
        key = self._vp_view_key(context, camera, rect)
        if s.scene is not None and key != s.view_key:
            s.view_key = key
            s.restart(camera, rect)
        frame = s.frame()
        if s.error:
            self.update_stats("", f"Planelight | {s.error}")
        elif frame is not None:
            res = "" if frame.divisor == 1 else f" (1/{frame.divisor} resolution)"
            self.update_stats("", f"Planelight | Sample {frame.samples}/{s.settings.samples}"
                              f"{res} | {frame.time:.1f} s" if s.settings else "")
        if frame is None or frame.generation != s.generation and frame.rect != rect:
            return                  # nothing yet, or an image of another region layout
        s.draws.append((time.monotonic(), frame.serial))
        self._vp_draw_frame(scene, frame)

    def _vp_draw_frame(self, scene, frame: Frame):
        """The frame as a float texture, drawn with the scene's colour
        management (the display space shader), as Blender's custom-engine
        template does."""
        import gpu
        from gpu_extras.presets import draw_texture_2d
        cache = self.__dict__.get("_planelight_tex")
        if cache is None or cache[0] != frame.serial:
            h, w = frame.rgba.shape[:2]
            buf = gpu.types.Buffer("FLOAT", w * h * 4, frame.rgba.reshape(-1))
            tex = gpu.types.GPUTexture((w, h), format="RGBA16F", data=buf)
            cache = (frame.serial, tex)
            self.__dict__["_planelight_tex"] = cache
        x0, y0, x1, y1 = frame.rect
        gpu.state.blend_set("ALPHA_PREMULT")
        self.bind_display_space_shader(scene)
        draw_texture_2d(cache[1], (x0, y0), x1 - x0, y1 - y0)
        self.unbind_display_space_shader()
        gpu.state.blend_set("NONE")

    def _vp_free(self):
        s = self.__dict__.pop("_planelight_vp", None)
        self.__dict__.pop("_planelight_tex", None)
        if s is not None:
            s.stop()

    def __del__(self):
        try:
            self._vp_free()
        except Exception:
            pass


def _load_pre(*_args):
    stop_all()


def register():
    if _load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_load_pre)


def unregister():
    if _load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_load_pre)
    stop_all()
