#!/usr/bin/env python3
"""`make test-blender`, host side: check a real Blender's renders against bpy.

Runs in the venv (bpy module, the extension registered as package
``planelight`` the way tests/conftest.py does it, from the same zip the real
Blender installed when ``--zip`` is given).  Input: the run folder of
``tools/test_blender.sh`` holding ``scene.blend`` (made by the real Blender)
and that Blender's renders ``out_<METHOD>_s<k>_0001.exr``.

1. Every EXR of the real Blender: the expected size, finite, not trivial
   (mean and spread of the pixels), and Planelight's statistics in its
   header (``planelight.*`` stamp fields), so it was Planelight that rendered.
2. The same ``scene.blend`` opened with bpy (a newer Blender opens an older
   file) and rendered here with K other seeds per method, written through
   Blender's output settings to EXR as well.
3. Per method: region means (3 x 4 grid, per channel) of the K real-Blender
   renders against the K bpy renders; pass when every |difference| is below Z = 4
   combined standard errors (plus a tiny relative floor for regions that
   show only the smooth background, where both errors are ~0); each error
   is the larger of the pooled one and the spread of the K region means
   (see mean_and_se).
4. For information: bpy with the binary's seed 0, pixel by pixel.
5. Negative control: K more bpy renders with the world 3 % brighter must
   FAIL that comparison (at least one region beyond Z), so a pass means
   something.

Usage: compare_blender.py RUN_DIR [--zip ZIP] [--seeds K] [--seed-offset 1000] [--json OUT]
Exit status 0 when everything passes, 1 otherwise.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
Z_MAX = 4.0
REL_FLOOR = 1e-3
GRID = (3, 4)
CONTROL_SCALE = 1.03        # world strength of the negative control (0 = none)


def log(msg):
    print(f"[compare_blender] {msg}", flush=True)


def register_extension(zip_path=None):
    """Import the extension as package ``planelight`` and register it.

    From ``zip_path`` (its Python files unpacked, wheels left out: the venv
    has embreex and OpenEXR) so bpy runs the very code the real Blender
    installed, even while the working tree changes; else the repository.
    """
    pkg_dir = tempfile.mkdtemp(prefix="planelight_pkg_")
    if zip_path:
        import zipfile
        dest = os.path.join(pkg_dir, "planelight")
        with zipfile.ZipFile(zip_path) as z:
            for name in z.namelist():
                if not name.startswith("wheels/"):
                    z.extract(name, dest)
        if not os.path.isfile(os.path.join(dest, "__init__.py")):
            raise SystemExit(f"{zip_path}: no __init__.py at the top of the zip")
    else:
        os.symlink(REPO, os.path.join(pkg_dir, "planelight"))
    sys.path.insert(0, pkg_dir)
    import planelight
    planelight.register()
    return planelight


def read_exr(path):
    """(image (H, W, 3) row 0 bottom, header dict of strings)."""
    import OpenEXR
    from planelight.engine.core.exr_io import read_exr as _read
    with OpenEXR.File(path) as f:
        header = {k: (v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v))
                  for k, v in f.header().items()}
    return _read(path).astype(np.float64), header


def sanity(img, header, size, method):
    h, w = size[1], size[0]
    out = {"shape": list(img.shape), "finite": bool(np.isfinite(img).all()),
           "mean": float(np.nanmean(img)), "std": float(np.nanstd(img)),
           "method": header.get("planelight.method"),
           "planelight_stamp": sorted(k for k in header if k.startswith("planelight."))}
    problems = []
    if img.shape[:2] != (h, w):
        problems.append(f"size {img.shape[1]}x{img.shape[0]}, expected {w}x{h}")
    if not out["finite"]:
        problems.append("non-finite pixels")
    if not (out["mean"] > 0.01 and out["std"] > 1e-3):
        problems.append(f"trivial image (mean {out['mean']:.4g}, std {out['std']:.4g})")
    if not out["planelight_stamp"]:
        problems.append("no planelight.* fields in the EXR header (not rendered by Planelight?)")
    elif header.get("planelight.method") != method:
        problems.append(f"rendered with method {header.get('planelight.method')!r}, not {method!r}")
    out["problems"] = problems
    return out


def mean_and_se(images):
    """Region means over K renders and their standard errors, (gy, gx, 3).

    The standard error is the larger of two estimates: pooled from the
    per-pixel variances across the K renders (many degrees of freedom; it
    assumes independent pixels), and the spread of the K region means
    themselves (only K - 1 degrees of freedom, but no assumption).  Measured
    over 36 seeds of this scene, the spread of single-render region means is
    0.75 - 1.65 x the pooled estimate (mean about 1.05; the same with pixels
    grouped in 2x2 to 8x8 tiles, so no short-range correlation, rather heavy
    tails near the mirror and glass), hence the guard.
    """
    x = np.stack(images)                                   # (K, H, W, 3)
    k, H, W = x.shape[:3]
    m, v = x.mean(0), x.var(0, ddof=1)
    gy, gx = GRID
    ys = np.linspace(0, H, gy + 1).astype(int)
    xs = np.linspace(0, W, gx + 1).astype(int)
    mean = np.empty((gy, gx, 3))
    se = np.empty((gy, gx, 3))
    for i in range(gy):
        for j in range(gx):
            blk = (slice(ys[i], ys[i + 1]), slice(xs[j], xs[j + 1]))
            n = (ys[i + 1] - ys[i]) * (xs[j + 1] - xs[j])
            mean[i, j] = m[blk].reshape(-1, 3).mean(0)
            pooled = np.sqrt(v[blk].reshape(-1, 3).sum(0) / (n * n * k))
            spread = x[:, blk[0], blk[1]].reshape(k, -1, 3).mean(1).std(0, ddof=1) / np.sqrt(k)
            se[i, j] = np.maximum(pooled, spread)
    return mean, se


def compare(a_images, b_images):
    ma, sa = mean_and_se(a_images)
    mb, sb = mean_and_se(b_images)
    se = np.sqrt(sa ** 2 + sb ** 2 + (REL_FLOOR * np.abs(mb)) ** 2)
    z = np.abs(ma - mb) / np.maximum(se, 1e-12)
    return z, ma, mb, se


def render_with_bpy(blend, method, seeds, out_dir, strength_scale=1.0, tag="bpy"):
    import bpy
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    if strength_scale != 1.0:
        bg = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
        bg.inputs["Strength"].default_value *= strength_scale
    scene.render.engine = "PLANELIGHT"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    paths = []
    for seed in seeds:
        scene.planelight.method = method
        scene.planelight.seed = seed
        scene.render.filepath = os.path.join(out_dir, f"{tag}_{method}_s{seed}")
        t0 = time.monotonic()
        bpy.ops.render.render(write_still=True)
        path = scene.render.filepath + ".exr"
        if not os.path.isfile(path):
            raise SystemExit(f"bpy render wrote no {path}")
        log(f"{tag} {bpy.app.version_string}: {method} seed {seed} in "
            f"{time.monotonic() - t0:.1f} s -> {os.path.basename(path)}")
        paths.append(path)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--seeds", type=int, default=None, help="bpy renders per method "
                    "(default: as many as the real Blender made)")
    ap.add_argument("--seed-offset", type=int, default=1000,
                    help="bpy seeds are offset+k, so they are independent of the binary's k")
    ap.add_argument("--json", default=None)
    ap.add_argument("--zip", default=None, help="the extension zip the real Blender installed "
                    "(default: import the repository itself)")
    args = ap.parse_args(argv)

    run = os.path.abspath(args.run_dir)
    with open(os.path.join(run, "scene.json")) as f:
        scene_info = json.load(f)
    size = scene_info["size"]
    pkg = register_extension(args.zip)
    log(f"extension code from {args.zip or REPO} ({os.path.dirname(pkg.__file__)})")
    import bpy
    report = {"binary_blender": scene_info["blender"], "bpy": bpy.app.version_string,
              "z_max": Z_MAX, "rel_floor": REL_FLOOR, "grid": list(GRID), "methods": {}}
    ok = True
    out_dir = os.path.join(run, "bpy")
    os.makedirs(out_dir, exist_ok=True)
    for method, variants in scene_info["variants"].items():
        rep = {"binary": [], "bpy": []}
        bin_imgs = []
        for name in variants:
            stem = os.path.splitext(name)[0].replace("scene_", "out_", 1)
            hits = sorted(glob.glob(os.path.join(run, stem + "_*.exr")))
            if not hits:
                log(f"FAIL {method}: the real Blender wrote no {stem}_*.exr")
                ok = False
                rep["binary"].append({"file": stem, "problems": ["missing"]})
                continue
            img, hdr = read_exr(hits[0])
            s = sanity(img, hdr, size, method)
            s["file"] = os.path.basename(hits[0])
            rep["binary"].append(s)
            if s["problems"]:
                ok = False
                log(f"FAIL {s['file']}: {'; '.join(s['problems'])}")
            else:
                log(f"ok   {s['file']}: finite, mean {s['mean']:.4f}, std {s['std']:.4f}, "
                    f"planelight.method {s['method']} in the header")
            bin_imgs.append(img)
        k = args.seeds or len(variants)
        seeds = [args.seed_offset + i for i in range(k)]
        bpy_imgs = []
        for path in render_with_bpy(os.path.join(run, "scene.blend"), method, seeds, out_dir):
            img, hdr = read_exr(path)
            s = sanity(img, hdr, size, method)
            s["file"] = os.path.relpath(path, run)
            rep["bpy"].append(s)
            if s["problems"]:
                ok = False
                log(f"FAIL {s['file']}: {'; '.join(s['problems'])}")
            bpy_imgs.append(img)
        if len(bin_imgs) >= 2 and len(bpy_imgs) >= 2 and all(
                im.shape == bin_imgs[0].shape for im in bin_imgs + bpy_imgs):
            z, ma, mb, se = compare(bin_imgs, bpy_imgs)
            rel = np.abs(ma - mb) / np.maximum(np.abs(mb), 1e-12)
            rep.update(z=z.round(3).tolist(), binary_means=ma.round(5).tolist(),
                       bpy_means=mb.round(5).tolist(), combined_se=se.round(6).tolist(),
                       z_max_found=float(z.max()), rel_diff_max=float(rel.max()),
                       rel_se_median=float(np.median(se / np.maximum(np.abs(mb), 1e-12))),
                       passed=bool((z < Z_MAX).all()),
                       k_binary=len(bin_imgs), k_bpy=len(bpy_imgs))
            i = np.unravel_index(np.argmax(z), z.shape)
            log(f"{method}: {len(bin_imgs)} x Blender {scene_info['blender']} vs "
                f"{len(bpy_imgs)} x bpy {bpy.app.version_string}: max z {z.max():.2f} "
                f"(region {i[0]},{i[1]} channel {'RGB'[i[2]]}: {ma[i]:.4f} vs {mb[i]:.4f}, "
                f"se {se[i]:.4f}), median z {np.median(z):.2f}, max rel diff {rel.max():.2%}, "
                f"median rel se {rep['rel_se_median']:.2%} -> "
                f"{'PASS' if rep['passed'] else 'FAIL'} (Z < {Z_MAX})")
            ok &= rep["passed"]
            # Information, not a pass criterion: bpy with the binary's own seed 0.
            # Planelight is deterministic per seed, so with equal inputs the two
            # Blenders (and their Embree builds) may well agree to the bit.
            same = read_exr(render_with_bpy(os.path.join(run, "scene.blend"), method, [0],
                                            out_dir, tag="sameseed")[0])[0]
            d = np.abs(same - bin_imgs[0])
            rep["same_seed"] = {"seed": 0, "max_abs_diff": float(d.max()),
                                "identical_pixel_share": float((d.max(axis=2) == 0).mean())}
            log(f"{method}: same seed 0 under bpy vs the real Blender: max |diff| "
                f"{d.max():.3g}, {rep['same_seed']['identical_pixel_share']:.1%} of pixels identical")
            if CONTROL_SCALE:
                # Negative control: the same bpy renders with the world 3 % brighter
                # must be told apart, or the comparison proves nothing.
                ctl = [read_exr(p)[0] for p in render_with_bpy(
                    os.path.join(run, "scene.blend"), method, seeds, out_dir,
                    strength_scale=CONTROL_SCALE, tag="control")]
                zc = compare(bin_imgs, ctl)[0]
                rep["control"] = {"strength_scale": CONTROL_SCALE, "z_max_found": float(zc.max()),
                                  "share_regions_z_over_max": float((zc >= Z_MAX).mean()),
                                  "detected": bool((zc >= Z_MAX).any())}
                log(f"{method}: negative control (world strength x {CONTROL_SCALE}): max z "
                    f"{zc.max():.2f}, {rep['control']['share_regions_z_over_max']:.0%} of "
                    f"region/channels over {Z_MAX} -> "
                    f"{'detected' if rep['control']['detected'] else 'NOT DETECTED (test too weak)'}")
                ok &= rep["control"]["detected"]
        else:
            log(f"FAIL {method}: not enough comparable renders")
            rep["passed"] = False
            ok = False
        report["methods"][method] = rep
    report["passed"] = bool(ok)
    path = args.json or os.path.join(run, "compare.json")
    with open(path, "w") as f:
        json.dump(report, f, indent=1)
    log(f"report: {path}")
    log("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
