"""Hostile and broken input on the command line and the bake (issue 17, items 7-12).

Every CLI case runs the command as a user types it
(``python scripts/shadow_maps_cli.py ...``) on a tiny scene (a 2 m cube at 0.5 m
texels) and checks the outcome: exit 1 with one ``shadow_maps: error:`` line naming
the file, object or option, no traceback, and nothing written or changed on disk
outside what was asked. Operator cases check CANCELLED (a RuntimeError carrying the
report, in background mode) and nothing left in ``bpy.data``.
"""
import json
import math
import os
import pathlib
import shutil
import re

import bpy
import pytest

from shadow_maps.addon import cli, results
from shadow_maps.core import map_files
from helpers import TEXEL, build_cube, ok, one_error, run_cli, tree

ROOT = pathlib.Path(__file__).resolve().parents[2]


def data_counts():
    return {kind: len(getattr(bpy.data, kind))
            for kind in ("objects", "meshes", "materials", "images", "scenes")}


@pytest.fixture
def cube_blend(tmp_path):
    return build_cube(tmp_path / "scene" / "cube.blend")


def bake(blend, *extra):
    return run_cli("bake", blend, "--texel-size", TEXEL, "--direct-only", *extra)


# ---------------------------------------------------------------- 7: one line, never a traceback

@pytest.mark.parametrize("content", [b"", b"hello, not a blend\n", "truncated"])
def test_bake_of_an_empty_foreign_or_truncated_blend_is_one_line(tmp_path, cube_blend, content):
    if content == "truncated":
        content = cube_blend.read_bytes()[:2000]
    bad = tmp_path / "in" / "bad.blend"
    bad.parent.mkdir()
    bad.write_bytes(content)
    before = tree(tmp_path)
    line = one_error(run_cli("bake", bad, "--save"), str(bad))
    assert "cannot be opened as a .blend" in line
    assert tree(tmp_path) == before


@pytest.mark.parametrize("option", ["--texel-size", "--quality"])
def test_nan_options_are_refused_naming_the_option(cube_blend, option):
    before = tree(cube_blend.parent)
    one_error(run_cli("bake", cube_blend, option, "nan", "--save"), option)
    assert tree(cube_blend.parent) == before


def test_nan_vertex_coordinates_are_refused_naming_the_object(tmp_path):
    blend = build_cube(tmp_path / "nan" / "cube.blend", names=("Broken",), nan_vertex=True)
    before = tree(tmp_path)
    one_error(bake(blend, "--save", "--out", tmp_path / "maps"), "'Broken'", "not finite")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("args, option", [
    (("views", "{htf}", "-e", "0"), "-e"),
    (("views", "{htf}", "-e", "nan"), "-e"),
    (("views", "{htf}", "--max-resolution", "1"), "--max-resolution"),
    (("cluster", "{htf}", "-w", "nan"), "-w"),
    (("cluster", "{htf}", "-e", "-1"), "-e"),
])
def test_views_and_cluster_refuse_bad_numbers_naming_the_option(tmp_path, cube_htf, args,
                                                                option):
    htf = tmp_path / "cube.htf"
    shutil.copyfile(cube_htf, htf)
    before = tree(tmp_path)
    one_error(run_cli(*(a.format(htf=htf) for a in args)), f"argument {option}")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("command", [("cluster",), ("views", "-e", TEXEL)])
def test_cluster_and_views_of_a_nan_mesh_are_refused_naming_the_object(tmp_path, command):
    blend = build_cube(tmp_path / "nan" / "cube.blend", names=("Broken",), nan_vertex=True)
    out = tmp_path / "nan" / "out.blend"
    before = tree(tmp_path)
    one_error(run_cli(command[0], blend, out, *command[1:]), "'Broken'", "not finite")
    assert tree(tmp_path) == before


def test_blend_outputs_leave_no_backup_file(tmp_path, cube_blend):
    """Writing over a .blend the user named writes that file only (no ``.blend1``)."""
    out = tmp_path / "out.blend"
    ok(run_cli("views", cube_blend, out, "-e", TEXEL))
    ok(run_cli("cluster", cube_blend, out))
    ok(run_cli("convert", cube_blend, out))
    assert sorted(os.listdir(tmp_path)) == ["out.blend", "scene"]


@pytest.mark.parametrize("record", ["{not json", json.dumps({"texel_size": 0.5}),
                                    json.dumps([1, 2]), json.dumps({"texel_size": "x",
                                                                    "texels": "many"})])
def test_a_malformed_layout_record_is_ignored_not_a_traceback(tmp_path, record):
    """``mesh["shadow_maps_layout"]`` is the add-on's own cache of a layout's size: one
    that cannot be read is not trusted, and the bake makes a new one."""
    blend = build_cube(tmp_path / "rec" / "cube.blend")
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    bpy.data.objects["Cube"].data["shadow_maps_layout"] = record
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    result = ok(bake(blend, "--out", tmp_path / "maps"))
    assert "1 object(s)" in result.stdout
    assert sorted(os.listdir(tmp_path / "maps")) == [map_files.MANIFEST, "ShadowMap Cube.exr"]


def test_out_naming_an_existing_file_is_refused_before_the_bake(tmp_path, cube_blend):
    target = tmp_path / "maps.txt"
    target.write_text("my notes\n")
    before = tree(tmp_path)
    line = one_error(bake(cube_blend, "--save", "--out", target), "--out", str(target))
    assert "not a folder" in line
    assert tree(tmp_path) == before


def test_any_unexpected_error_is_one_line_naming_the_input(monkeypatch, capsys, tmp_path):
    """The guard in ``cli.main``: whatever a command raises is one line and exit 1."""
    def boom(args):
        raise ValueError("cannot convert float NaN to integer\nmore detail")
    monkeypatch.setattr(cli, "cmd_bake", boom)
    assert cli.main(["bake", str(tmp_path / "x.blend")]) == 1
    err = capsys.readouterr().err
    assert err.splitlines() == [f"shadow_maps: error: {tmp_path / 'x.blend'}: ValueError: "
                                "cannot convert float NaN to integer"]


def test_a_parse_error_is_one_line():
    result = run_cli("bake")
    line = one_error(result, "input")
    assert "usage" not in result.stderr


# ---------------------------------------------------------------- 8: bad values refused where parsed

@pytest.mark.parametrize("option, value", [
    ("--texel-size", "inf"), ("--texel-size", "0"), ("--texel-size", "-1"),
    ("--texel-size", "0.00001"), ("--bounces", "-1"), ("--bounces", "1.5"),
    ("--unshot", "-1"), ("--unshot", "0.9"), ("--memory-limit", "-1"),
    ("--memory-limit", "0"), ("--quality", "inf"), ("--quality", "0"),
])
def test_out_of_range_bake_options_are_refused_naming_the_option(cube_blend, option, value):
    before = tree(cube_blend.parent)
    line = one_error(run_cli("bake", cube_blend, option, value, "--save"), option)
    assert "memory" not in line.replace("--memory-limit", "")   # the real mistake, not a budget
    assert tree(cube_blend.parent) == before


def scene_state():
    return {"data": data_counts(),
            "uv": sorted((o.name, tuple(l.name for l in o.data.uv_layers))
                         for o in bpy.data.objects if o.type == 'MESH'),
            "keys": sorted((o.name, tuple(o.keys()), tuple(o.data.keys()))
                           for o in bpy.data.objects if o.type == 'MESH')}


@pytest.mark.parametrize("prop, value, words", [
    ("texel_size", math.nan, "Texel Size"), ("cluster_epsilon", math.nan, "Weld Distance"),
    ("shadow_quality", math.nan, "Shadow Quality"),
    ("indirect_threshold", math.nan, "Unshot Light"),
    ("cluster_angle", math.nan, "Cluster Angle"),
])
def test_operator_refuses_settings_no_bake_can_use(tmp_path, prop, value, words):
    """Values a script or a damaged file can store (Blender keeps NaN): CANCELLED with
    the setting named, the scene and bpy.data as before."""
    blend = build_cube(tmp_path / "ui" / "cube.blend")
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    setattr(bpy.context.scene.shadow_maps, prop, value)
    before, files = scene_state(), tree(tmp_path)
    with pytest.raises(RuntimeError, match=words):
        bpy.ops.shadow_maps.bake()
    assert scene_state() == before
    assert tree(tmp_path) == files


def test_operator_refuses_a_nan_texel_size_override_naming_the_object(tmp_path):
    blend = build_cube(tmp_path / "ui" / "cube.blend")
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    bpy.data.objects["Cube"].shadow_maps.texel_size = math.nan
    before, files = scene_state(), tree(tmp_path)
    with pytest.raises(RuntimeError, match="'Cube'.*Texel Size Override"):
        bpy.ops.shadow_maps.bake()
    assert scene_state() == before and tree(tmp_path) == files


def test_operator_refuses_a_nan_vertex_naming_the_object(tmp_path):
    blend = build_cube(tmp_path / "ui" / "cube.blend", names=("Broken", "Fine"),
                       nan_vertex=True)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    before, files = scene_state(), tree(tmp_path)
    with pytest.raises(RuntimeError, match="'Broken'"):
        bpy.ops.shadow_maps.bake()
    assert scene_state() == before
    assert tree(tmp_path) == files
    bpy.context.scene.shadow_maps.texel_size = float("nan")   # the panel's estimate too
    from shadow_maps.addon import estimates
    texels, _, _, _ = estimates.summary(list(bpy.context.scene.objects),
                                        bpy.context.scene.shadow_maps)
    assert texels == 0


# ---------------------------------------------------------------- 9: files only where asked

def test_bake_without_save_writes_nothing_beside_the_input(tmp_path, cube_blend):
    before = tree(cube_blend.parent)
    result = ok(bake(cube_blend))
    assert "Baked" in result.stdout
    assert tree(cube_blend.parent) == before
    ok(bake(cube_blend, "--out", tmp_path / "maps"))
    assert tree(cube_blend.parent) == before
    assert sorted(os.listdir(tmp_path / "maps")) == [map_files.MANIFEST, "ShadowMap Cube.exr"]


def test_bake_with_save_writes_the_maps_beside_the_blend(cube_blend):
    ok(bake(cube_blend, "--save"))
    folder = cube_blend.parent / "shadow_maps" / "Scene"
    assert sorted(os.listdir(folder)) == [map_files.MANIFEST, "ShadowMap Cube.exr"]
    again = tree(cube_blend.parent)
    ok(bake(cube_blend, "--save"))           # its own files are replaced, nothing else
    assert sorted(tree(cube_blend.parent)) == sorted(again)


# ---------------------------------------------------------------- 10: one file per object

def test_objects_whose_names_make_the_same_file_name_get_their_own_files(tmp_path):
    blend = build_cube(tmp_path / "names" / "cube.blend", names=("a/b", "a_b", "Cube", "cube"))
    ok(bake(blend, "--save", "--out", tmp_path / "maps"))
    folder = blend.parent / "shadow_maps" / "Scene"
    stored = sorted(n for n in os.listdir(folder) if n.endswith(".exr"))
    exported = sorted(n for n in os.listdir(tmp_path / "maps") if n.endswith(".exr"))
    assert len(stored) == len({n.casefold() for n in stored}) == 4
    assert stored == exported
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    paths = {o.name: bpy.path.abspath(results.baked_image(o).filepath)
             for o in bpy.data.objects if o.type == 'MESH'}
    assert len(set(paths.values())) == 4 and all(os.path.isfile(p) for p in paths.values())
    assert os.path.basename(paths["a_b"]) == "ShadowMap a_b.exr"
    assert os.path.basename(paths["a/b"]) == map_files.map_stem("ShadowMap a/b") + ".exr"
    assert os.path.basename(paths["Cube"]) == "ShadowMap Cube.exr"      # "cube": hashed
    # deterministic: the same names give the same files
    assert map_files.map_stem("ShadowMap a/b") == map_files.map_stem("ShadowMap a/b") != \
        "ShadowMap a_b"


def test_map_folder_plan_is_unique_case_insensitively_and_against_the_record(tmp_path):
    folder = map_files.MapFolder(tmp_path / "m", blend="one.blend")
    stems = folder.plan(["ShadowMap Cube", "ShadowMap cube", "ShadowMap a/b", "ShadowMap a_b"])
    assert len({s.casefold() for s in stems.values()}) == 4
    assert stems["ShadowMap Cube"] == "ShadowMap Cube" and stems["ShadowMap a_b"] == "ShadowMap a_b"
    folder.write([("ShadowMap Cube.exr", b"one", "ShadowMap Cube")])
    other = map_files.MapFolder(tmp_path / "m", blend="two.blend")      # another .blend here
    assert other.plan(["ShadowMap Cube"])["ShadowMap Cube"] != "ShadowMap Cube"
    assert folder.plan(["ShadowMap Cube"])["ShadowMap Cube"] == "ShadowMap Cube"


# ---------------------------------------------------------------- 11: never through a link

def test_a_planted_link_in_the_maps_folder_is_refused(tmp_path, cube_blend):
    outside = tmp_path / "outside.txt"
    outside.write_text("precious\n")
    folder = cube_blend.parent / "shadow_maps" / "Scene"
    folder.mkdir(parents=True)
    (folder / "ShadowMap Cube.exr").symlink_to(outside)
    before = tree(tmp_path)
    one_error(bake(cube_blend, "--save"), "symbolic link", "ShadowMap Cube.exr")
    assert tree(tmp_path) == before and outside.read_text() == "precious\n"


def test_a_linked_maps_folder_and_a_link_in_out_are_refused(tmp_path, cube_blend):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (cube_blend.parent / "shadow_maps").symlink_to(elsewhere, target_is_directory=True)
    before = tree(tmp_path)
    one_error(bake(cube_blend, "--save"), "symbolic link")
    assert tree(tmp_path) == before
    (cube_blend.parent / "shadow_maps").unlink()
    out = tmp_path / "maps"
    out.mkdir()
    (out / "ShadowMap Cube.exr").symlink_to(tmp_path / "outside.exr")
    before = tree(tmp_path)
    one_error(bake(cube_blend, "--out", out), "--out", "symbolic link")
    assert tree(tmp_path) == before and not (tmp_path / "outside.exr").exists()


# ---------------------------------------------------------------- 12: never over a user's file

def test_a_users_file_of_a_maps_name_is_never_overwritten(tmp_path, cube_blend):
    folder = cube_blend.parent / "shadow_maps" / "Scene"
    folder.mkdir(parents=True)
    mine = folder / "ShadowMap Cube.exr"
    mine.write_bytes(b"my own picture")
    before = tree(tmp_path)
    line = one_error(bake(cube_blend, "--save"), str(mine), "not written by Shadow Maps")
    assert "move or rename" in line
    assert tree(tmp_path) == before
    mine.unlink()
    ok(bake(cube_blend, "--save"))           # its own file: replaced on the next bake
    ok(bake(cube_blend, "--save"))
    mine.write_bytes(b"painted over")         # changed since: refused again
    before = tree(tmp_path)
    one_error(bake(cube_blend, "--save"), "has changed since")
    assert tree(tmp_path) == before


def test_a_users_file_in_out_is_never_overwritten(tmp_path, cube_blend):
    out = tmp_path / "maps"
    out.mkdir()
    (out / "ShadowMap Cube.exr").write_bytes(b"mine")
    before = tree(tmp_path)
    one_error(bake(cube_blend, "--save", "--out", out), "--out", "not written by Shadow Maps")
    assert tree(tmp_path) == before          # refused before the bake: the .blend unchanged too


def test_operator_refuses_a_users_file_and_leaves_the_scene_and_data(tmp_path, cube_blend):
    folder = cube_blend.parent / "shadow_maps" / "Scene"
    folder.mkdir(parents=True)
    (folder / "ShadowMap Cube.exr").write_bytes(b"mine")
    bpy.ops.wm.open_mainfile(filepath=str(cube_blend))
    before, files = scene_state(), tree(tmp_path)
    with pytest.raises(RuntimeError, match="not written by Shadow Maps"):
        bpy.ops.shadow_maps.bake()
    assert scene_state() == before and tree(tmp_path) == files


def test_a_refusal_found_only_when_the_maps_are_stored_leaves_nothing_behind(tmp_path,
                                                                            cube_blend):
    """A file planted while the bake runs (after the check at the start): the bake
    stops before the scene changes and its new images are removed."""
    bpy.ops.wm.open_mainfile(filepath=str(cube_blend))
    from shadow_maps.addon import bake_session
    objects = [bpy.data.objects["Cube"]]
    session = bake_session.BakeSession(bpy.context, objects)
    for _ in session.steps():
        pass
    folder = cube_blend.parent / "shadow_maps" / "Scene"
    folder.mkdir(parents=True)
    (folder / "ShadowMap Cube.exr").write_bytes(b"mine")
    before, files = scene_state(), tree(tmp_path)
    with pytest.raises(bake_session.BakeError, match="not written by Shadow Maps"):
        session.finish()
    assert scene_state() == before and tree(tmp_path) == files


def test_maps_of_the_blends_own_bake_without_a_record_are_its_own(tmp_path, cube_blend):
    """Maps written before the record existed (or with the record deleted): the files the
    .blend's baked images load are the add-on's; an unreadable record is refused."""
    ok(bake(cube_blend, "--save"))
    record = cube_blend.parent / "shadow_maps" / "Scene" / map_files.MANIFEST
    record.unlink()
    ok(bake(cube_blend, "--save"))
    assert record.is_file()
    record.write_text("{broken")
    before = tree(tmp_path)
    one_error(bake(cube_blend, "--save"), str(record), "unreadable record")
    assert tree(tmp_path) == before


# ---------------------------------------------------------------- the energy ledger

def test_bake_prints_where_the_bounced_light_went(tmp_path):
    """Two cubes side by side: what one reflects towards the other lands, the rest
    leaves into the (black) world.  The ledger's shares add up to the power shot,
    and nearly nothing is lost (the bounds: shares to 0.05 %, as printed; lost
    under 1 %)."""
    blend = build_cube(tmp_path / "two.blend", names=("A", "B"))
    result = ok(run_cli("bake", blend, "--texel-size", TEXEL, "--bounces", "4"))
    line = next(l for l in result.stdout.splitlines() if l.startswith("shadow_maps: bounced"))
    shares = [float(x) for x in re.findall(r"([-\d.]+) %", line)]
    received, world, other, lost = shares
    assert abs(sum(shares) - 100.0) < 0.05, line
    assert 1.0 < received < 50.0 and world > 50.0 and other == 0.0, line
    assert abs(lost) < 1.0, line
