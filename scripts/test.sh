#!/usr/bin/env bash
# Set up (or reuse) the environments, then run the tests.
#   scripts/test.sh [pytest args]          the whole suite (CI: .ci/run)
#   scripts/test.sh --fast [pytest args]   without the tests marked slow
#                                          (marked @pytest.mark.slow): core and
#                                          quick Blender tests, about 2 minutes
# The tests run on SHADOW_MAPS_TEST_WORKERS pytest-xdist workers (default 2, the
# machine's cores; 0: in this process, one after another). Tests that share a
# module- or session-scoped fixture run on one worker (--dist loadgroup, the
# groups and the longest-first order: tests/conftest.py). A later -n in the
# arguments wins: scripts/test.sh -n 0 tests/core/test_bake.py
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
tier=()
if [ "${1:-}" = "--fast" ]; then
  shift
  tier=(-m "not slow")
fi
workers="${SHADOW_MAPS_TEST_WORKERS:-2}"
parallel=()
if [ "$workers" != "0" ]; then
  parallel=(-n "$workers" --dist loadgroup)
fi
bash scripts/setup.sh
exec .venv/bin/python -m pytest -q ${parallel[@]+"${parallel[@]}"} ${tier[@]+"${tier[@]}"} "$@"
