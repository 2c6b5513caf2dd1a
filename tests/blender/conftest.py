"""Real Blender (the bpy 4.5 LTS module) with the add-on registered from the checkout.

Every test starts from an empty factory scene.
"""
import pathlib
import subprocess
import sys

import bpy
import pytest

import shadow_maps

ROOT = pathlib.Path(__file__).resolve().parents[2]
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session", autouse=True)
def addon():
    shadow_maps.register()
    yield shadow_maps
    shadow_maps.unregister()


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    yield bpy.context.scene


@pytest.fixture
def cornell(empty_scene):
    """The Cornell box sample, every mesh object a target, 4 cm texels."""
    sys.path.insert(0, str(ROOT / "sample_blends"))
    import build_samples
    scene = build_samples.build_cornell_box()
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.04
    return scene


@pytest.fixture(scope="session")
def cube_htf():
    path = SHARED_DATA / "cube.htf"
    assert path.is_file(), f"the report's cube is missing: {path}"
    return path


@pytest.fixture(scope="session")
def built_zip(tmp_path_factory):
    """The extension zip, built and validated by Blender's own tool."""
    out = tmp_path_factory.mktemp("dist")
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_extension.py"),
                             "--output-dir", str(out)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    zip_path = pathlib.Path(result.stdout.strip().splitlines()[-1])
    assert zip_path.is_file()
    return zip_path
