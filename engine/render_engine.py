"""The Blender RenderEngine: export, run the core, put pixels back (thin glue).

One call of ``render`` renders one view layer:
1. export the depsgraph (``export.py``), polling Esc; fatal input -> an
   {'ERROR'} report, and nothing else happens;
2. report the exporter's and later the core's warnings as {'WARNING'};
3. run the core with ``cancel=self.cancel_requested`` (``test_break``) and show each completed pass
   in the image editor (``update_result``), progress and stats as it goes;
4. write the final (or, after Esc, the partial) image and the statistics
   (render metadata + stats line), then ``end_result``.
"""
from __future__ import annotations

import time
from typing import List, Tuple

import numpy as np

import bpy

from . import viewport
from .export import ExportCancelled, export_scene, render_size
from .core.scene_data import SceneError
from .viewport import ViewportMixin

# Reports of the last render, newest last: (level, message).  Blender shows
# them in the UI; tests and scripts read them here.
LAST_REPORTS: List[Tuple[str, str]] = []
LAST_STATS: dict = {}
UPDATE_INTERVAL = 0.25      # seconds between progressive updates of the image editor
# Callables (fraction, text) told about progress as well as Blender: headless
# scripts (demo/demo.py) print it, since bpy shows update_stats nowhere.
PROGRESS_LISTENERS: list = []


def _tell_listeners(fraction: float, text: str):
    for fn in list(PROGRESS_LISTENERS):
        fn(fraction, text)


def _rgba(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) running estimate, row 0 bottom -> flat float32 RGBA, alpha 1."""
    img = np.asarray(image, np.float32)
    if img.shape[:2] != (height, width):
        raise ValueError(f"core returned a {img.shape[1]}x{img.shape[0]} image for a "
                         f"{width}x{height} render")
    out = np.ones((height, width, 4), np.float32)
    out[..., :3] = np.nan_to_num(img[..., :3], nan=0.0, posinf=0.0, neginf=0.0)
    return out.reshape(-1)


def border_rect(scene, width: int, height: int):
    """(x0, y0, x1, y1) pixels of the region Blender wants, y from the bottom.

    With Render Region (``use_border``) the render result covers only that
    region (as Blender computes it: border fraction x size, truncated), and
    ``begin_result`` coordinates are relative to it.  The core renders the
    whole frame; the region is cut out of it.
    """
    r = scene.render
    if not r.use_border:
        return 0, 0, width, height
    x0, x1 = int(r.border_min_x * width), int(r.border_max_x * width)
    y0, y1 = int(r.border_min_y * height), int(r.border_max_y * height)
    x0, y0 = min(max(x0, 0), width - 1), min(max(y0, 0), height - 1)
    return x0, y0, max(x1, x0 + 1), max(y1, y0 + 1)


def _stats_line(stats: dict) -> str:
    parts = []
    for k, v in stats.items():
        if isinstance(v, (list, dict, tuple)):
            continue                    # per-worker details stay in LAST_STATS
        if isinstance(v, float):
            parts.append(f"{k} {v:.4g}")
        else:
            parts.append(f"{k} {v}")
    return " | ".join(parts)


class PlanelightRenderEngine(ViewportMixin, bpy.types.RenderEngine):
    """F12 renders (``render``) and Rendered viewport shading (``view_update`` /
    ``view_draw`` from ``viewport.ViewportMixin``)."""
    bl_idname = "PLANELIGHT"
    bl_label = "Planelight"
    bl_use_preview = False
    bl_use_shading_nodes_custom = False     # materials/worlds use Blender's shader nodes
    bl_use_eevee_viewport = True            # Material Preview: EEVEE; Rendered: view_draw

    def cancel_requested(self) -> bool:
        """Esc pressed?  The one place that asks Blender, so tests can simulate Esc."""
        return bool(self.test_break())

    def _stamp(self, stats: dict):
        """Statistics into the render metadata (EXR header, image editor Metadata).

        Stamp fields must go on the engine's full render result: the one from
        ``begin_result`` is a partial result whose stamp data is not kept.
        """
        full = self.get_result()
        if full is None or not hasattr(full, "stamp_data_add_field"):
            return
        for k, v in stats.items():
            if isinstance(v, (list, dict, tuple)):
                continue
            full.stamp_data_add_field(f"planelight.{k}", f"{v:.6g}" if isinstance(v, float)
                                      else str(v))

    def _report(self, level: str, msg: str):
        LAST_REPORTS.append((level, msg))
        self.report({level}, msg)

    def render(self, depsgraph):
        LAST_REPORTS.clear()
        LAST_STATS.clear()
        scene = depsgraph.scene
        t0 = time.monotonic()

        # 1. export
        self.update_stats("", "Planelight | Exporting scene")

        def export_progress(fraction, text):
            self.update_progress(0.0)
            self.update_stats("", f"Planelight | Exporting {text}")
            _tell_listeners(0.0, f"Exporting {text}")

        try:
            data = export_scene(depsgraph, scene, cancel=self.cancel_requested,
                                progress=export_progress)
        except ExportCancelled:
            self._report("INFO", "Planelight: render cancelled during export")
            return
        except SceneError as err:
            self._report("ERROR", f"Planelight: {err}")
            return
        for w in data.warnings:
            self._report("WARNING", f"Planelight: {w}")
        for line in texture_lines(data):
            self._report("INFO", f"Planelight: {line}")
        t_export = time.monotonic() - t0

        # 2. settings and the core
        try:
            settings = scene.planelight.to_render_settings().validated()
        except ValueError as err:
            self._report("ERROR", f"Planelight: invalid settings: {err}")
            return
        try:
            from .core.renderer import render as core_render
        except ImportError as err:
            self._report("ERROR", f"Planelight: the renderer core could not be loaded ({err})")
            return

        width, height = render_size(scene)
        x0, y0, x1, y1 = border_rect(scene, width, height)

        def region_rgba(image):
            img = np.asarray(image)
            if img.shape[:2] != (height, width):
                raise ValueError(f"core returned a {img.shape[1]}x{img.shape[0]} image for "
                                 f"a {width}x{height} render")
            return _rgba(img[y0:y1, x0:x1], x1 - x0, y1 - y0)

        result = self.begin_result(0, 0, x1 - x0, y1 - y0, layer=depsgraph.view_layer.name)
        try:
            combined = result.layers[0].passes["Combined"]

            last_update = [0.0]

            def update(image):
                # progressive display: the first pass at once, then at most ~4 per second
                now = time.monotonic()
                if last_update[0] and now - last_update[0] < UPDATE_INTERVAL:
                    return
                last_update[0] = now
                combined.rect.foreach_set(region_rgba(image))
                self.update_result(result)

            def progress(fraction, stats):
                fraction = float(min(max(fraction, 0.0), 1.0))
                self.update_progress(fraction)
                self.update_stats("", f"Planelight | {stats}")
                _tell_listeners(fraction, stats)

            try:
                out = core_render(data, settings, cancel=self.cancel_requested,
                                  progress=progress, update=update)
            except Exception as err:        # keep Blender alive, say what happened
                self._report("ERROR", f"Planelight: render failed: {type(err).__name__}: {err}")
                return

            combined.rect.foreach_set(region_rgba(out.image))
            for w in getattr(out, "warnings", []) or []:
                self._report("WARNING", f"Planelight: {w}")

            # 3. statistics: metadata + stats line
            stats = {"export_s": round(t_export, 3)}
            stats.update(getattr(out, "stats", {}) or {})
            stats["passes"] = int(out.passes)
            stats["cancelled"] = bool(out.cancelled)
            LAST_STATS.update(stats)
            self._stamp(stats)
            line = _stats_line(stats)
            self.update_stats("", f"Planelight | {'Cancelled | ' if out.cancelled else ''}{line}")
            if out.cancelled:
                self._report("INFO", f"Planelight: cancelled after {out.passes} pass(es)")
        finally:
            self.end_result(result)


def texture_lines(data) -> list:
    """One info line per image texture: its name, size and memory."""
    out = []
    for t in getattr(data, "textures", []) or []:
        h, w = t.texels.shape[:2]
        out.append(f"texture '{t.name}' {w}x{h} {t.interpolation} {t.extension}: "
                   f"{t.nbytes / 2**20:.2f} MiB")
    return out


def register():
    bpy.utils.register_class(PlanelightRenderEngine)
    viewport.register()


def unregister():
    viewport.unregister()            # stops every viewport render first
    bpy.utils.unregister_class(PlanelightRenderEngine)
    from .core import workers
    workers.shutdown()               # the render worker processes end with the add-on
