#!/usr/bin/env bash
# Set up (or reuse) the environments, then run the tests.
#   scripts/test.sh [pytest args]          the whole suite (CI: .ci/run)
#   scripts/test.sh --fast [pytest args]   without the tests marked slow
#                                          (tests/conftest.py SLOW): core and
#                                          quick Blender tests, about 3 minutes
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
tier=()
if [ "${1:-}" = "--fast" ]; then
  shift
  tier=(-m "not slow")
fi
bash scripts/setup.sh
exec .venv/bin/python -m pytest -q ${tier[@]+"${tier[@]}"} "$@"
