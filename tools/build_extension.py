#!/usr/bin/env python3
"""Build dist/planelight-<version>.zip with Blender's own extension builder.

Steps (``make extension`` runs this with the venv python):

1. Read ``blender_manifest.toml``.  Its ``wheels`` list is the single source of
   truth: the distributions, pinned versions, CPython versions and platforms
   to fetch are all derived from the listed file names.
2. ``pip download --only-binary=:all: --no-deps --platform ... --python-version
   ...`` each (python, platform) group into ``wheels/`` (skipped for the files
   already present, so a second run works offline).
3. Check that every listed wheel exists, that each listed platform has a wheel
   of every distribution for every CPython version, and that no wheel needs a
   runtime dependency other than numpy (Blender ships numpy) that is not
   bundled too.
4. ``blender_ext.py build`` (shipped inside the bpy wheel under
   ``bpy/<ver>/scripts/addons_core/bl_pkg/cli/``) into ``dist/``, then
   ``blender_ext.py validate`` on the zip.

Usage: python tools/build_extension.py [--no-download] [--output-dir dist]
Prints the wheels with their sizes and, as the last line, the zip path.
Exit status 0 on success, 3 if a needed wheel could not be downloaded.
"""
from __future__ import annotations

import argparse
import glob
import importlib.util
import os
import re
import subprocess
import sys
import tomllib
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Blender platform name -> the pip --platform tag used to fetch it.  pip treats
# a tag as "this or older", so manylinux_2_28 also accepts manylinux_2_27
# wheels, and macosx_13_0 accepts 11.0 and 12.0 wheels (embreex 4.4.0.post1
# has no arm64 wheel for macOS older than 13).
PIP_PLATFORM = {
    "linux-x64": "manylinux_2_28_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_13_0_arm64",
}
# How a wheel's platform tag maps back to a Blender platform.
WHEEL_PLATFORM_RE = [
    (re.compile(r"manylinux.*_x86_64$"), "linux-x64"),
    (re.compile(r"^win_amd64$"), "windows-x64"),
    (re.compile(r"^macosx_\d+_\d+_arm64$"), "macos-arm64"),
]
# Exit status when the wheels cannot be downloaded (e.g. no network), so
# callers such as the install test can tell it apart from a broken build.
EXIT_DOWNLOAD_FAILED = 3
# Runtime dependencies Blender provides itself.
PROVIDED_BY_BLENDER = {"numpy"}


def log(msg: str) -> None:
    print(f"[build_extension] {msg}", flush=True)


def normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def parse_wheel_name(filename: str):
    """(distribution, version, python tag, platform tag) of a wheel file name."""
    stem = os.path.basename(filename)
    if not stem.endswith(".whl"):
        raise ValueError(f"not a wheel: {filename}")
    parts = stem[:-4].split("-")
    if len(parts) == 6:          # with a build tag
        dist, ver, _build, py, _abi, plat = parts
    elif len(parts) == 5:
        dist, ver, py, _abi, plat = parts
    else:
        raise ValueError(f"unexpected wheel file name: {filename}")
    return dist, ver, py, plat


def blender_platforms_of(plat_tag: str) -> set[str]:
    out = set()
    for tag in plat_tag.split("."):
        for rx, name in WHEEL_PLATFORM_RE:
            if rx.search(tag):
                out.add(name)
    return out


def find_blender_ext() -> str:
    env = os.environ.get("BLENDER_EXT_PY")
    if env:
        return env
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("bpy is not installed in this python; run `make venv` first "
                         "or set BLENDER_EXT_PY to blender_ext.py")
    hits = []
    for loc in spec.submodule_search_locations:
        hits += glob.glob(os.path.join(loc, "*", "scripts", "addons_core", "bl_pkg",
                                       "cli", "blender_ext.py"))
    if not hits:
        raise SystemExit("blender_ext.py not found inside the bpy package")
    return sorted(hits)[-1]


def wheel_requires(path: str) -> list[str]:
    """Unconditional Requires-Dist names from a wheel's METADATA."""
    with zipfile.ZipFile(path) as z:
        meta = [n for n in z.namelist() if n.endswith(".dist-info/METADATA")]
        text = z.read(meta[0]).decode("utf-8", "replace")
    names = []
    for line in text.splitlines():
        if not line.startswith("Requires-Dist:"):
            continue
        req = line.split(":", 1)[1].strip()
        if ";" in req and "extra" in req.split(";", 1)[1]:
            continue                       # optional extras (tests etc.)
        m = re.match(r"[A-Za-z0-9_.\-]+", req)
        if m:
            names.append(normalize(m.group(0)))
    return names


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source-dir", default=ROOT)
    ap.add_argument("--output-dir", default=None, help="default: <source>/dist")
    ap.add_argument("--no-download", action="store_true",
                    help="fail instead of downloading missing wheels")
    args = ap.parse_args(argv)

    src = os.path.abspath(args.source_dir)
    out_dir = os.path.abspath(args.output_dir or os.path.join(src, "dist"))
    with open(os.path.join(src, "blender_manifest.toml"), "rb") as f:
        manifest = tomllib.load(f)
    pkg_id, version = manifest["id"], manifest["version"]
    platforms = manifest.get("platforms") or []
    wheels = manifest.get("wheels") or []
    if not wheels:
        raise SystemExit("blender_manifest.toml lists no wheels")

    # What to fetch, derived from the listed file names.
    pins: dict[str, str] = {}                 # dist -> version
    groups: set[tuple[str, str]] = set()     # (python version, blender platform)
    listed: dict[str, str] = {}               # file name -> manifest entry
    for w in wheels:
        dist, ver, py, plat = parse_wheel_name(w)
        if pins.setdefault(normalize(dist), ver) != ver:
            raise SystemExit(f"two versions of {dist} listed")
        m = re.fullmatch(r"cp(\d)(\d+)", py)
        if not m:
            raise SystemExit(f"{w}: expected a CPython-specific wheel, got {py}")
        bps = blender_platforms_of(plat)
        if not bps:
            raise SystemExit(f"{w}: platform tag {plat} matches no Blender platform")
        for bp in bps:
            if bp not in platforms:
                raise SystemExit(f"{w}: platform {bp} is not in manifest platforms {platforms}")
            groups.add((f"{m.group(1)}.{m.group(2)}", bp))
        listed[os.path.basename(w)] = w

    pythons = sorted({g[0] for g in groups})
    for py in pythons:                        # completeness: every dist x python x platform
        for bp in platforms:
            for dist in pins:
                ok = any(normalize(parse_wheel_name(n)[0]) == dist
                         and parse_wheel_name(n)[2] == "cp" + py.replace(".", "")
                         and bp in blender_platforms_of(parse_wheel_name(n)[3])
                         for n in listed)
                if not ok:
                    raise SystemExit(f"manifest lists no {dist} wheel for Python {py} on {bp}")

    wheel_dir = os.path.join(src, "wheels")
    os.makedirs(wheel_dir, exist_ok=True)
    missing = [n for n in listed if not os.path.exists(os.path.join(wheel_dir, n))]
    if missing:
        if args.no_download:
            raise SystemExit("missing wheels (and --no-download): " + ", ".join(missing))
        specs = [f"{d}=={v}" for d, v in sorted(pins.items())]
        for py, bp in sorted(groups):
            cmd = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check",
                   "--quiet", "--only-binary=:all:", "--no-deps",
                   "--platform", PIP_PLATFORM[bp], "--python-version", py,
                   "-d", wheel_dir, *specs]
            log(" ".join(cmd[1:]))
            if subprocess.run(cmd).returncode != 0:
                log("pip download failed (offline?)")
                return EXIT_DOWNLOAD_FAILED
        still = [n for n in listed if not os.path.exists(os.path.join(wheel_dir, n))]
        if still:
            got = sorted(os.listdir(wheel_dir))
            raise SystemExit("pip did not produce the listed wheels: " + ", ".join(still)
                             + "\nwheels/ holds: " + ", ".join(got)
                             + "\nupdate the `wheels` list in blender_manifest.toml")
    else:
        log("all listed wheels present in wheels/, no download")

    # Runtime dependencies must be bundled, except what Blender ships.
    bundled = set(pins)
    for n in sorted(listed):
        for req in wheel_requires(os.path.join(wheel_dir, n)):
            if req not in bundled and req not in PROVIDED_BY_BLENDER:
                raise SystemExit(f"{n} requires {req}, which is neither bundled nor part of Blender")

    total = 0
    log("bundled wheels:")
    for n in sorted(listed):
        size = os.path.getsize(os.path.join(wheel_dir, n))
        total += size
        log(f"  {size / 1e6:8.2f} MB  {n}")
    log(f"  {total / 1e6:8.2f} MB  total")

    blender_ext = find_blender_ext()
    os.makedirs(out_dir, exist_ok=True)
    zip_path = os.path.join(out_dir, f"{pkg_id}-{version}.zip")
    if os.path.exists(zip_path):
        os.remove(zip_path)
    log(f"builder: {blender_ext}")
    subprocess.run([sys.executable, blender_ext, "build", "--source-dir", src,
                    "--output-filepath", zip_path], check=True)
    subprocess.run([sys.executable, blender_ext, "validate", zip_path], check=True)

    with zipfile.ZipFile(zip_path) as z:
        names = z.namelist()
    bad = [n for n in names if n.split("/", 1)[0] in
           {".venv", ".git", "tests", "bench", "demo", "scenekit", "tools", "out", "dist",
            ".chroot"}]
    if bad:
        raise SystemExit(f"zip contains development files: {bad[:5]}")
    absent = [n for n in listed if f"wheels/{n}" not in names]
    if absent:
        raise SystemExit(f"zip lacks listed wheels: {absent}")
    log(f"{zip_path}: {os.path.getsize(zip_path) / 1e6:.2f} MB, {len(names)} files")
    print(zip_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
