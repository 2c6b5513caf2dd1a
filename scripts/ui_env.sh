#!/usr/bin/env bash
# Builds (once) a Debian trixie root with Blender 4.3, Xvfb, ImageMagick, xdotool and
# tesseract for the real-window UI test (scripts/ui_window.py,
# tests/blender/test_ui_window.py), cached in .ui-root/ beside the venvs (about
# 1.5 GB). Idempotent: each step checks what is there; a finished root
# (.ui-root/.done) is reused as it is.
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
        --include=blender,xvfb,imagemagick,xdotool,tesseract-ocr,python3-numpy,python3-pip \
        trixie "$dir" >&2
    touch "$root/.rootfs"
fi
# a root made before tesseract was in the list
if ! chroot "$dir" sh -c "command -v tesseract" >/dev/null; then
    chroot "$dir" sh -c "apt-get update && apt-get install -y --no-install-recommends \
        tesseract-ocr" >&2
fi
# xatlas and embreex for Debian's Python 3.13: the manifest's versions as cp313
# wheels from PyPI, fetched by this machine's pip (its certificates) into
# .ui-root/wheels, installed in the root offline; numpy stays Debian's.
if ! chroot "$dir" python3 -c "import xatlas, embreex" 2>/dev/null; then
    pip=(python3 -m pip)
    [ -x "$here/.venv/bin/python" ] && pip=("$here/.venv/bin/python" -m pip)
    "${pip[@]}" download --only-binary=:all: --no-deps --python-version 3.13 \
        --implementation cp --abi cp313 --platform manylinux_2_28_x86_64 \
        --platform manylinux_2_17_x86_64 -d "$root/wheels" \
        xatlas==0.0.11 embreex==4.4.0.post1 >&2
    mkdir -p "$dir/tmp/wheels"
    cp "$root"/wheels/*cp313*.whl "$dir/tmp/wheels/"
    chroot "$dir" sh -c 'python3 -m pip install --break-system-packages --no-deps \
        --no-index /tmp/wheels/*.whl' >&2
fi
touch "$root/.done"
echo "$dir"
