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
