"""The built zip as users get it, the CLI entry, and the Blender 5.0 smoke run."""
import json
import os
import pathlib
import subprocess
import sys
import tomllib
import zipfile

import numpy as np
import pytest

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

ROOT = pathlib.Path(__file__).resolve().parents[2]
BLENDER5_PYTHON = ROOT / ".venv-blender5" / "bin" / "python"


def test_zip_contains_the_extension_and_wheels_but_no_tests(built_zip):
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "operators/htf_io.py" in names
    # every core module, the subpackages' (core/htf/, core/bake/) included
    core = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "core").rglob("*.py")
                  if "__pycache__" not in p.parts)
    assert "core/htf/__init__.py" in core and "core/bake/runner.py" in core
    assert [n for n in core if n not in names] == []
    for wheel in manifest["wheels"]:
        assert wheel.removeprefix("./") in names
    assert not [n for n in names if n.startswith(("tests/", "bench/", "sample_blends/", ".ci/"))]
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    # nothing of the working tree's hidden folders (environments, the UI test's root)
    assert not [n for n in names if n.startswith(".")], sorted({n.split("/")[0] for n in names
                                                                if n.startswith(".")})


def test_zip_installs_into_fresh_user_dir_and_imports_htf(built_zip, cube_htf, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    result = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "blender" / "install_zip_check.py"),
         str(built_zip), str(cube_htf)],
        capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    found = json.loads(result.stdout.strip().splitlines()[-1])
    assert found["install"] == ["FINISHED"] and found["import"] == ["FINISHED"]
    assert found["enabled"]
    # the operator ran from the installed copy, not from this checkout
    assert found["module_file"].startswith(str(tmp_path / "user" / "extensions" / "user_default"))
    assert (found["new_objects"], found["vertices"], found["polygons"]) == (1, 8, 12)


def run_cli(*args, python=sys.executable):
    return subprocess.run([str(python), str(ROOT / "scripts" / "shadow_maps_cli.py"), *args],
                          capture_output=True, text=True, timeout=300)


def test_cli_converts_htf_to_blend_and_back(cube_htf, tmp_path):
    blend = tmp_path / "cube.blend"
    result = run_cli("convert", str(cube_htf), str(blend))
    assert result.returncode == 0, result.stderr[-2000:]
    assert blend.is_file() and blend.stat().st_size > 0
    back = tmp_path / "cube_back.htf"
    result = run_cli("convert", str(blend), str(back))
    assert result.returncode == 0, result.stderr[-2000:]
    first = cube_htf.read_text().split()
    assert back.read_text().split()[:2] == first[:2]  # 8 points, 12 triangles


def test_cli_failure_is_exit_1_with_one_line(tmp_path):
    result = run_cli("convert", str(tmp_path / "missing.htf"), str(tmp_path / "x.blend"))
    assert result.returncode == 1
    errors = [line for line in result.stderr.splitlines() if line.startswith("shadow_maps:")]
    assert errors == [f"shadow_maps: error: {tmp_path / 'missing.htf'}: no such file"]
    bad = tmp_path / "bad.htf"
    bad.write_text("2 1\n0 0 0\n")
    result = run_cli("convert", str(bad), str(tmp_path / "x.blend"))
    assert result.returncode == 1
    assert "bad.htf:" in result.stderr
    assert not (tmp_path / "x.blend").exists()


@pytest.mark.skipif(os.environ.get("SHADOW_MAPS_NO_BLENDER5") == "1",
                    reason="Blender 5.0 environment disabled by SHADOW_MAPS_NO_BLENDER5=1")
def test_blender_5_smoke_registers_and_imports_htf(cube_htf, tmp_path):
    assert BLENDER5_PYTHON.is_file(), "run scripts/setup.sh to create .venv-blender5"
    out = tmp_path / "cube5.blend"
    result = run_cli("convert", str(cube_htf), str(out), python=BLENDER5_PYTHON)
    assert result.returncode == 0, result.stderr[-3000:]
    version = subprocess.run([str(BLENDER5_PYTHON), "-c", "import bpy; print(bpy.app.version[0])"],
                             capture_output=True, text=True).stdout.split()[-1]
    assert version == "5"
    assert out.is_file()


def test_cli_cluster_and_views_reproduce_the_report_cube(cube_htf, tmp_path):
    """htfclust + htffac on the report's cube: 6 faces and the .fac of appendix 7.3."""
    from shadow_maps.core import fac, htf
    clustered = tmp_path / "cube.htf"
    result = run_cli("cluster", str(cube_htf), str(clustered), "-w1", "-e0.001")
    assert result.returncode == 0, result.stderr[-2000:]
    soup = htf.load(clustered)
    assert soup.n_faces == 6 and sorted(soup.polygon_sizes().tolist()) == [3] * 12
    result = run_cli("views", str(clustered), "-e", "0.05")
    assert result.returncode == 0, result.stderr[-2000:]
    ours = fac.read(tmp_path / "cube.fac")
    report = fac.read(cube_htf.with_suffix(".fac"))
    assert np.array_equal(ours.reference, report.reference)
    assert np.array_equal(ours.view_point, report.view_point)
    assert np.array_equal(ours.up, report.up)


def test_cli_views_on_a_blend_writes_shadowmap_uvs(tmp_path):
    sample = tmp_path / "cornell_box.blend"
    build = subprocess.run([sys.executable, "-c",
                            "import sys; sys.path.insert(0, sys.argv[1]);"
                            "import build_samples as b; b.build_cornell_box();"
                            "import bpy; bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2])",
                            str(ROOT / "sample_blends"), str(sample)],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-2000:]
    out = tmp_path / "cornell_views.blend"
    result = run_cli("views", str(sample), str(out), "-e", "0.02")
    assert result.returncode == 0, result.stderr[-2000:]
    check = subprocess.run([sys.executable, "-c",
                            "import bpy, sys; bpy.ops.wm.open_mainfile(filepath=sys.argv[1]);"
                            "print(sorted(o.name for o in bpy.data.objects if o.type == 'MESH'"
                            " and 'ShadowMap' in o.data.uv_layers"
                            " and 'shadow_map_face' in o.data.attributes))", str(out)],
                           capture_output=True, text=True, timeout=300)
    names = eval(check.stdout.strip().splitlines()[-1])
    assert names == sorted(["floor", "ceiling", "back_wall", "left_wall", "right_wall",
                            "short_block", "tall_block", "light"])


@pytest.mark.skipif(os.environ.get("SHADOW_MAPS_NO_BLENDER5") == "1",
                    reason="Blender 5.0 environment disabled by SHADOW_MAPS_NO_BLENDER5=1")
def test_blender_5_smoke_bakes_the_cornell_box_headless(tmp_path):
    assert BLENDER5_PYTHON.is_file(), "run scripts/setup.sh to create .venv-blender5"
    build = subprocess.run([str(BLENDER5_PYTHON), str(ROOT / "sample_blends" / "build_samples.py"),
                            str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-2000:]
    result = run_cli("bake", str(tmp_path / "cornell_box.blend"), "--texel-size", "0.04",
                     "--out", str(tmp_path / "maps"), "--save", python=BLENDER5_PYTHON)
    assert result.returncode == 0, result.stderr[-3000:]
    maps = sorted(p.name for p in (tmp_path / "maps").glob("*.exr"))
    assert len(maps) == 8 and "ShadowMap floor.exr" in maps
    assert sorted(p.name for p in (tmp_path / "shadow_maps" / "Scene").glob("*.exr")) == maps


def test_cli_bake_failures_are_exit_1_with_a_reason(tmp_path):
    result = run_cli("bake", str(tmp_path / "missing.blend"))
    assert result.returncode == 1 and "missing.blend: no such file" in result.stderr
    dark = tmp_path / "dark.blend"
    made = subprocess.run([sys.executable, "-c",
                           "import bpy, sys; bpy.ops.wm.read_homefile(use_empty=True);"
                           "bpy.ops.mesh.primitive_plane_add();"
                           "bpy.ops.wm.save_as_mainfile(filepath=sys.argv[1])", str(dark)],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr[-2000:]
    result = run_cli("bake", str(dark))
    assert result.returncode == 1
    errors = [l for l in result.stderr.splitlines() if l.startswith("shadow_maps: error:")]
    assert len(errors) == 1 and "no emitters" in errors[0]
    result = run_cli("bake", str(dark), "--texel-size", "0.0001", "--memory-limit", "0.001")
    assert result.returncode == 1 and "memory budget" in result.stderr


def test_cli_bake_indirect_options(tmp_path):
    """--direct-only bakes without bounces; --bounces/--unshot reach the indirect pass,
    which prints its progress; exit 0 both times."""
    subprocess.run([str(ROOT / ".venv" / "bin" / "python"),
                    str(ROOT / "sample_blends" / "build_samples.py"), str(tmp_path)],
                   check=True, capture_output=True, timeout=300)
    blend = str(tmp_path / "cornell_box.blend")
    direct = run_cli("bake", blend, "--texel-size", "0.08", "--direct-only")
    assert direct.returncode == 0, direct.stderr[-2000:]
    assert "indirect light" not in direct.stdout
    bounced = run_cli("bake", blend, "--texel-size", "0.08", "--bounces", "2", "--unshot", "0.05")
    assert bounced.returncode == 0, bounced.stderr[-2000:]
    assert "shadow_maps: indirect light:" in bounced.stdout
    summary = [l for l in bounced.stdout.splitlines() if "Baked" in l][-1]
    assert "indirect light" in summary and "(analytic factors)" in summary
    cube = run_cli("bake", blend, "--texel-size", "0.08", "--bounces", "2", "--unshot", "0.05",
                   "--form-factors", "hemicube")
    assert cube.returncode == 0, cube.stderr[-2000:]
    assert "(hemicube)" in [l for l in cube.stdout.splitlines() if "Baked" in l][-1]
