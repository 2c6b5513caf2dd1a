"""Executors (core/executors.py) and the bake through a process pool."""
import multiprocessing
import os
import time

import numpy as np
import pytest

from shadow_maps.core import bake, cluster, executors, layout
from shadow_maps.core.bake import worker as bake_worker

import scenes

import standins


def cornell_input(texel=0.02):
    sc = scenes.cornell_box()
    tris = sc.triangles / 1000.0
    T = len(tris)
    pts, off, idx = scenes.soup_polygons(tris)
    face = cluster.cluster_polygons(pts, off, idx, 5.0, 1e-6).face
    lay = layout.build_layout(pts, off, idx, face, texel, margin=2, up=(0, 1, 0))
    alb = np.where(np.arange(T)[:, None] % 3 == 0, [0.6, 0.2, 0.2], [0.7, 0.7, 0.7])
    emitters = [{"position": [0.278, 0.5, 0.28], "intensity": [1.0, 0.9, 0.8]},
                {"position": [0.1, 0.3, 0.1], "intensity": [0.2, 0.2, 0.4]}]
    return bake.BakeInput(tris, face, alb, 0.0, lay.views, lay.atlas, emitters=emitters)


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                   # a zombie is not running
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def wait_gone(pids, timeout=10.0):
    t = time.time() + timeout
    while time.time() < t and any(alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if alive(p)]


def square(x):
    return x * x


def test_serial_executor_interface():
    ex = executors.SerialExecutor()
    assert ex.submit(square, 3).result() == 9
    assert sorted(ex.map_unordered(square, range(5))) == [0, 1, 4, 9, 16]
    fut = ex.submit(int, "x")
    with pytest.raises(ValueError):
        fut.result()
    with ex:
        pass


def test_portable_maps_core_functions_to_the_alias():
    fn = executors.portable(bake_worker.worker_run)
    assert fn.__module__ == executors.ALIAS + ".bake.worker"
    assert executors.portable(square) is square
    assert executors.core_alias().__name__ == executors.ALIAS


def test_pool_serial_bit_identical_probe_and_no_leak():
    bi = cornell_input()
    ref = bake.bake(bi, executors.SerialExecutor(), irradiance=standins.shadowed_point_irradiance,
                    texels_per_task=700)
    with executors.ProcessExecutor(2) as ex:
        # the worker runs core by path: no extension package, no Blender
        probes = [f.result() for f in [ex.submit(executors.probe) for _ in range(4)]]
        for p in probes:
            assert p["package"] == executors.ALIAS
            assert not p["shadow_maps"] and not p["bpy"] and not p["bl_ext"]
            assert p["pid"] != os.getpid()
        res = bake.bake(bi, ex, irradiance=standins.shadowed_point_irradiance,
                        texels_per_task=700)
        # another task size through the pool: still the same images
        res2 = bake.bake(bi, ex, irradiance=standins.shadowed_point_irradiance,
                         texels_per_task=150)
        # same input, other irradiance on the warm pool: not served from the
        # workers' cache of the first
        res3 = bake.bake(bi, ex, irradiance=standins.point_light_irradiance,
                         texels_per_task=700)
        ref3 = bake.bake(bi, executors.SerialExecutor(),
                         irradiance=standins.point_light_irradiance, texels_per_task=700)
        assert res3.pages[0].tobytes() == ref3.pages[0].tobytes()
        assert res3.pages[0].tobytes() != res.pages[0].tobytes()
        # non-blocking steps for a modal timer
        run = bake.Bake(bi, ex, irradiance=standins.shadowed_point_irradiance,
                        texels_per_task=700)
        n = sum(1 for _ in run.steps(timeout=0.0))
        assert n >= len(run.tasks) + 1
        assert run.result().pages[0].tobytes() == ref.pages[0].tobytes()
        pids = ex.pids()
        assert 1 <= len(pids) <= 2
    # the shadowed stand-in used the tracer: the blocks shadow part of the floor
    img = ref.pages[0]
    assert ((img[..., :3] == 0).all(-1) & (img[..., 3] == 1)).sum() > 100
    assert res.n_tasks > 4 and res2.n_tasks > res.n_tasks
    for a, b, c in zip(ref.pages, res.pages, res2.pages):
        assert a.tobytes() == b.tobytes() == c.tobytes()
    assert ref.power.tobytes() == res.power.tobytes()
    assert ref.side.tolist() == res.side.tolist()
    assert wait_gone(pids) == []


def test_cancel_midway_leaves_no_worker_processes():
    bi = cornell_input(texel=0.01)
    run = bake.Bake(bi, None, irradiance=standins.point_light_irradiance,
                    texels_per_task=200)           # owns a ProcessExecutor
    assert len(run.tasks) > 50
    gen = run.steps()
    pids = []
    for k, (done, total) in enumerate(gen):
        pids = run.executor.pids() or pids
        if k == 3:
            break
    gen.close()
    assert run.cancelled and 0 < done < total
    assert pids and wait_gone(pids) == []
    assert multiprocessing.active_children() == []
    assert run.input_dir is None
    with pytest.raises(RuntimeError):
        run.result()


def test_cancel_with_a_shared_pool_keeps_the_pool():
    bi = cornell_input()
    with executors.ProcessExecutor(2) as ex:
        run = bake.Bake(bi, ex, irradiance=standins.point_light_irradiance,
                        texels_per_task=100)
        for k, _ in enumerate(run.steps()):
            if k == 2:
                break
        assert run.cancelled
        assert ex.submit(executors.probe).result()["package"]  # pool still works
        assert all(f.done() for f in run.pending) or not run.pending
        pids = ex.pids()
    assert wait_gone(pids) == []


def test_worker_errors_reach_the_caller():
    bi = cornell_input()
    bi.emitters = [{"position": [0.2, 0.2, 0.2]}]      # no intensity: KeyError
    with executors.ProcessExecutor(1) as ex:
        with pytest.raises(KeyError):
            bake.bake(bi, ex, irradiance=standins.point_light_irradiance)


def test_real_emitters_deterministic_across_pool_and_task_sizes():
    """Contract with core/emitters.py: per-point results, whatever the batch."""
    emitters = pytest.importorskip("shadow_maps.core.emitters")
    bi = cornell_input(texel=0.03)
    sc = scenes.cornell_box()
    light = np.array(sc.names)[sc.groups] == "light"
    bi.tri_emission[light] = 10.0
    bi.emitters = emitters.mesh_emitters(bi.triangles[light], bi.tri_emission[light])
    ref = bake.bake(bi, executors.SerialExecutor(), texels_per_task=10 ** 9)
    assert ref.side.tolist() == [0] * bi.n_faces
    with executors.ProcessExecutor(2) as ex:
        res = bake.bake(bi, ex, texels_per_task=40)
    assert res.n_tasks > 4 * ref.n_tasks
    assert ref.pages[0].tobytes() == res.pages[0].tobytes()


def test_workers_do_not_rerun_the_parents_main_script(tmp_path):
    """A script without a __main__ guard that imports the extension package
    (as a Blender --python script would import bpy) still gets clean workers."""
    import subprocess
    import sys
    root = executors.CORE_DIR.rsplit("/", 1)[0]
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('shadow_maps', {root + '/__init__.py'!r},"
        f" submodule_search_locations=[{root!r}])\n"
        "m = importlib.util.module_from_spec(spec); sys.modules['shadow_maps'] = m\n"
        "spec.loader.exec_module(m)\n"
        "from shadow_maps.core import executors\n"
        "with executors.ProcessExecutor(1) as ex:\n"
        "    print(ex.submit(executors.probe).result())\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    probe = eval(out.stdout.strip().splitlines()[-1])
    assert probe["package"] == executors.ALIAS and not probe["shadow_maps"]


def test_input_is_loaded_once_per_worker():
    bi = cornell_input()
    with executors.ProcessExecutor(1) as ex:
        res = bake.bake(bi, ex, irradiance=standins.point_light_irradiance,
                        texels_per_task=100)
        res = bake.bake(bi, ex, irradiance=standins.point_light_irradiance,
                        texels_per_task=100)
        info = ex.submit(bake.worker_cache_info).result()
    assert res.n_tasks > 20
    assert info["loads"] == 1 and info["cached"] == 1


_FRAGMENT = r'''
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
from checkout import alias_checkout
alias_checkout()
from shadow_maps.core import executors
def rss_mb():
    with open("/proc/self/status") as fh:
        return next(int(l.split()[1]) for l in fh if l.startswith("VmRSS")) / 1024
on = sys.argv[2] == "1" and executors.release_freed_memory()
start = rss_mb()
held = []
for _ in range(6):              # temporaries of falling size, one array kept each round
    tmp = [np.ones(4_000_000 // (k + 1)) for k in range(20)]
    held.append(np.ones(3_000_000))
    del tmp
print(on, rss_mb() - start - sum(a.nbytes for a in held) / 2**20)
'''


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs /proc (Linux)")
@pytest.mark.parametrize("on", [False, True])
def test_freed_arrays_go_back_to_the_system(tmp_path, on):
    """Measured: temporaries of a few to 32 MB freed between arrays that stay kept
    stay resident under glibc's growing mmap threshold (about 110 MB here over 137
    MB kept); with ``release_freed_memory`` they are returned (within 20 MB)."""
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = subprocess.run([sys.executable, "-c", _FRAGMENT, os.path.join(root, "scripts"),
                          "1" if on else "0"], capture_output=True, text=True, check=True)
    was_set, extra = out.stdout.split()
    if on and was_set != "True":
        pytest.skip("this C library has no mallopt")
    if on:
        assert float(extra) < 20.0
    else:
        assert float(extra) > 50.0
