"""Make the checkout importable as the package ``shadow_maps``; order the tests.

The repository root *is* the extension package, whatever the clone's folder is
called, so the tests load it under its real name from the checkout. Slow tests
mark themselves (``@pytest.mark.slow``, or ``pytestmark`` for a whole file):
``scripts/test.sh --fast`` (``pytest -m "not slow"``) leaves them out; the
default run keeps them.
"""
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
#: On the path once for every test: the set-up scripts (checkout), the shared
#: helpers (tests/: the farm, the furnace; tests/core, tests/blender: helpers beside
#: the tests) and the procedural scenes (sample_blends/).
for _folder in ("scripts", "tests", "tests/core", "tests/blender", "sample_blends"):
    sys.path.insert(0, str(ROOT / _folder))
from checkout import alias_checkout  # noqa: E402

alias_checkout()

#: The longest tests and fixtures first (about 20 s and more alone on a 2-core
#: machine, longest first), so that ``-n 2`` (scripts/test.sh, pytest-xdist)
#: does not end with one worker on a long test while the other idles. Node ids
#: without parameters, or a whole file.
FIRST = (
    "tests/blender/test_indirect_bake.py::test_atrium_render_matches_path_tracing",
    "tests/blender/test_world.py::test_window_room_lit_by_an_hdri_matches_cycles",
    "tests/blender/test_light_groups.py::test_two_light_groups_sum_dim_and_match_cycles",
    "tests/blender/test_ui_window.py",
    "tests/blender/test_world.py::test_ground_under_the_sky_texture_matches_cycles",
    "tests/blender/test_indirect_bake.py::test_atrium_furnace_keeps_its_energy_at_every_albedo",
    "tests/blender/test_indirect_bake.py::"
    "test_eevee_render_of_baked_cornell_box_matches_cycles_path_traced",
    "tests/blender/test_covered_texels.py::test_mounted_panel_cornell_full_bake_matches_cycles",
    "tests/core/test_indirect.py::"
    "test_no_light_under_a_resting_box_and_deterministic_whatever_the_executor",
    "tests/blender/test_extension_package.py",
    "tests/core/test_furnace.py",
    "tests/blender/test_two_sided.py",
    "tests/blender/test_cli_signals.py",
    "tests/blender/test_covered_texels.py::test_wall_lamp_shows_no_ring_against_cycles",
    "tests/blender/test_world.py::test_open_box_under_a_uniform_world_matches_cycles",
    "tests/blender/test_directional_maps.py::"
    "test_directional_maps_follow_the_sun_of_an_hdri_world",
    "tests/blender/test_bake_operator.py::test_bake_writes_maps_hooks_materials_and_is_repeatable",
    "tests/blender/test_bake_operator.py::test_process_pool_bake_from_blender_equals_in_process_bake",
    "tests/blender/test_indirect_bake.py",
    "tests/core/test_indirect.py",
    "tests/blender/test_covered_texels.py",
    "tests/blender/test_lighting_maps.py",
    "tests/core/test_farm.py",
    "tests/core/test_htf.py",
    "tests/blender/test_directional_maps.py",
    "tests/blender/test_emitters_vs_cycles.py",
)


def _rank(item):
    test = item.nodeid.split("[")[0]
    for k, key in enumerate(FIRST):
        if test == key or test.split("::")[0] == key:
            return k
    return len(FIRST)


#: Session fixtures that cost nothing to make again on the other worker.
CHEAP = frozenset({"addon", "cube_htf"})


def _shared_fixture(item):
    """The test's file if it uses a module-, package- or session-scoped fixture of
    this project's, leaving out cheap session ones (:data:`CHEAP`), else None.
    pytest's own (``tmp_path_factory``...) have an empty ``baseid``."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for name in info.names_closure:
        for fd in info.name2fixturedefs.get(name, ()):
            if fd.baseid and fd.scope != "function" and name not in CHEAP:
                return item.nodeid.split("::")[0]     # its file: they share more than one
    return None


def pytest_collection_modifyitems(config, items):
    # With pytest-xdist's --dist loadgroup (scripts/test.sh): tests that share a
    # module- or session-scoped fixture (a farm, a shared bake and render, the built
    # zip) run on one worker, so it is made once as in a serial run; the others go
    # to whichever worker is free, longest first.
    for item in items:
        shared = _shared_fixture(item)
        if shared is not None:
            item.add_marker(pytest.mark.xdist_group(shared))
    items[:] = [it for _, _, it in sorted((_rank(it), k, it) for k, it in enumerate(items))]
