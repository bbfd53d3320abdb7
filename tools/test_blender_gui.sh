#!/usr/bin/env bash
# make test-blender-gui: Planelight in a real Blender *window* (issue 14).
#
# Debian 13's blender 4.3 under Xvfb (Mesa llvmpipe OpenGL) in the debootstrap
# chroot make test-blender uses, .chroot/trixie-blender (tools/chroot_lib.sh:
# git-ignored, reused while its stamp matches; its package list has xvfb,
# xauth, Mesa's DRI drivers, ImageMagick and xdotool for this test).  Inside
# it, with a fresh HOME:
#
#   1. blender --command extension install-file -r user_default -e planelight-<v>.zip
#      and the preferences saved without the splash screen (one background run)
#   2. Xvfb, then `blender -p 0 0 W H --python bl_gui_drive.py` on the default
#      startup scene; the script sequences the GUI with bpy.app.timers and asks
#      this shell (files in ipc/) for screenshots (ImageMagick `import -window
#      root`; bpy.ops.screen.screenshot is black under llvmpipe) and for the Esc
#      key (xdotool), all from outside Blender's process
#
# then, on the host, tools/check_blender_gui.py judges the run: no Python
# traceback in the console, F12 mid-way/finished/Esc seen, the viewport's
# screenshot inside the camera frame matches the F12 render of the same view
# within a tolerance derived from the measured noise (and the orbited view
# does not), leaving Rendered ended the worker and the CPU went idle.
#
# Needs root (debootstrap, chroot, unshare).  Environment: PLANELIGHT_CHROOT
# (default .chroot/trixie-blender), PY (.venv/bin/python).
# Results: out/test-blender-gui/ (screenshots, logs, gui.json, check.json).
set -euo pipefail

TEST_NAME=test-blender-gui
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PY="${PY:-$ROOT/.venv/bin/python}"
SCREEN_W=1280 SCREEN_H=800
STEP_TIMEOUT=900                    # seconds for any one step
OUT="$ROOT/out/test-blender-gui"
RUN_IN=/plrun-gui

# shellcheck source=chroot_lib.sh
. "$ROOT/tools/chroot_lib.sh"
preflight

rm -rf "$OUT"
mkdir -p "$OUT/logs" "$OUT/shots"

ensure_chroot

mounted_under "$RUN" && fail "something is mounted under $RUN"
rm -rf "$RUN"
mkdir -p "$RUN/home" "$RUN/ipc" "$RUN/shots"
cp "$ZIP" "$ROOT/tools/bl_gui_drive.py" "$RUN/"

# The GUI session, run inside the chroot: Xvfb, Blender in a window, and this
# loop serving the driver's requests (screenshots, keys) from outside Blender.
cat >"$RUN/gui_session.sh" <<'EOS'
#!/bin/sh
RUN=$1 W=$2 H=$3
export DISPLAY=:99
rm -f /tmp/.X11-unix/X99 /tmp/.X99-lock
Xvfb :99 -screen 0 "${W}x${H}x24" -nolisten tcp +extension GLX >"$RUN/xvfb.log" 2>&1 &
XPID=$!
i=0
while [ ! -S /tmp/.X11-unix/X99 ] && [ $i -lt 100 ]; do sleep 0.1; i=$((i + 1)); done
[ -S /tmp/.X11-unix/X99 ] || { echo "Xvfb did not start"; cat "$RUN/xvfb.log"; exit 3; }
PLANELIGHT_VIEWPORT_LOG=1 blender -p 0 0 "$W" "$H" --python "$RUN/bl_gui_drive.py" -- "$RUN" \
    >"$RUN/blender.log" 2>&1 &
BPID=$!
n=1
while kill -0 $BPID 2>/dev/null; do
    req=$(printf '%s/ipc/req_%03d' "$RUN" $n)
    if [ -f "$req" ]; then
        set -- $(cat "$req")
        rc=0
        case $1 in
            shot) import -window root "$RUN/shots/$2.png" || rc=$? ;;
            key) { xdotool mousemove "$3" "$4" && xdotool key "$2"; } || rc=$? ;;
            *) rc=2 ;;
        esac
        echo "$(date +%s.%N) $* -> $rc"
        echo $rc >"$(printf '%s/ipc/done_%03d' "$RUN" $n)"
        n=$((n + 1))
    else
        sleep 0.05
    fi
done
wait $BPID
rc=$?
kill $XPID 2>/dev/null
wait $XPID 2>/dev/null
exit $rc
EOS
chmod +x "$RUN/gui_session.sh"

step blender-version inchroot blender --version
say "$(head -n 1 "$OUT/logs/blender-version.log")"
step install inchroot blender --command extension install-file -r user_default -e "$RUN_IN/$(basename "$ZIP")"
step prefs inchroot blender --background --python-expr \
    "import bpy; bpy.context.preferences.view.show_splash = False; bpy.ops.wm.save_userpref()"
t_gui=$SECONDS
rc=0
inchroot "$RUN_IN/gui_session.sh" "$RUN_IN" "$SCREEN_W" "$SCREEN_H" >"$OUT/logs/session.log" 2>&1 || rc=$?
cp "$RUN/blender.log" "$RUN/xvfb.log" "$OUT/logs/" 2>/dev/null || true
cp "$RUN"/shots/*.png "$OUT/shots/" 2>/dev/null || true
cp "$RUN/gui.json" "$RUN"/f12_s*.exr "$OUT/" 2>/dev/null || true
[ $rc -eq 0 ] || { tail -n 60 "$OUT/logs/blender.log" >&2; fail "GUI session (exit $rc; logs in $OUT/logs)"; }
say "GUI session: $((SECONDS - t_gui)) s, $(ls "$OUT/shots" | wc -l) screenshots"
step check "$PY" "$ROOT/tools/check_blender_gui.py" "$OUT"
sed -n 's/^\[check_blender_gui\] /    /p' "$OUT/logs/check.log"
say "PASS (screenshots and reports in ${OUT#"$ROOT/"}/)"
