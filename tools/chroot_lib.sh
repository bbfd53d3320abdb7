# Shared by tools/test_blender.sh and tools/test_blender_gui.sh (sourced, not
# run): the one Debian 13 chroot both tests use, and how to run in it.
#
# Both tests need Debian trixie's own blender (4.3.x, Python 3.13, numpy 2);
# the window test adds Xvfb, Mesa, ImageMagick and xdotool.  One chroot with
# all of it (.chroot/trixie-blender, git-ignored) is built by whichever test
# runs first and reused by the other while its stamp matches, so CI pays one
# debootstrap.  The caller sets TEST_NAME, ROOT, PY, OUT, RUN_IN and
# STEP_TIMEOUT, then sources this file, which defines say/fail, checks the
# host (preflight: root, tools, the venv, the extension zip -> ZIP) and sets
# SUITE, PACKAGES, CHROOT, RUN, STAMP_NAME and STAMP_TEXT.
#
# Environment: PLANELIGHT_CHROOT (the chroot's path), PLANELIGHT_DEBIAN_MIRROR
# (else the first Debian URI of this machine's apt sources).

SUITE=trixie
# Debian's blender does not depend on numpy; the rest is the window test's.
PACKAGES=blender,python3-numpy,xvfb,xauth,libgl1-mesa-dri,imagemagick,xdotool
CHROOT="${PLANELIGHT_CHROOT:-$ROOT/.chroot/trixie-blender}"
STAMP_NAME=.planelight-chroot
STAMP_TEXT="debootstrap --variant=minbase --include=$PACKAGES $SUITE (v2)"
CHROOT_BINARIES="blender Xvfb xdotool import"
RUN="$CHROOT$RUN_IN"                # the run folder as seen from the host

T0=$SECONDS
say() { printf '[%s %4ds] %s\n' "$TEST_NAME" "$((SECONDS - T0))" "$*"; }
fail() { say "FAIL: $*" >&2; exit 1; }

preflight() {                        # the host can run the test; sets ZIP
    [ "$(id -u)" = 0 ] || fail "needs root (debootstrap, chroot, mount namespaces)"
    local tool
    for tool in unshare chroot flock timeout; do
        command -v "$tool" >/dev/null || fail "$tool not found"
    done
    [ -x "$PY" ] || fail "$PY missing: run make venv"
    local version
    version="$(sed -n 's/^version *= *"\(.*\)"/\1/p' "$ROOT/blender_manifest.toml")"
    ZIP="$ROOT/dist/planelight-$version.zip"
    [ -f "$ZIP" ] || fail "$ZIP missing: run make extension"
}

debian_mirror() {
    # First Debian archive URI of the apt sources (deb822 "URIs:" and one-line
    # "deb [opts] URI suite"), security archives left out.
    local files=() f
    for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list /etc/apt/sources.list.d/*.sources; do
        [ -f "$f" ] && files+=("$f")
    done
    [ ${#files[@]} -gt 0 ] || return 0
    sed -n -e 's/^[[:space:]]*URIs:[[:space:]]*//p' \
           -e 's/^[[:space:]]*deb[[:space:]]\{1,\}\(\[[^]]*\][[:space:]]\{1,\}\)\{0,1\}\([^[:space:]]\{1,\}\).*/\2/p' \
           "${files[@]}" | tr ' \t' '\n\n' | grep -E '^https?://' | grep -v -e '-security' \
        | grep -E '/debian/?$' | head -n 1
}

mounted_under() {                    # is anything mounted at or below $1?
    awk -v p="$1" '$2 == p || index($2, p "/") == 1 { found = 1 } END { exit !found }' /proc/self/mounts
}

chroot_has() {                       # chroot_has DIR BIN...: each /usr/bin/BIN runs in DIR
    # Tested inside the chroot: /usr/bin/import is an absolute symlink into the
    # chroot's /etc/alternatives, which a test from the host would resolve
    # against the host's own /etc.
    local dir=$1 b; shift
    for b in "$@"; do
        chroot "$dir" /usr/bin/test -x "/usr/bin/$b" || return 1
    done
}

make_chroot() {
    local mirror tmp="$CHROOT.tmp" t=$SECONDS
    mirror="${PLANELIGHT_DEBIAN_MIRROR:-$(debian_mirror)}"
    [ -n "$mirror" ] || fail "no Debian mirror found in /etc/apt/sources.list*; set PLANELIGHT_DEBIAN_MIRROR"
    if ! command -v debootstrap >/dev/null; then
        say "installing debootstrap on the host (apt-get)"
        { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap; } \
            >"$OUT/logs/apt-debootstrap.log" 2>&1 \
            || { tail -n 30 "$OUT/logs/apt-debootstrap.log" >&2; fail "could not install debootstrap"; }
    fi
    for d in "$tmp" "$CHROOT"; do
        mounted_under "$d" && fail "something is mounted under $d; not deleting it"
    done
    rm -rf "$tmp" "$CHROOT"
    say "debootstrap $SUITE (minbase, --include=$PACKAGES) from $mirror into $tmp (2-7 min)"
    if ! timeout 1800 debootstrap --variant=minbase --include="$PACKAGES" "$SUITE" "$tmp" "$mirror" \
            >"$OUT/logs/debootstrap.log" 2>&1; then
        tail -n 40 "$OUT/logs/debootstrap.log" >&2
        [ -f "$tmp/debootstrap/debootstrap.log" ] && tail -n 40 "$tmp/debootstrap/debootstrap.log" >&2
        fail "debootstrap failed (log: $OUT/logs/debootstrap.log)"
    fi
    local b
    for b in $CHROOT_BINARIES; do
        chroot_has "$tmp" "$b" || fail "debootstrap finished but /usr/bin/$b is missing in $tmp"
    done
    chroot "$tmp" apt-get clean
    ln -sf ../proc/self/mounts "$tmp/etc/mtab"          # Blender asks for the mount table
    {
        echo "$STAMP_TEXT"
        echo "mirror $mirror"
        echo "created $(date -u +%Y-%m-%dT%H:%M:%SZ) in $((SECONDS - t)) s"
        chroot "$tmp" dpkg-query -W blender python3 python3-numpy libembree4-4 xvfb \
            libgl1-mesa-dri imagemagick xdotool
    } >"$tmp/$STAMP_NAME"
    mv "$tmp" "$CHROOT"
    say "chroot ready in $((SECONDS - t)) s ($(du -sh "$CHROOT" | cut -f1))"
}

ensure_chroot() {                    # reuse a matching chroot, else build it
    mkdir -p "$(dirname "$CHROOT")"
    # One build or run at a time per chroot (the run folders live inside it).
    exec 9>"$CHROOT.lock"
    flock -w 1800 9 || fail "another test holds $CHROOT.lock"
    # shellcheck disable=SC2086
    if [ -f "$CHROOT/$STAMP_NAME" ] && [ "$(head -n 1 "$CHROOT/$STAMP_NAME")" = "$STAMP_TEXT" ] \
            && chroot_has "$CHROOT" $CHROOT_BINARIES; then
        say "reusing $CHROOT ($(sed -n 's/^created //p' "$CHROOT/$STAMP_NAME"))"
    else
        make_chroot
    fi
    sed -n '2,$p' "$CHROOT/$STAMP_NAME" | sed 's/^/    /'
}

# Run a command in the chroot, in a private mount namespace (the /proc and /dev
# mounts vanish with it), with a clean environment and HOME in the run folder.
# Extra NAME=VALUE words before the command are passed to env.
inchroot() {
    timeout "$STEP_TIMEOUT" unshare --mount --propagation private sh -c '
        r=$1; shift
        mount -t proc proc "$r/proc" && mount --rbind /dev "$r/dev" || exit 97
        exec chroot "$r" /usr/bin/env -i HOME='"$RUN_IN"'/home PATH=/usr/bin:/bin \
            LANG=C.UTF-8 TMPDIR=/tmp "$@"' sh "$CHROOT" "$@"
}

# step NAME CMD...: run, log to $OUT/logs/NAME.log, fail loudly (a traceback
# in the log fails the step too).
step() {
    local name=$1; shift
    local log="$OUT/logs/$name.log" t=$SECONDS rc=0
    "$@" >"$log" 2>&1 || rc=$?
    if [ $rc -ne 0 ] || grep -q '^Traceback' "$log"; then
        tail -n 60 "$log" >&2
        fail "$name (exit $rc; log $log)"
    fi
    say "$name: ok in $((SECONDS - t)) s"
}
