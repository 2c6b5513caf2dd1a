"""Bake on Farm in real Blender: the operator, the session and the CLI on a farm
started as the README says (a ``dask scheduler`` and a ``dask worker --nworkers 2``
process with nothing of the project on their path: tests/dask_farm.py)."""
import os
import re
import socket
import subprocess
import sys
import pathlib

import bpy
import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import dask_farm  # noqa: E402
from shadow_maps.addon import bake_session, cli, results, scene_io  # noqa: E402
from shadow_maps.core import executors  # noqa: E402
from helpers import image_bytes, snapshot

ROOT = pathlib.Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]     # slow: out of the fast tier


@pytest.fixture(scope="module")
def cluster_(tmp_path_factory):
    f = dask_farm.Farm(tmp_path_factory.mktemp("farm"), workers=2)
    yield f
    f.close()


@pytest.fixture
def online(monkeypatch, tmp_path):
    monkeypatch.setenv("SHADOW_MAPS_CACHE", str(tmp_path / "cache"))
    system = bpy.context.preferences.system
    old = system.use_online_access
    system.use_online_access = True
    assert bpy.app.online_access
    yield
    system.use_online_access = old


@pytest.fixture
def cornell(cornell):
    """The conftest's Cornell box at 8 cm texels (farm tests bake it several times)."""
    cornell.shadow_maps.texel_size = 0.08
    return cornell


def free_address():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"


def baked_images():
    return {o.name: image_bytes(results.baked_image(o)) for o in bpy.data.objects
            if o.type == 'MESH'}


def test_farm_bake_equals_local_bake(cornell, cluster_, online):
    objects = scene_io.target_objects(bpy.context, 'ALL')
    # the session: farm result equals the local (serial) result bit for bit
    with executors.SerialExecutor() as serial:
        local = bake_session.BakeSession(bpy.context, objects, executor=serial)
        for _ in local.steps():
            pass
        ref = local.run.result()
        local.cancel()
    session = bake_session.BakeSession(bpy.context, objects, farm=cluster_.address)
    for _ in session.steps():
        pass
    res = session.run.result()
    ran_on_farm = session.indirect.pool.ref is not None     # the indirect pass too
    session.cancel()
    assert all(a.tobytes() == b.tobytes() for a, b in zip(ref.pages, res.pages))
    assert np.array_equal(ref.side, res.side)
    assert ran_on_farm

    # the operator: same images as the local operator's bake
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    local_images = baked_images()
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    assert bpy.ops.shadow_maps.bake_farm(scheduler=cluster_.address) == {'FINISHED'}
    assert baked_images() == local_images


def test_unreachable_scheduler_is_a_clear_error_and_changes_nothing(cornell, online):
    before = snapshot()
    address = free_address()
    # bounded: the default connect timeout (5 s) applies, and the message says so
    with pytest.raises(RuntimeError, match=re.escape(f"cannot reach the farm scheduler at "
                                                     f"{address} within 5 s")):
        bpy.ops.shadow_maps.bake_farm(scheduler=address)
    assert snapshot() == before


def test_cli_scheduler_option(cornell, online, tmp_path, capsys):
    path = tmp_path / "cornell.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    address = free_address()
    assert cli.main(["bake", str(path), "--texel-size", "0.08", "--scheduler", address,
                     "--online-mode"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("shadow_maps: error:") and "cannot reach the farm scheduler" in err
    assert f"{address} within 5 s" in err          # bounded by the default connect timeout
    assert not any(results.baked_image(o) for o in bpy.data.objects if o.type == 'MESH')


def test_online_access_off_refuses_before_connecting(cornell):
    system = bpy.context.preferences.system
    system.use_online_access = False
    before = snapshot()
    with pytest.raises(RuntimeError, match="online access is disabled"):
        bpy.ops.shadow_maps.bake_farm(scheduler="tcp://127.0.0.1:8786")
    assert snapshot() == before


def test_cli_bakes_on_the_farm_as_typed(cornell, cluster_, tmp_path):
    """``python scripts/shadow_maps_cli.py bake ... --scheduler ... --online-mode``,
    in a process of its own: the maps equal a local CLI bake's, bit for bit."""
    path = tmp_path / "cornell.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    env = dict(os.environ, SHADOW_MAPS_CACHE=str(tmp_path / "cache"))
    maps = {}
    for how, extra in (("local", []), ("farm", ["--scheduler", cluster_.address,
                                               "--online-mode"])):
        out = tmp_path / how
        r = subprocess.run([sys.executable, str(ROOT / "scripts" / "shadow_maps_cli.py"),
                            "bake", str(path), "--texel-size", "0.08", "--out", str(out),
                            *extra], env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        maps[how] = {f.name: f.read_bytes() for f in sorted(out.glob("*.exr"))}
    assert maps["local"] and maps["farm"] == maps["local"]
