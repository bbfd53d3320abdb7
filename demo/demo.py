"""Render the default scene with Planelight, headless (``make demo``).

    .venv/bin/python demo/demo.py --exr out/demo.exr --png out/demo.png
        [--samples 128] [--resolution 480x270] [--seed 0] [--method BIDIR]

Builds the scene by code (``scenekit.recipes.demo``), registers the extension the
way Blender imports an installed one (the repository as package
``planelight`` through a symlink in a temporary folder), renders with
``bpy.ops.render.render()`` while printing progress, then writes
- the EXR: linear scene radiance, through ``engine.core.exr_io.write_exr``;
- the PNG: through Blender's colour management (the scene's view transform,
  AgX by default), exactly as the image editor shows the render.
"""
import argparse
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
if REPO not in sys.path:
    sys.path.insert(0, REPO)                 # scenekit


def import_extension():
    """Import the repository as the package ``planelight`` (like Blender does)."""
    pkg_dir = tempfile.mkdtemp(prefix="planelight_demo_")
    os.symlink(REPO, os.path.join(pkg_dir, "planelight"))
    sys.path.insert(0, pkg_dir)
    import planelight
    return planelight


def parse_resolution(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution must look like 480x270, not {text!r}")
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError("resolution must be positive")
    return w, h


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--exr", default=os.path.join("out", "demo.exr"), help="linear EXR output")
    ap.add_argument("--png", default=os.path.join("out", "demo.png"),
                    help="PNG through Blender's colour management")
    ap.add_argument("--samples", type=int, default=128, help="samples per pixel")
    ap.add_argument("--resolution", type=parse_resolution, default=(480, 270),
                    help="WIDTHxHEIGHT in pixels")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--method", choices=("PATH", "LIGHT", "BIDIR", "VCM"), default="BIDIR")
    ap.add_argument("--threads", type=int, default=0, help="0 = all cores")
    args = ap.parse_args(argv)

    import bpy
    from scenekit import primitives, recipes

    planelight = import_extension()
    planelight.register()
    try:
        from planelight.engine import render_engine
        from planelight.engine.core.exr_io import write_exr

        scene = recipes.demo(primitives.new_scene(*args.resolution, linear=False))
        scene.render.engine = "PLANELIGHT"
        pl = scene.planelight
        pl.samples, pl.seed, pl.method, pl.threads = args.samples, args.seed, args.method, \
            args.threads
        print(f"Planelight demo: {args.resolution[0]}x{args.resolution[1]}, {args.samples} "
              f"samples/pixel, method {args.method}, "
              f"HDRI {primitives.shipped_world_map(recipes.DEMO_MAP)}",
              flush=True)

        t0 = time.monotonic()
        last = [-1.0]

        def show(fraction, text):
            now = time.monotonic()
            if now - last[0] >= 2.0 or fraction >= 1.0:
                last[0] = now
                print(f"  [{now - t0:6.1f} s] {100 * fraction:5.1f} %  {text}", flush=True)

        render_engine.PROGRESS_LISTENERS.append(show)
        try:
            bpy.ops.render.render()
        finally:
            render_engine.PROGRESS_LISTENERS.remove(show)
        for level, msg in render_engine.LAST_REPORTS:
            print(f"  {level}: {msg}", flush=True)
        if any(level == "ERROR" for level, _ in render_engine.LAST_REPORTS):
            return 1

        # Linear pixels out of the render result (a 32-bit EXR keeps them exact),
        # then our own EXR writer for the deliverable.
        from planelight.engine.core.exr_io import read_exr
        result = bpy.data.images["Render Result"]
        settings = scene.render.image_settings
        settings.file_format, settings.color_depth = "OPEN_EXR", "32"
        tmp = os.path.join(tempfile.mkdtemp(prefix="planelight_demo_"), "render.exr")
        result.save_render(tmp, scene=scene)
        image = read_exr(tmp)
        for path in (args.exr, args.png):
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        write_exr(args.exr, image)

        settings.file_format, settings.color_mode, settings.color_depth = "PNG", "RGB", "8"
        result.save_render(os.path.abspath(args.png), scene=scene)

        st = render_engine.LAST_STATS
        print(f"Done in {time.monotonic() - t0:.1f} s: {st.get('passes')} passes, "
              f"{st.get('samples_per_second', 0):.3g} samples/s, "
              f"{st.get('rays_per_second', 0):.3g} rays/s, "
              f"Embree share {100 * st.get('embree_share', 0):.0f} %", flush=True)
        print(f"  wrote {args.exr} (linear) and {args.png} "
              f"(view transform {scene.view_settings.view_transform})", flush=True)
    finally:
        planelight.unregister()
    return 0


if __name__ == "__main__":
    sys.exit(main())
