"""Signals and interrupted rebakes on the command line (issue 32, findings 3, 4, 5, 11).

A ``bake --save`` is rebaked at another texel size and SIGINT or SIGTERM arrives at
points spread over the whole run (start-up, layout, bake, writing, the save). After
every one: exit 0, or 130 / 143 with one "cancelled" line and no traceback or
segfault; the .blend and the maps beside it are a matching pair (every object's
layout record names the page sizes its map file has); no temporary file, backup
or journal is left; and the next bake succeeds.
"""
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import bpy
import pytest

from shadow_maps.addon import results, scene_io
from shadow_maps.core import map_files

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

ROOT = pathlib.Path(__file__).resolve().parents[2]
NAMES = ("A", "B", "C")


def build(path):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    for k, name in enumerate(NAMES):
        bpy.ops.mesh.primitive_cube_add(location=(3.0 * k, 0.0, 0.0))
        bpy.context.object.name = name
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    lamp.data.energy = 500.0
    lamp.location = (2.0, -3.0, 4.0)
    bpy.context.scene.collection.objects.link(lamp)
    bpy.context.scene.shadow_maps.indirect = False
    path.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def command(blend, texel):
    return [sys.executable, str(ROOT / "scripts" / "shadow_maps_cli.py"), "bake", str(blend),
            "--texel-size", str(texel), "--direct-only", "--save"]


def matching_pair(blend):
    """Every object's layout record against the map file its image loads; the folder
    holds maps, the record and nothing else."""
    bpy.ops.wm.open_mainfile(filepath=str(blend), load_ui=False)
    sizes = []
    for name in NAMES:
        obj = bpy.data.objects[name]
        record = json.loads(obj.data[scene_io.LAYOUT_KEY])
        image = results.baked_image(obj)
        path = bpy.path.abspath(image.filepath_raw)
        assert os.path.isfile(path), path
        loaded = bpy.data.images.load(path, check_existing=False)
        want = [tuple(p[1:]) for p in record["pages"]]
        assert [tuple(loaded.size)] == want, (name, tuple(loaded.size), want)
        sizes.append(want[0])
        bpy.data.images.remove(loaded)
    folder = blend.parent / "shadow_maps" / "Scene"
    extra = [n for n in os.listdir(folder) if not n.endswith(".exr") and n != map_files.MANIFEST]
    assert not extra, extra
    return sizes


def test_sigint_and_sigterm_at_any_point_leave_a_matching_pair(tmp_path):
    blend = build(tmp_path / "scene" / "s.blend")
    t0 = time.perf_counter()
    first = subprocess.run(command(blend, 0.5), capture_output=True, text=True, timeout=120)
    full = time.perf_counter() - t0
    assert first.returncode == 0, first.stderr[-2000:]
    old = matching_pair(blend)
    outcomes = {}
    texel = 0.5
    for sig in (signal.SIGINT, signal.SIGTERM):
        for k in range(10):
            texel = 0.25 if texel == 0.5 else 0.5
            p = subprocess.Popen(command(blend, texel), stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
            time.sleep(full * (k + 0.5) / 10)
            p.send_signal(sig)
            out, err = p.communicate(timeout=120)
            assert p.returncode in (0, 128 + sig), (sig, k, p.returncode, err[-2000:])
            assert "Traceback" not in out + err, err[-2000:]
            if p.returncode:
                assert err.strip().splitlines()[-1] == "shadow_maps: cancelled", err[-2000:]
            sizes = matching_pair(blend)
            outcomes[(sig, k)] = (p.returncode, sizes != old)
            old = sizes
            if p.returncode:
                texel = 0.25 if texel == 0.5 else 0.5        # the old maps stayed
    codes = {rc for rc, _ in outcomes.values()}
    assert {130, 143} <= codes                               # both signals cancelled a run
    again = subprocess.run(command(blend, 0.25), capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr[-2000:]
    matching_pair(blend)


def test_a_second_bake_of_the_same_file_refuses_with_one_line(tmp_path):
    """Finding 11: while another run holds a .blend's bake lock (taken here as a
    ``bake --save`` takes it), a ``bake --save`` of the file exits 1 with one line and
    writes nothing; once it is free the bake runs and its maps match its .blend."""
    from shadow_maps.addon import cli_guard
    blend = build(tmp_path / "scene" / "s.blend")
    before = sorted(p.name for p in blend.parent.iterdir())
    with cli_guard.bake_lock(str(blend)):
        second = subprocess.run(command(blend, 0.5), capture_output=True, text=True,
                                timeout=120)
    assert second.returncode == 1, second.stderr[-2000:]
    lines = [l for l in second.stderr.splitlines() if l.startswith("shadow_maps:")]
    assert len(lines) == 1 and "being baked by another run" in lines[0], second.stderr
    assert sorted(p.name for p in blend.parent.iterdir()) == before
    again = subprocess.run(command(blend, 0.5), capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr[-2000:]
    matching_pair(blend)
