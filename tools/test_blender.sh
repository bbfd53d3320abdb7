#!/usr/bin/env bash
# make test-blender: Planelight in a real Blender binary, headless.
#
# Debian 13 (trixie)'s own `blender` package (4.3.x, Python 3.13, numpy 2)
# in a chroot made with debootstrap, cached in .chroot/trixie-blender
# (git-ignored) and reused while its stamp file matches; make test-blender-gui
# uses the same chroot (tools/chroot_lib.sh).  Inside it, with a fresh HOME:
#
#   1. blender --command extension install-file -r user_default -e planelight-<v>.zip
#   2. blender --background --python bl_embree_check.py -- --render
#      which Embree the installed extension's embreex calls really go to
#      (engine/core/embree_info.py, cross-checked with LD_DEBUG=bindings) and
#      known-answer ray queries through it; a tiny render in that process
#   3. blender --background --python bl_make_scene.py -- scene.blend --seeds K
#      the test scene (scenekit.recipes.blender_check; scenekit/ is copied
#      beside the script), saved by this very Blender (one file per method/seed)
#   4. blender --background scene_<M>_s<k>.blend -E PLANELIGHT -o //out_<M>_s<k>_ -F OPEN_EXR -f 1
#      for M in PATH LIGHT and k < K (-E, -o, -F after the file, before -f:
#      Blender runs its arguments in order and -f renders at once)
#
# then, on the host, tools/compare_blender.py (venv, bpy module) checks each
# EXR (size, finite, not trivial, rendered by Planelight with the right
# method) and compares region means with K renders of the same scene.blend
# under bpy (other seeds): |difference| < 4 combined standard errors.
#
# Needs root (debootstrap, chroot, mount namespaces via unshare) and, for a
# new chroot, the Debian mirror this machine's apt uses (read from
# /etc/apt/sources.list*; PLANELIGHT_DEBIAN_MIRROR overrides it).  Any failure,
# including a failed debootstrap, exits non-zero.
#
# Environment: PLANELIGHT_CHROOT (default .chroot/trixie-blender),
# PLANELIGHT_SEEDS (6), PLANELIGHT_SAMPLES (32), PY (.venv/bin/python).
# Results: out/test-blender/ (logs, embree.json, compare.json).
set -euo pipefail

TEST_NAME=test-blender
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PY="${PY:-$ROOT/.venv/bin/python}"
SEEDS="${PLANELIGHT_SEEDS:-6}"
SAMPLES="${PLANELIGHT_SAMPLES:-32}"
WIDTH=96 HEIGHT=72
METHODS="PATH LIGHT"
STEP_TIMEOUT=600                    # seconds for any one Blender run
OUT="$ROOT/out/test-blender"
RUN_IN=/plrun                       # the run folder as seen inside the chroot

# shellcheck source=chroot_lib.sh
. "$ROOT/tools/chroot_lib.sh"
preflight

rm -rf "$OUT"
mkdir -p "$OUT/logs"

ensure_chroot

# ---------------------------------------------------------------------------
# inside the real Blender

mounted_under "$RUN" && fail "something is mounted under $RUN"
rm -rf "$RUN"
mkdir -p "$RUN/home" "$RUN/scene" "$RUN/scenekit"
cp "$ZIP" "$ROOT/tools/bl_make_scene.py" "$ROOT/tools/bl_embree_check.py" "$RUN/"
cp "$ROOT"/scenekit/*.py "$RUN/scenekit/"     # the scene builder bl_make_scene.py imports
ZIP_IN="$RUN_IN/$(basename "$ZIP")"

step blender-version inchroot blender --version
say "$(head -n 1 "$OUT/logs/blender-version.log")"

step install inchroot blender --command extension install-file -r user_default -e "$ZIP_IN"
# Judge the install by its files: the "STATUS Installed" line of install-file
# is sometimes missing from a redirected stdout (seen once in ~10 runs).
# That it is enabled shows in the next step, which needs the add-on.
EXT_DIR="$(ls -d "$RUN"/home/.config/blender/*/extensions/user_default/planelight 2>/dev/null || true)"
[ -n "$EXT_DIR" ] && [ -f "$EXT_DIR/blender_manifest.toml" ] \
    || fail "install-file left no user_default/planelight (log: $OUT/logs/install.log)"
SITE="$(ls -d "$RUN"/home/.config/blender/*/extensions/.local/lib/python3*/site-packages)"
[ -d "$SITE/embreex" ] && [ -d "$SITE/embreex.libs" ] || fail "bundled embreex wheel not unpacked into $SITE"
say "installed; wheels unpacked into ${SITE#"$CHROOT"}: $(ls "$SITE" | tr '\n' ' ')"

step embree inchroot LD_DEBUG=bindings LD_DEBUG_OUTPUT="$RUN_IN/ld" \
    blender --background --python "$RUN_IN/bl_embree_check.py" -- --render
grep '^EMBREE ' "$OUT/logs/embree.log" | tail -n 1 | cut -c 8- >"$OUT/embree.json"
"$PY" - "$OUT/embree.json" "$RUN" "$CHROOT" <<'EOF' || fail "Embree check (see $OUT/embree.json)"
# Compare embree_info's account with the dynamic linker's (LD_DEBUG=bindings).
import glob, json, os, re, sys
path, run, chroot = sys.argv[1:]
info = json.load(open(path))
bind = re.compile(r"binding file (\S+) \[\d+\] to (\S+) \[\d+\]: normal symbol `(rtc\w+)'")
linker = {}
# Only Blender's own process: its render worker processes (a plain Python, no
# Blender libraries) write ld.<their pid> files of their own.
own = os.path.join(run, f"ld.{info['pid']}") if "pid" in info else None
for fn in glob.glob(os.path.join(run, "ld.*")):
    if own is not None and fn != own:
        continue
    for line in open(fn, errors="replace"):
        m = bind.search(line)
        # embreex's own extension modules (not its bundled library, whose path
        # also runs through embreex/../embreex.libs)
        if m and os.path.basename(os.path.dirname(os.path.normpath(m.group(1)))) == "embreex":
            linker.setdefault(m.group(2), set()).add(m.group(3))
rep = info["report"]
real = lambda p: os.path.realpath(chroot + p)[len(os.path.realpath(chroot)):]
linker_targets = sorted({real(t) for t in linker})
info["ld_debug_targets"] = {real(t): sorted(s) for t, s in linker.items()}
info["ld_debug_agrees"] = linker_targets == sorted(rep["embreex_uses"])
json.dump(info, open(path, "w"), indent=1)
for lib in rep["libraries"]:
    print(f"    mapped: {lib['path']} (Embree {lib['version']})")
print(f"    embreex's rtc* calls go to: {', '.join(rep['embreex_uses'])}"
      f"{'  <- Blender/system Embree, not embreex own copy' if rep['foreign_embree'] else ''}")
print(f"    LD_DEBUG=bindings: {linker_targets} -> agrees: {info['ld_debug_agrees']}")
print(f"    known-answer ray queries: {info['checks']['n']} run, "
      f"{'all correct' if info['checks']['ok'] else 'FAILURES ' + str(info['checks']['failures'])}")
print(f"    tiny render in the same process: {info.get('render')}")
sys.exit(0 if info["checks"]["ok"] and info["ld_debug_agrees"] and info["render"]["ok"] else 1)
EOF
rm -f "$RUN"/ld.*

step scene inchroot blender --background --python "$RUN_IN/bl_make_scene.py" -- \
    "$RUN_IN/scene/scene.blend" --seeds "$SEEDS" --samples "$SAMPLES" --size "$WIDTH" "$HEIGHT"
grep '^SCENE ' "$OUT/logs/scene.log" | tail -n 1 | cut -c 7- >"$RUN/scene/scene.json"
[ -s "$RUN/scene/scene.json" ] || fail "bl_make_scene.py printed no SCENE line"

for method in $METHODS; do
    for ((k = 0; k < SEEDS; k++)); do
        blend="$RUN_IN/scene/scene_${method}_s$k.blend"
        step "render-${method}-s$k" inchroot blender --background "$blend" \
            -E PLANELIGHT -o "//out_${method}_s${k}_" -F OPEN_EXR -f 1
        [ -f "$RUN/scene/out_${method}_s${k}_0001.exr" ] || fail "no out_${method}_s${k}_0001.exr"
    done
done

# ---------------------------------------------------------------------------
# on the host: sanity of every EXR, and the statistical comparison with bpy

step compare "$PY" "$ROOT/tools/compare_blender.py" "$RUN/scene" --zip "$RUN/$(basename "$ZIP")" \
    --json "$OUT/compare.json"
grep -E '\] (FAIL|ok  |PATH|LIGHT)' "$OUT/logs/compare.log" | sed 's/^\[compare_blender\]/   /'
cp "$RUN/scene/scene.json" "$OUT/"
say "PASS (logs and reports in ${OUT#"$ROOT/"}/)"
