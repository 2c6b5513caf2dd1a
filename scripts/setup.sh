#!/usr/bin/env bash
# Create or reuse the project's environments. Idempotent: a second run installs
# nothing when the requirements are already satisfied.
#   .venv            Python 3.11, bpy 4.5 LTS, xatlas, embreex, test tools
#   .venv-blender5   Python 3.11, bpy 5.0.1 (the API-drift smoke run); skipped
#                    when SHADOW_MAPS_NO_BLENDER5=1
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

python311="${PYTHON311:-}"
if [ -z "$python311" ]; then
  for candidate in python3.11 python3; do
    if command -v "$candidate" >/dev/null 2>&1 &&
       "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      python311="$candidate"; break
    fi
  done
fi
[ -n "$python311" ] || { echo "setup: Python 3.11 is required (bpy wheels are cp311); set PYTHON311" >&2; exit 1; }

make_env() {  # make_env <dir> <requirements file>
  local dir="$1" req="$2" stamp="$1/.requirements.sha"
  local want; want="$(sha256sum "$req" | cut -d' ' -f1)"
  if [ -x "$dir/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    echo "setup: reusing $dir"
    return
  fi
  # an environment whose creation was interrupted has a python but no pip: make it again
  if ! { [ -x "$dir/bin/python" ] && "$dir/bin/python" -m pip --version >/dev/null 2>&1; }; then
    rm -rf "$dir"
    "$python311" -m venv "$dir"
  fi
  "$dir/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
  echo "$want" > "$stamp"
  echo "setup: $dir ready"
}

make_env .venv requirements-dev.txt
if [ "${SHADOW_MAPS_NO_BLENDER5:-0}" != "1" ]; then
  make_env .venv-blender5 requirements-blender5.txt
fi

# npm packages of the glTF tests (Khronos validator, three.js, playwright-core to drive
# the system's Chromium) into .node/ (ignored); skipped when npm is missing or when
# SHADOW_MAPS_NO_NODE=1. The tests skip, with the reason, when they are absent.
npm_packages=(gltf-validator@2.0.0-dev.3.10 three@0.170.0 playwright-core@1.49.1)
if [ "${SHADOW_MAPS_NO_NODE:-0}" != "1" ] && command -v npm >/dev/null 2>&1; then
  missing=0
  for spec in "${npm_packages[@]}"; do
    name="${spec%@*}"; version="${spec##*@}"
    manifest=".node/node_modules/$name/package.json"
    if [ ! -f "$manifest" ] || ! grep -q "\"version\": \"$version\"" "$manifest"; then
      missing=1
    fi
  done
  if [ "$missing" = "1" ]; then
    mkdir -p .node
    npm install --silent --no-audit --no-fund --no-save --prefix .node "${npm_packages[@]}"
    echo "setup: .node ready"
  else
    echo "setup: reusing .node"
  fi
  command -v chromium >/dev/null 2>&1 ||
    echo "setup: chromium is not installed (apt-get install -y chromium): the three.js test will skip"
fi
