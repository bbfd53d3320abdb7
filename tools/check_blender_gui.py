#!/usr/bin/env python3
"""Judge a `make test-blender-gui` run (tools/test_blender_gui.sh).

Usage: check_blender_gui.py OUT_DIR   (out/test-blender-gui: gui.json, shots/,
logs/blender.log, f12_s1.exr, f12_s2.exr).  Writes OUT_DIR/check.json and
exits non-zero on any failure.

The viewport check: the screenshot of the 3D view in Rendered shading, inside
the camera frame (inset by 4 pixels), against the two F12 renders of the same
camera at the viewport's sample count, both under the Standard view
transform (sRGB), over a 2 x 3 grid of regions and per channel:

    |screen - f12| < 4 sqrt(se_f12^2 + se_view^2) + 0.5/255

where se_f12 is the standard error of the F12 region mean, from the
per-pixel noise measured as var(f12_s1 - f12_s2) / 2 (the two seeds), and
se_view the same noise over the viewport's own pixel count (same samples
per pixel); half an 8-bit step allows for the display's quantisation (measured:
regions of plain background agree to 0.01/255, so the display rounds).  The
screenshot after the view was orbited must fail the same check (the check
can tell a wrong view).
"""
import json
import os
import re
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

GRID = (2, 3)
INSET = 4


def say(msg):
    print(f"[check_blender_gui] {msg}", flush=True)


def srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def grid_means(img, grid=GRID):
    H, W = img.shape[:2]
    ys = np.linspace(0, H, grid[0] + 1).astype(int)
    xs = np.linspace(0, W, grid[1] + 1).astype(int)
    return np.array([[img[ys[i]:ys[i + 1], xs[j]:xs[j + 1]].reshape(-1, 3).mean(0)
                      for j in range(grid[1])] for i in range(grid[0])])


def crop_inset(img, inset_frac_x, inset_frac_y):
    H, W = img.shape[:2]
    dx, dy = int(round(inset_frac_x * W)), int(round(inset_frac_y * H))
    return img[dy:H - dy, dx:W - dx]


def main():
    out = sys.argv[1]
    from PIL import Image
    from engine.core.exr_io import read_exr
    fails = []
    gui = json.load(open(os.path.join(out, "gui.json")))
    log = open(os.path.join(out, "logs", "blender.log"), errors="replace").read()
    report = {"blender": gui.get("blender"), "gpu": gui.get("gpu")}

    # 1. the console
    tracebacks = log.count("Traceback (most recent call last)")
    report["tracebacks"] = tracebacks
    if tracebacks:
        fails.append(f"{tracebacks} Python traceback(s) in the console")
    if not gui.get("ok"):
        fails.append(f"the GUI script did not finish: {gui.get('errors')}")
    shots = sorted(os.listdir(os.path.join(out, "shots")))
    report["shots"] = shots
    say(f"Blender {gui.get('blender')} on {gui.get('gpu')}; {len(shots)} screenshots; "
        f"{tracebacks} tracebacks")

    # 2. F12 and Esc
    if not gui.get("f12_midway_running"):
        fails.append("the mid-way F12 screenshot was taken after the render had ended")
    esc = gui.get("esc_stats", {})
    if not esc.get("cancelled"):
        fails.append(f"Esc did not cancel the F12 render: {esc}")
    say(f"F12 32 spp {gui.get('f12_seconds', 0):.1f} s; Esc: cancelled={esc.get('cancelled')} "
        f"after {esc.get('passes')} passes, stopped {gui.get('esc_stop_seconds', -1):.2f} s "
        f"after the key")

    # 3. the viewport against F12
    vp = gui["viewport"]
    f12 = [srgb(read_exr(p if os.path.exists(p) else os.path.join(out, os.path.basename(p))))
           for p in gui["f12_exr"]]
    H12, W12 = f12[0].shape[:2]
    noise_var = ((f12[0] - f12[1]) ** 2).reshape(-1, 3).mean(0) / 2     # per pixel, per channel
    win_x, win_y, win_w, win_h = gui["window"]
    rx, ry, rw, rh = vp["region"]
    fx0, fy0, fx1, fy1 = vp["camera_frame"]
    fw, fh = fx1 - fx0, fy1 - fy0
    ix, iy = INSET / fw, INSET / fh

    def screen_frame(name):
        img = np.asarray(Image.open(os.path.join(out, "shots", name)).convert("RGB"),
                         np.float64) / 255.0
        # region coordinates (y up) -> screenshot rows (y down)
        top = win_y + win_h - (ry + fy1)
        left = win_x + rx + fx0
        crop = img[int(round(top)):int(round(top + fh)), int(round(left)):int(round(left + fw))]
        return crop_inset(crop[::-1], ix, iy)          # rows bottom-up, like the EXR

    ref = grid_means(crop_inset((f12[0] + f12[1]) / 2, ix, iy))
    n12 = crop_inset(f12[0], ix, iy).shape[0] * crop_inset(f12[0], ix, iy).shape[1] / np.prod(GRID)
    shot = screen_frame("05_viewport_rendered.png")
    nvp = shot.shape[0] * shot.shape[1] / np.prod(GRID)
    se = np.sqrt(noise_var / (2 * n12) + noise_var / nvp)        # F12 mean of 2 seeds; viewport
    tol = 4 * se + 0.5 / 255
    got = grid_means(shot)
    err = np.abs(got - ref)
    report["viewport_vs_f12"] = {"max_abs": float(err.max()), "tolerance": tol.tolist(),
                                 "se": se.tolist(), "screen_means": got.tolist(),
                                 "f12_means": ref.tolist(), "frame_px": [fw, fh]}
    if not (err < tol).all():
        fails.append(f"viewport screenshot differs from F12: max |diff| {err.max():.4f} "
                     f"(tolerance {tol.min():.4f}..{tol.max():.4f})")
    say(f"viewport vs F12 (sRGB, {GRID[0]}x{GRID[1]} regions of the camera frame "
        f"{fw:.0f}x{fh:.0f}): max |diff| {err.max():.4f}, tolerance {tol.max():.4f} "
        f"(4 se {4 * se.max():.4f} + 0.5/255)")
    orbit = grid_means(screen_frame("07_viewport_after_view_change_refined.png"))
    werr = np.abs(orbit - ref)
    report["orbited_vs_f12_max_abs"] = float(werr.max())
    if (werr < tol).all():
        fails.append("the orbited view passes the comparison with F12: the check has no power")
    say(f"orbited view vs F12 (must fail): max |diff| {werr.max():.4f} = "
        f"{(werr / tol).max():.1f} x tolerance")

    # 4. viewport timings, restart and stop
    gaps = np.array(vp["timer_gaps"] or [0.0])
    draws = np.array(vp["draw_intervals"] or [0.0])
    report["viewport_timing"] = {
        "first_image_s": vp["first_image_s"], "final_s": vp["final_s"],
        "samples": vp["samples"], "rect": vp["rect"],
        "draw_interval_median_s": float(np.median(draws)),
        "draw_interval_max_s": float(draws.max()),
        "timer_gap_median_s": float(np.median(gaps)), "timer_gap_p95_s": float(np.percentile(gaps, 95)),
        "timer_gap_max_s": float(gaps.max()),
    }
    w, h = vp["rect"][2] - vp["rect"][0], vp["rect"][3] - vp["rect"][1]
    worker_first = next((t for t, e in vp["events"] if e.startswith("first image")), None)
    report["viewport_timing"]["worker_first_image_s"] = worker_first
    if worker_first is not None:
        say(f"the worker's first image (reduced resolution) was ready "
            f"{worker_first:.2f} s after switching; the driver saw it at "
            f"{vp['first_image_s']:.2f} s (main-thread stalls meanwhile)")
    say(f"viewport {w}x{h}: first image {vp['first_image_s']:.2f} s, {vp['samples']} spp "
        f"{vp['final_s']:.1f} s; redraws every {np.median(draws):.3f} s (median), main-thread "
        f"timer gaps median {np.median(gaps):.3f} s, p95 {np.percentile(gaps, 95):.3f} s, "
        f"max {gaps.max():.3f} s")
    if vp["samples"] < 1 or vp["divisor"] != 1:
        fails.append("the viewport did not reach full resolution")
    if not gui.get("view_change_restarted"):
        fails.append("a view change did not restart the viewport render")
    if gui.get("left_rendered_threads") or gui.get("left_rendered_sessions"):
        fails.append(f"leaving Rendered left workers: {gui.get('left_rendered_threads')}, "
                     f"{gui.get('left_rendered_sessions')} sessions")
    idle = gui.get("idle_cpu_share", 1.0)
    base = gui.get("baseline_cpu_share", 0.0)
    report["idle_cpu_share"], report["baseline_cpu_share"] = idle, base
    # Blender's own idle drawing under llvmpipe costs some CPU (the baseline in
    # Solid shading before Rendered); a viewport render still running uses
    # about a core or more (two worker threads).
    if idle > max(0.6, base + 0.4):
        fails.append(f"Blender used {100 * idle:.0f}% of a core after leaving Rendered "
                     f"(baseline {100 * base:.0f}%)")
    stops = re.findall(r"PLANELIGHT-VIEWPORT \S+ (stopped.*|worker exit)", log)
    report["viewport_log_stops"] = stops
    if not any("worker exit" in s for s in stops):
        fails.append("no 'worker exit' line from the viewport in the console")
    say(f"left Rendered: threads {gui.get('left_rendered_threads')}, CPU {100 * idle:.0f}% of a "
        f"core (before Rendered {100 * base:.0f}%); console: {stops[-2:]}")

    report["fails"] = fails
    json.dump(report, open(os.path.join(out, "check.json"), "w"), indent=1)
    for f in fails:
        say(f"FAIL {f}")
    say("ok" if not fails else f"{len(fails)} failure(s)")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
