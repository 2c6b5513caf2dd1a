"""Settings checked wherever they come from (issue 32, findings 7 and 9; issue 36 item 6):
one table (addon/limits.py) gives the panel's limits, the CLI's and the bake's check
of values a file or a script stored past the panel's clamp."""
import math
import os
import stat
import pathlib
import subprocess
import sys

import bpy
import pytest

from shadow_maps.addon import cli, cli_common, limits

ROOT = pathlib.Path(__file__).resolve().parents[2]


def scene_with_cube(path=None):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.mesh.primitive_cube_add()
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    lamp.location = (2.0, -3.0, 4.0)
    bpy.context.scene.collection.objects.link(lamp)
    settings = bpy.context.scene.shadow_maps
    settings.objects, settings.texel_size, settings.indirect = 'ALL', 0.5, False
    if path is not None:
        bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return settings


def test_the_panels_limits_are_the_tables():
    rna = bpy.types.Scene.bl_rna.properties["shadow_maps"].fixed_type.properties
    for name, lim in limits.SCENE.items():
        want = limits.bounds(name)                 # angles: the table's degrees in radians
        assert rna[name].hard_min == pytest.approx(want["min"]), name
        if math.isfinite(lim.high):
            assert rna[name].hard_max == pytest.approx(want["max"]), name
        if lim.angle:
            assert rna[name].hard_max == pytest.approx(math.radians(lim.high)), name


@pytest.mark.parametrize("name", sorted(limits.SCENE))
def test_a_value_stored_past_the_limit_is_refused_naming_the_setting(name):
    """Finding 7: a value the panel clamps, written as the stored ID property (as a
    damaged file or a script holds it), is refused before anything is allocated."""
    settings = scene_with_cube()
    lim = limits.SCENE[name]
    bad = (int(lim.high) * 1000 + 1 if lim.integer else lim.high * 10) \
        if math.isfinite(lim.high) else (lim.low / 10 if lim.low > 0 else -1.0)
    settings[name] = math.radians(bad) if lim.angle else bad   # angles are stored in radians
    n_images = len(bpy.data.images)
    with pytest.raises(RuntimeError) as err:
        bpy.ops.shadow_maps.bake()
    shown = f"{bad:.6g}" if isinstance(bad, float) else repr(bad)
    assert f"{lim.label} is {shown}: it must be" in str(err.value), str(err.value)
    assert len(bpy.data.images) == n_images


def test_cli_refuses_edge_samples_stored_in_the_blend(tmp_path):
    """Finding 7 as the audit met it: ``edge_samples = 100000`` stored in a .blend."""
    path = tmp_path / "s.blend"
    settings = scene_with_cube()
    settings["edge_samples"] = 100000
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "shadow_maps_cli.py"), "bake",
                        str(path), "--direct-only"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    errors = [l for l in r.stderr.splitlines() if l.startswith("shadow_maps: error:")]
    assert len(errors) == 1 and "Edge Samples is 100000" in errors[0], r.stderr


@pytest.mark.parametrize("text,want", [
    ("Error: ValueError: face 0 is bad", "ValueError: face 0 is bad"),
    ("ValueError: margin must be positive", "ValueError: margin must be positive"),
    ("Error: Python: Traceback (most recent call last):\n  File x\nValueError: invalid "
     "address", "ValueError: invalid address"),
])
def test_one_line_reasons_keep_the_error_class_whole(text, want):
    """Finding 9: "ValueError: face 0" was shown as "Valueface 0"."""
    assert cli_common.first_line(RuntimeError(text)) == want


def run_cli(*args):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "shadow_maps_cli.py"),
                           *map(str, args)], capture_output=True, text=True, timeout=120)


def test_views_refuses_a_planted_link_at_the_implied_fac(tmp_path):
    """Finding 8: ``views cube.htf`` wrote through a link planted at ``cube.fac``."""
    from shadow_maps.core import htf
    import numpy as np
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    soup = htf.PolygonSoup.grouped(pts, np.array([0, 3, 6]), np.array([0, 1, 2, 0, 2, 3]),
                                   np.zeros(2, np.int64), np.zeros(2, np.int64))
    htf.dump(soup, tmp_path / "cube.htf")
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (tmp_path / "cube.fac").symlink_to(victim)
    r = run_cli("views", tmp_path / "cube.htf", "-e", "0.5")
    assert r.returncode == 1 and "symbolic link" in r.stderr and "Traceback" not in r.stderr
    assert victim.read_text() == "keep" and (tmp_path / "cube.fac").is_symlink()
    (tmp_path / "cube.fac").unlink()
    old = os.umask(0o022)
    try:
        r = run_cli("views", tmp_path / "cube.htf", "-e", "0.5")
    finally:
        os.umask(old)
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE((tmp_path / "cube.fac").stat().st_mode) == 0o644     # finding 10


def test_preview_to_a_read_only_folder_is_refused_before_the_bake(tmp_path):
    """Finding 9: ``--preview`` into a folder that cannot be written failed only after
    the whole bake; now before it, in one line naming the option."""
    path = tmp_path / "s.blend"
    scene_with_cube(path)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        r = run_cli("bake", path, "--direct-only", "--preview", ro / "p.png")
    finally:
        ro.chmod(0o700)
    assert r.returncode == 1 and "--preview" in r.stderr and "not writable" in r.stderr
    assert "Baked" not in r.stdout and "bake " not in r.stdout


def test_writing_many_objects_reports_progress_and_looks_materials_up_once():
    """Finding 12: the writing phase said nothing for minutes and looked every image's
    material up in all materials (quadratic). Now it reports progress (every
    ``line_seconds``, 5 s by default; 0 here: every object and image), and one
    :class:`results.MaterialIndex` serves every hook-up."""
    from shadow_maps.addon import bake_session, results, scene_io
    scene_with_cube()
    for k in range(11):
        bpy.ops.mesh.primitive_cube_add(location=(3.0 * (k + 1), 0.0, 0.0))
    objects = scene_io.target_objects(bpy.context, 'ALL', bakeable=True)
    session = bake_session.BakeSession(bpy.context, objects, pack=True)
    for _ in session.steps():
        pass
    lines = []
    session.on_line, session.line_seconds = lines.append, 0.0
    session.finish()
    hooked = [l for l in lines if "hooked up" in l]
    made = [l for l in lines if "images made" in l]
    assert len(hooked) == len(made) == len(objects)
    assert hooked[-1] == f"writing the maps: {len(objects) - 1} of {len(objects)} objects hooked up"
    index = results.MaterialIndex()
    for obj in objects:
        image = results.baked_image(obj)
        assert [m.name for m in index.of(image)] == [obj.material_slots[0].material.name]


def test_an_in_process_command_leaves_the_signal_handlers_as_it_found_them(tmp_path):
    """The command's SIGINT / SIGTERM handlers go when it returns: an ignored SIGTERM
    left behind is inherited by every process started later (a pool that can no
    longer be terminated)."""
    import signal
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    assert cli.main(["bake", str(tmp_path / "missing.blend")]) == 1
    assert {s: signal.getsignal(s) for s in before} == before
