"""Drive Blender's GUI for `make test-blender-gui` (issue 14).

Run in a real window (not --background) by tools/test_blender_gui.sh:

    blender -p 0 0 W H --python bl_gui_drive.py -- RUN_DIR

on the default startup scene, with the Planelight extension installed and
enabled.  A ``bpy.app.timers`` timer steps through a script; whatever must
happen from *outside* the process (screenshots with ImageMagick's ``import
-window root``, the Esc key with ``xdotool``) is asked of the shell through
files in RUN_DIR/ipc: this script writes ``req_<n>`` ("shot NAME" or "key
KEY X Y") and waits for the shell's ``done_<n>``.

Steps: Render Properties with Planelight's panels open (shot); F12 mid-way
and finished (shots; the render saved as a linear EXR); a second F12
cancelled with Esc (shot; how long it took to stop); the 3D view in camera
view in Rendered shading until the viewport's last sample (shot; times to
the first image and to the last sample, redraw intervals, main-thread timer
gaps); a view change (shots before and after it refines); leaving Rendered
shading (the worker must end, the process CPU must go idle).  Everything
measured goes to RUN_DIR/gui.json; the shell's checker judges it.
"""
import json
import os
import sys
import threading
import time
import traceback

import bpy

RUN = sys.argv[sys.argv.index("--") + 1] if "--" in sys.argv else "/plrun-gui"
IPC = os.path.join(RUN, "ipc")
OUT = {"steps": [], "errors": []}
F12_SIZE = (480, 270)
SAMPLES = 8                   # F12 and viewport samples: the same noise per pixel
STEP_TIMEOUT = 240.0


def say(msg):
    print(f"[gui-drive {time.monotonic():.2f}] {msg}", flush=True)
    OUT["steps"].append((time.monotonic(), msg))


def planelight():
    for name, mod in sys.modules.items():
        if name.endswith(".planelight") and name.startswith("bl_ext."):
            return mod
    raise RuntimeError("the Planelight extension is not loaded")


_req = [0]


def ask(*words):
    """Ask the shell for something; returns a predicate that is True when it is done."""
    _req[0] += 1
    n = _req[0]
    tmp = os.path.join(IPC, f".req_{n:03d}")
    with open(tmp, "w") as f:
        f.write(" ".join(str(w) for w in words) + "\n")
    os.rename(tmp, os.path.join(IPC, f"req_{n:03d}"))
    return lambda: os.path.exists(os.path.join(IPC, f"done_{n:03d}"))


def window():
    return bpy.context.window_manager.windows[0]


def area_of(kind):
    for a in window().screen.areas:
        if a.type == kind:
            return a
    return None


def region_of(area, kind="WINDOW"):
    return next(r for r in area.regions if r.type == kind)


def win_to_screen(win, x, y):
    """Window coords (y up) -> screen coords (y down) of the Xvfb root."""
    return int(win.x + x), int(win.y + win.height - y)


def cpu_seconds():
    with open("/proc/self/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def open_all_panels(pl):
    """Planelight's panels open by default (re-registered without DEFAULT_CLOSED
    before the Render tab is first drawn), so one screenshot shows them all."""
    for cls in pl.ui.panels.CLASSES:
        bpy.utils.unregister_class(cls)
        cls.bl_options = set(getattr(cls, "bl_options", set())) - {"DEFAULT_CLOSED"}
        bpy.utils.register_class(cls)


def script():
    pl = planelight()
    vpmod = pl.engine.viewport
    re_mod = pl.engine.render_engine
    scene = bpy.context.scene
    win = window()
    OUT["window"] = [win.x, win.y, win.width, win.height]
    OUT["blender"] = bpy.app.version_string
    OUT["gpu"] = __import__("gpu").platform.renderer_get()

    # 1. Planelight, Render Properties with every panel open
    open_all_panels(pl)
    scene.render.engine = "PLANELIGHT"
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = *F12_SIZE, 100
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure, scene.view_settings.gamma = 0.0, 1.0
    scene.planelight.samples = SAMPLES
    scene.planelight.preview_samples = SAMPLES
    bpy.context.preferences.view.render_display_type = "WINDOW"   # closed afterwards
    props = area_of("PROPERTIES")
    props.spaces.active.context = "RENDER"
    props.tag_redraw()
    yield 1.5
    yield ask("shot", "01_render_properties")
    say("render properties shown")

    # 2. F12, mid-way and finished: the mid-way shot once the first pass of
    # 32 is in (the render's own progress reports), not after a fixed time,
    # which a fast machine can outrun
    scene.planelight.samples = 32
    progress = []
    listener = lambda fraction, text: progress.append(fraction)      # noqa: E731
    re_mod.PROGRESS_LISTENERS.append(listener)
    with bpy.context.temp_override(window=win):
        bpy.ops.render.render("INVOKE_DEFAULT")
    t0 = time.monotonic()
    yield lambda: ((progress and max(progress) >= 1.0 / 32) or time.monotonic() - t0 > 30.0
                   or (time.monotonic() - t0 > 1.0 and not bpy.app.is_job_running("RENDER")))
    OUT["f12_midway_running"] = bpy.app.is_job_running("RENDER")
    OUT["f12_midway_progress"] = max(progress) if progress else 0.0
    re_mod.PROGRESS_LISTENERS.remove(listener)
    yield ask("shot", "02_f12_midway")
    yield lambda: not bpy.app.is_job_running("RENDER")
    OUT["f12_seconds"] = time.monotonic() - t0
    OUT["f12_stats"] = dict(re_mod.LAST_STATS)
    yield 0.5
    yield ask("shot", "03_f12_done")
    say(f"F12 done in {OUT['f12_seconds']:.1f} s")

    # two F12 renders of the camera view at the viewport's sample count (two
    # seeds: their difference measures the noise), for the comparison
    scene.planelight.samples = SAMPLES
    OUT["f12_exr"] = []
    for seed in (1, 2):
        scene.planelight.seed = seed
        with bpy.context.temp_override(window=win):
            bpy.ops.render.render("INVOKE_DEFAULT")
        yield 0.2
        yield lambda: not bpy.app.is_job_running("RENDER")
        path = os.path.join(RUN, f"f12_s{seed}.exr")
        bpy.data.images["Render Result"].save_render(path, scene=scene)
        OUT["f12_exr"].append(path)
    scene.planelight.seed = 0
    say("F12 at the viewport's sample count saved (2 seeds)")

    # 3. Esc during F12
    scene.planelight.samples = 4096
    with bpy.context.temp_override(window=win):
        bpy.ops.render.render("INVOKE_DEFAULT")
    yield 2.0
    OUT["esc_running_before"] = bpy.app.is_job_running("RENDER")
    rwin = bpy.context.window_manager.windows[-1]           # the render window
    x, y = win_to_screen(rwin, rwin.width // 2, rwin.height // 2)
    t_esc = time.monotonic()
    yield ask("key", "Escape", x, y)
    t_sent = time.monotonic()
    yield lambda: not bpy.app.is_job_running("RENDER")
    OUT["esc_stop_seconds"] = time.monotonic() - t_sent
    OUT["esc_request_seconds"] = t_sent - t_esc
    OUT["esc_stats"] = dict(re_mod.LAST_STATS)
    yield 0.3
    yield ask("shot", "04_f12_after_esc")
    say(f"Esc: render stopped {OUT['esc_stop_seconds']:.2f} s after the key")
    # close the render window; the layout underneath was never touched
    for w in list(bpy.context.window_manager.windows)[1:]:
        with bpy.context.temp_override(window=w):
            bpy.ops.wm.window_close()
    yield lambda: len(bpy.context.window_manager.windows) == 1
    yield lambda: area_of("VIEW_3D") is not None
    yield 0.5

    # 4. the 3D view: camera view, Rendered shading
    v3d = area_of("VIEW_3D")
    space = v3d.spaces.active
    space.overlay.show_overlays = False
    space.show_gizmo = False
    # nothing drawn over the image: the toolbar and tool settings overlap the region
    space.show_region_toolbar = False
    space.show_region_tool_header = False
    space.show_region_ui = False
    rv3d = space.region_3d
    rv3d.view_perspective = "CAMERA"
    region = region_of(v3d)
    with bpy.context.temp_override(window=win, area=v3d, region=region):
        bpy.ops.view3d.view_center_camera()
    yield 0.5
    c0, t0 = cpu_seconds(), time.monotonic()             # idle baseline, Solid shading
    yield 2.0
    OUT["baseline_cpu_share"] = (cpu_seconds() - c0) / (time.monotonic() - t0)
    threads_before = {t.ident for t in threading.enumerate()}
    cpu0 = cpu_seconds()
    t_rendered = time.monotonic()
    space.shading.type = "RENDERED"
    gaps = []
    last = [time.monotonic()]

    def tick():                                  # main-thread responsiveness
        now = time.monotonic()
        gaps.append(now - last[0])
        last[0] = now
        return 0.02 if OUT.get("measuring", True) else None
    bpy.app.timers.register(tick, first_interval=0.02)
    yield lambda: list(vpmod._SESSIONS)
    sess = list(vpmod._SESSIONS)[0]
    yield lambda: sess.frame() is not None
    t_first = time.monotonic() - t_rendered
    yield lambda: sess.jobs_finished >= 1 and not sess.busy
    t_done = time.monotonic() - t_rendered
    OUT["measuring"] = False
    yield 0.5
    f = sess.frame()
    rect = f.rect
    frame_rect = vpmod.camera_frame_rect(region, rv3d, scene)
    draw_t = [t for t, _ in sess.draws]
    OUT["viewport"] = {
        "region": [region.x, region.y, region.width, region.height],
        "rect": list(rect), "camera_frame": list(frame_rect) if frame_rect else None,
        "first_image_s": t_first, "final_s": t_done, "samples": f.samples,
        "divisor": f.divisor, "events": [(t - t_rendered, e) for t, e in sess.events],
        "draw_intervals": [b - a for a, b in zip(draw_t, draw_t[1:])],
        "timer_gaps": gaps[1:],
        "bvh_builds": sess.bvh_builds,
        "cpu_seconds": cpu_seconds() - cpu0,
        "frame_mean_linear": [float(v) for v in f.rgba[..., :3].reshape(-1, 3).mean(0)],
    }
    say(f"viewport: first image {t_first:.2f} s, {f.samples} spp at full size "
        f"{rect[2] - rect[0]}x{rect[3] - rect[1]} in {t_done:.2f} s")
    yield ask("shot", "05_viewport_rendered")

    # 5. a view change: orbit out of the camera view
    gen = sess.generation
    rv3d.view_perspective = "PERSP"
    from mathutils import Quaternion
    rv3d.view_rotation = Quaternion((0, 0, 1), 0.35) @ rv3d.view_rotation
    region.tag_redraw()
    yield lambda: sess.generation > gen
    OUT["view_change_restarted"] = True
    yield lambda: sess.frame() is not None and sess.frame().generation > gen
    yield ask("shot", "06_viewport_after_view_change_first")
    yield lambda: sess.jobs_finished >= 2 and not sess.busy
    yield ask("shot", "07_viewport_after_view_change_refined")
    say("view change restarted the viewport render")

    # 6. leave Rendered shading: the worker must stop, the CPU go idle
    space.shading.type = "SOLID"
    yield 1.0
    alive = [t.name for t in threading.enumerate()
             if t.name == "planelight-viewport" and t.ident not in threads_before]
    OUT["left_rendered_threads"] = alive
    OUT["left_rendered_sessions"] = len(list(vpmod._SESSIONS))
    c0, t0 = cpu_seconds(), time.monotonic()
    yield 2.0
    OUT["idle_cpu_share"] = (cpu_seconds() - c0) / (time.monotonic() - t0)
    yield ask("shot", "08_solid_after_rendered")
    say(f"left Rendered: viewport threads alive {alive}, "
        f"CPU {100 * OUT['idle_cpu_share']:.0f}% of a core")


_gen = None
_waiting = [None, 0.0]


def step():
    """Timer: advance the script; a yielded float sleeps, a callable waits."""
    try:
        cond, since = _waiting
        if cond is not None:
            if not cond():
                if time.monotonic() - since > STEP_TIMEOUT:
                    raise TimeoutError("a GUI step timed out")
                return 0.05
            _waiting[0] = None
        nxt = next(_gen)
        if callable(nxt):
            _waiting[0], _waiting[1] = nxt, time.monotonic()
            return 0.05
        return float(nxt)
    except StopIteration:
        finish(ok=True)
    except Exception:
        OUT["errors"].append(traceback.format_exc())
        print(traceback.format_exc(), flush=True)
        finish(ok=False)
    return None


def finish(ok):
    OUT["ok"] = ok and not OUT["errors"]
    with open(os.path.join(RUN, "gui.json"), "w") as f:
        json.dump(OUT, f, indent=1, default=str)
    say(f"finished ok={OUT['ok']}")
    bpy.app.timers.register(lambda: bpy.ops.wm.quit_blender() and None, first_interval=0.5)


def main():
    global _gen
    os.makedirs(IPC, exist_ok=True)
    _gen = script()
    bpy.app.timers.register(step, first_interval=3.0, persistent=True)


main()
