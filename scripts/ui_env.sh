#!/usr/bin/env bash
# Builds (once) a Debian trixie root with Blender 4.3, Xvfb and ImageMagick for the
# real-window UI test (tests/blender/test_ui_window.py), cached in .ui-root/ beside
# the venvs. Idempotent: a finished root (.ui-root/.done) is reused as it is.
# Needs root and Debian's package mirror; installs mmdebstrap with apt-get if missing.
# Usage: bash scripts/ui_env.sh            -> prints the root's path
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
root="${SHADOW_MAPS_UI_ROOT:-$here/.ui-root}"
dir="$root/trixie"
if [ -f "$root/.done" ]; then echo "$dir"; exit 0; fi
command -v mmdebstrap >/dev/null || apt-get install -y mmdebstrap >&2
mkdir -p "$root"
if [ ! -f "$root/.rootfs" ]; then
    rm -rf "$dir"
    mmdebstrap --variant=apt \
        --include=blender,xvfb,imagemagick,xdotool,python3-numpy,python3-pip,x11-utils \
        trixie "$dir" >&2
    touch "$root/.rootfs"
fi
# xatlas and embreex for Debian's Python 3.13 (cp313 wheels from PyPI), into the
# root's site-packages; numpy stays Debian's.
if ! chroot "$dir" python3 -c "import xatlas, embreex" 2>/dev/null; then
    chroot "$dir" python3 -m pip install --break-system-packages --no-deps \
        --only-binary=:all: xatlas embreex >&2
fi
touch "$root/.done"
echo "$dir"
