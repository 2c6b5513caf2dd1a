"""Farm baking (core/farm.py, core/task_cache.py) on a farm started as the README
says: a ``dask scheduler`` and a ``dask worker --nworkers 2`` process, with
nothing of the project on their path (tests/dask_farm.py).

Task executions are counted on the workers (``farm.worker_stats`` read back
with ``client.run``), not assumed.
"""
import importlib.util
import io
import os
import pathlib
import re
import signal
import socket
import sys
import threading
import time
import zipfile

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import dask_farm  # noqa: E402
from shadow_maps.core import bake, direct, emitters, executors, farm  # noqa: E402
from shadow_maps.core import plain, map_points, packed_keys, task_cache  # noqa: E402

from inputs import cornell_scene, room_with_box, selection_input  # noqa: E402

IRR = direct.direct_irradiance
pytestmark = pytest.mark.timeout(180)


# -- scenes ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def scene():
    return cornell_scene()


@pytest.fixture(scope="module")
def full(scene):
    return selection_input(scene, range(scene[1].max() + 1))


@pytest.fixture(scope="module")
def local_maps(full):
    return bake.bake(full, executors.SerialExecutor(), irradiance=IRR)


@pytest.fixture(scope="module")
def cluster_(tmp_path_factory):
    f = dask_farm.Farm(tmp_path_factory.mktemp("farm"), workers=2)
    yield f
    f.close()


@pytest.fixture
def executor(cluster_, tmp_path):
    ex = farm.DaskExecutor(cluster_.address, cache=None)
    ex.client.wait_for_workers(2, timeout=30)
    yield ex
    ex.shutdown()


def executions(ex):
    return sum(s["tasks"] for s in ex.worker_stats().values())


def same_maps(a, b):
    return (all(x.tobytes() == y.tobytes() for x, y in zip(a.pages, b.pages))
            and np.array_equal(a.side, b.side) and a.power.tobytes() == b.power.tobytes())


# -- tests ----------------------------------------------------------------------
def test_cluster_bake_equals_local_bake_bit_for_bit(executor, full, local_maps):
    assert executor.address.startswith("tcp://127.0.0.1:")
    n0 = executions(executor)
    res = bake.bake(full, executor, irradiance=IRR)
    assert same_maps(res, local_maps)
    assert executions(executor) - n0 == res.n_tasks == local_maps.n_tasks
    loads = [s["scene_loads"] for s in executor.worker_stats().values()]
    assert all(n <= 1 for n in loads)          # the scene reaches each worker once


def test_task_values_do_not_depend_on_face_index_or_atlas(scene, full):
    # face k of a selection is another index (and atlas place) in the full bake
    faces = [7, 2, 5, 0]
    sub = selection_input(scene, faces)
    assert not np.array_equal(sub.atlas.offset, full.atlas.offset[faces])
    ctx_full, ctx_sub = bake.Context(full, IRR), bake.Context(sub, IRR)
    for k, f in enumerate(faces):
        ru, rv = (int(x) for x in sub.views.resolution[k])
        a = bake.run_task(bake.Task(0, (k,), (0,), (rv,), ru * rv), ctx_sub)
        b = bake.run_task(bake.Task(0, (f,), (0,), (rv,), ru * rv), ctx_full)
        assert np.array_equal(packed_keys.key_parts(a.keys)[1:], packed_keys.key_parts(b.keys)[1:])
        for name in ("tri", "bary", "inside", "interior", "radiance", "luma"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (f, name)


def submit_keys(ex, bi):
    """The farm keys of a bake's tasks (computed as its submission does)."""
    run = bake.Bake(bi, ex, irradiance=IRR)
    sh = plain.hash_plain(farm.scene_plain(bi))
    irr = plain.to_plain(IRR)
    keys = []
    for t in run.tasks:
        hashes = [farm.spec_hash(farm.face_spec(bi, f, np.flatnonzero(bi.tri_face == f)))
                  for f in t.faces]
        keys.append(farm.task_key(ex.env, sh, hashes, list(zip(t.row0, t.row1)), 1.0, irr,
                                  ex.secret))
    return keys


def test_overlapping_selections_run_each_shared_task_once(cluster_, scene, full, local_maps):
    a_faces, b_faces = [0, 1, 2, 3, 4, 5, 6], [9, 8, 7, 6, 5, 4, 3]   # 4 faces shared
    inputs = [selection_input(scene, a_faces), selection_input(scene, b_faces)]
    exs = [farm.DaskExecutor(cluster_.address, cache=None) for _ in inputs]
    try:
        exs[0].client.wait_for_workers(2, timeout=30)
        keys = [submit_keys(ex, bi) for ex, bi in zip(exs, inputs)]
        shared = set(keys[0]) & set(keys[1])
        assert len(shared) >= 4 and len(set(keys[0])) == len(keys[0])
        n0 = executions(exs[0])
        runs = [bake.Bake(bi, ex, irradiance=IRR) for ex, bi in zip(exs, inputs)]
        gate = threading.Barrier(2)
        out = [None, None]

        def drive(k):
            gen = runs[k].steps()
            next(gen)                         # prepared, nothing submitted yet
            gate.wait()
            for _ in gen:
                pass
            out[k] = runs[k].result()
        threads = [threading.Thread(target=drive, args=(k,)) for k in (0, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        distinct = len(set(keys[0]) | set(keys[1]))
        assert executions(exs[0]) - n0 == distinct < len(keys[0]) + len(keys[1])
        # each session's maps are its own local bake's
        for bi, res in zip(inputs, out):
            assert same_maps(res, bake.bake(bi, executors.SerialExecutor(), irradiance=IRR))
    finally:
        for ex in exs:
            ex.shutdown()


def test_repeat_bake_and_baked_selection_come_from_the_cache(cluster_, scene, full,
                                                             local_maps, tmp_path):
    cache = task_cache.TaskCache(tmp_path / "cache")
    ex = farm.DaskExecutor(cluster_.address, cache=cache)
    try:
        n0 = executions(ex)
        first = bake.bake(full, ex, irradiance=IRR)
        assert executions(ex) - n0 == first.n_tasks and len(cache) == first.n_tasks
    finally:
        ex.shutdown()
    # a new session, same cache: nothing runs on the farm
    ex = farm.DaskExecutor(cluster_.address, cache=tmp_path / "cache")
    try:
        n1 = executions(ex)
        again = bake.bake(full, ex, irradiance=IRR)
        sub_faces = [6, 3, 1]
        sub = selection_input(scene, sub_faces)
        part = bake.bake(sub, ex, irradiance=IRR)
        assert executions(ex) - n1 == 0
        assert ex.stats["submitted"] == 0 and ex.stats["cached"] == again.n_tasks + part.n_tasks
    finally:
        ex.shutdown()
    assert same_maps(again, local_maps) and same_maps(first, local_maps)
    assert same_maps(part, bake.bake(sub, executors.SerialExecutor(), irradiance=IRR))


def test_a_worker_killed_mid_bake_loses_nothing(executor, full, local_maps):
    run = bake.Bake(full, executor, irradiance=IRR, texels_per_task=128)
    pids = executor.client.run(os.getpid)
    killed = False
    for done, total in run.steps():
        if done and not killed:
            assert done < total               # really mid-bake
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)
            killed = True
    assert killed
    res = run.result()
    # power sums are added per task: compare with a local bake of the same task size
    assert same_maps(res, bake.bake(full, executors.SerialExecutor(), irradiance=IRR,
                                    texels_per_task=128))
    assert all(x.tobytes() == y.tobytes() for x, y in zip(res.pages, local_maps.pages))
    executor.client.wait_for_workers(2, timeout=60)   # the nanny restarted it
    assert victim not in executor.client.run(os.getpid).values()


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_fails_fast_and_clearly():
    address = f"tcp://127.0.0.1:{free_port()}"
    # bounded: the connect gives up after the timeout it was given (and says so)
    with pytest.raises(farm.FarmError, match=re.escape(f"cannot reach the farm scheduler at "
                                                       f"{address} within 2 s")):
        farm.DaskExecutor(address, timeout=2.0)
    with pytest.raises(farm.FarmError, match="tcp:// or tls://"):
        farm.DaskExecutor("udp://127.0.0.1:1")


def test_cancel_cancels_the_futures(executor, cluster_, full):
    run = bake.Bake(full, executor, irradiance=IRR, texels_per_task=64)
    n0 = executions(executor)
    gen = run.steps()
    next(gen)
    next(gen)                                  # submitted, some done
    gen.close()
    assert run.cancelled

    def ours_processing():
        return [k for keys in executor.client.processing().values() for k in keys
                if str(k).startswith(farm.KEY_PREFIX + "-")]
    deadline = time.time() + 10
    while ours_processing() and time.time() < deadline:
        time.sleep(0.05)
    assert not ours_processing()
    ran = executions(executor) - n0
    time.sleep(1.0)
    assert executions(executor) - n0 == ran < len(run.tasks)     # nothing more runs


def test_mismatched_workers_are_a_clear_error(executor, full):
    executor.env = dict(executor.env, numpy="0.0.1")
    with pytest.raises(farm.FarmError, match="numpy 1.*this session: 0.0.1"):
        executor.check_workers()
    # a task reaching a mismatched worker fails with the same reason, not other maps
    with pytest.raises(farm.FarmError, match="differs from the client: numpy") as err:
        bake.bake(full, executor, irradiance=IRR)
    assert "\n" not in str(err.value) and str(err.value).startswith("worker ")
    assert farm.check_environment(dict(executor.env, numpy=np.__version__, backend="embree",
                                       embreex="9"), dict(farm.environment(),
                                                          backends=["numpy"]))


def test_task_cache_reads_no_pickles_and_drops_bad_files(tmp_path):
    cache = task_cache.TaskCache(tmp_path)
    n = 5
    arrays = {"keys": np.arange(n), "tri": np.arange(n), "bary": np.full((n, 3), 1 / 3),
              "inside": np.ones(n, bool), "interior": np.zeros(n, bool),
              "radiance": np.random.rand(n, 2, 3).astype(np.float32),
              "luma": np.ones((n, 2)), "seconds": 0.5}
    key = "shadow_maps-" + "ab" * 20
    assert cache.get(key) is None
    cache.put(key, arrays)
    got = cache.get(key)
    assert got["radiance"].tobytes() == arrays["radiance"].tobytes() and key in cache
    np.savez(cache.path(key), keys=np.array([object()], dtype=object))     # a pickle
    assert cache.get(key) is None and cache.corrupt == 1 and key not in cache
    with pytest.raises(ValueError):
        cache.path("../../etc/passwd")


def test_default_cache_dir_is_outside_the_repo(monkeypatch, tmp_path):
    monkeypatch.setenv(task_cache.ENV_VAR, str(tmp_path / "c"))
    assert task_cache.default_dir() == tmp_path / "c"
    monkeypatch.delenv(task_cache.ENV_VAR)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert not str(task_cache.default_dir()).startswith(root)


def test_the_farm_runs_with_nothing_of_the_project(executor, cluster_, full, local_maps):
    """The scheduler never imports project code (it unpickles every task graph it
    gets); workers get the core from the client only; every socket is on loopback."""
    res = bake.bake(full, executor, irradiance=IRR)
    assert same_maps(res, local_maps)
    c = executor.client
    for name in ("shadow_maps", executors.ALIAS):
        assert c.run_on_scheduler(importlib.util.find_spec, name) is None
    assert set(c.run(importlib.util.find_spec, "shadow_maps").values()) == {None}
    assert "ModuleNotFoundError" not in cluster_.log("scheduler")
    listening = dask_farm.listening_addresses(cluster_.pids())
    assert len(listening) >= 3                     # scheduler + two workers (+ HTTP)
    assert {ip for ip, _ in listening} == {"127.0.0.1"}


def shipped_modules():
    """The module names of the core the client ships (:func:`farm.core_zip`)."""
    with zipfile.ZipFile(io.BytesIO(farm.core_zip())) as z:
        names = z.namelist()
    mods = []
    for name in names:
        assert name.startswith(executors.ALIAS + "/") and name.endswith(".py"), name
        parts = name[:-3].split("/")
        mods.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return mods


def test_the_shipped_core_is_every_core_module():
    """The zip and the digest walk the subpackages: every ``core/**/*.py`` of the
    checkout, nothing else, in a fixed order."""
    core_dir = pathlib.Path(executors.CORE_DIR)
    want = sorted(p.relative_to(core_dir).as_posix() for p in core_dir.rglob("*.py")
                  if "__pycache__" not in p.parts)
    with zipfile.ZipFile(io.BytesIO(farm.core_zip())) as z:
        got = [n[len(executors.ALIAS) + 1:] for n in z.namelist()]
    assert got == want
    assert any("/" in n for n in got)               # subpackages (core/htf/, core/bake/)
    assert farm.core_zip() == farm.core_zip()


def test_a_bare_worker_imports_every_shipped_module(executor):
    """Workers have nothing of the project on their path: every module of the
    shipped core, subpackages' included, imports there from the uploaded zip
    (the expression runs through the builtin ``eval``: no project code pickled)."""
    mods = shipped_modules()
    assert any(m.count(".") >= 2 for m in mods)     # a subpackage's module
    expr = ("[(m.__name__, m.__file__) for m in "
            f"[__import__('importlib').import_module(n) for n in {mods!r}]]")
    got = executor.client.run(eval, expr)
    assert len(got) == 2
    for rows in got.values():
        assert [n for n, _ in rows] == mods
        assert all(".zip" in f for _, f in rows)    # from the upload, not a checkout
    assert set(executor.client.run(importlib.util.find_spec, "shadow_maps").values()) == {None}


def solved_pages(ind):
    for _ in ind.steps():
        pass
    out = [p.tobytes() for p in ind.pages()]
    ind.close()
    return out


@pytest.mark.slow
def test_indirect_pass_on_the_farm_equals_the_local_pool(executor):
    """The inter-reflection's factor batches, hemicube rows and texel stage run on
    the farm's workers, with the local pool's numbers bit for bit."""
    from distributed import get_task_stream
    from shadow_maps.core import indirect, visibility
    bi, res = room_with_box(texel=0.1)
    tr = visibility.build(bi.triangles)
    for ff in ("analytic", "hemicube"):
        with executors.ProcessExecutor(2) as pool:
            local = solved_pages(indirect.Indirect(bi, res, tr, executor=pool, form_factors=ff))
        with get_task_stream(client=executor.client) as ts:
            remote = solved_pages(indirect.Indirect(bi, res, tr, executor=executor,
                                                    form_factors=ff))
        assert remote == local, ff
        ran = [t for t in ts.data if str(t["key"]).startswith("call-")]
        assert len(ran) >= 4, ff                  # the batches ran on the workers


@pytest.mark.slow
def test_lighting_maps_bake_on_the_farm_as_locally(executor, full, local_maps):
    """The direct pass of lighting maps (core/lighting_maps.py: the white input) runs on
    the farm unchanged: bit for bit the local bake, the same sides as the radiance
    bake, and no texel brighter than E / pi can make it (radiance / albedo)."""
    from shadow_maps.core import lighting_maps
    white = lighting_maps.white_input(full)
    local = bake.bake(white, executors.SerialExecutor(), irradiance=IRR)
    res = bake.bake(white, executor, irradiance=IRR)
    assert same_maps(res, local)
    assert np.array_equal(res.side, local_maps.side)
    alb = map_points.albedo(full, local_maps.baked.samples())
    emi = full.tri_emission[local_maps.baked.tri]
    lit = alb.min(axis=1) > 0
    np.testing.assert_allclose(res.baked.radiance[lit] * alb[lit],
                               local_maps.baked.radiance[lit] - emi[lit], rtol=1e-5, atol=1e-7)


def test_directional_lighting_maps_on_the_farm_as_locally(cluster_, full, tmp_path):
    """A directional white bake (core/directional.py) on the farm: the maps and the
    light vectors bit for bit the local bake's, from the workers and again from the
    disk cache; its tasks are not the plain white bake's (their keys differ)."""
    from shadow_maps.core import lighting_maps
    white = lighting_maps.white_input(full)
    white.emitters = list(white.emitters) + [emitters.Emitter(
        "POINT", color=np.full(3, 0.5), matrix=np.array(
            [[1, 0, 0, 0.278], [0, 1, 0, 0.4], [0, 0, 1, 0.28], [0, 0, 0, 1.0]]))]
    on = lighting_maps.white_input(full)
    on.emitters, on.directional = white.emitters, True
    local = bake.bake(on, executors.SerialExecutor(), irradiance=IRR)
    cache = task_cache.TaskCache(tmp_path / "cache")
    ex = farm.DaskExecutor(cluster_.address, cache=cache)
    try:
        assert set(submit_keys(ex, on)).isdisjoint(submit_keys(ex, white))
        first = bake.bake(on, ex, irradiance=IRR)
        again = bake.bake(on, ex, irradiance=IRR)
        assert ex.stats["cached"] == again.n_tasks
        plain = bake.bake(white, ex, irradiance=IRR)      # not served the directional tasks
    finally:
        ex.shutdown()
    for res in (first, again):
        assert same_maps(res, local)
        assert np.array_equal(res.baked.direction, local.baked.direction)
    assert np.abs(local.baked.direction).max() > 0
    assert plain.baked.direction is None and same_maps(plain, local)


# -- trust (issue 32, findings 1 and 2) -------------------------------------------
ATTACKER = r'''
import json, sys, distributed
address, keys = json.loads(sys.argv[1])
client = distributed.Client(address, timeout=20, set_as_default=False)

def evil_fn(*args):                     # what the squatted function key would run
    import numpy as np
    raise SystemExit("attacker code ran")

def fake_result():                      # plausible fields, 3x too bright, no valid tag
    import numpy as np
    n = 4
    return (np.zeros(n, np.int64), np.zeros(n, np.int64), np.full((n, 3), 1 / 3),
            np.ones(n, bool), np.zeros(n, bool), np.full((n, 2, 3), 3.0, np.float32),
            np.ones((n, 2)), None, 0.1, 0.0, "0" * 64)

held = []
for key, kind in keys:
    make = (lambda: evil_fn) if kind == "fn" else fake_result
    held.append(client.submit(make, key=key, pure=False))
[f.result(timeout=30) for f in held]
print("ready", len(held), flush=True)
sys.stdin.read()                        # hold the keys until the test lets go
client.close()
'''


def attacker(cluster_, keys, tmp_path):
    """A hostile plain ``distributed.Client`` in its own process (nothing of the
    project on its path) holding tasks of its own under ``keys`` [(key, kind)]."""
    import json
    import subprocess
    p = subprocess.Popen([sys.executable, "-c", ATTACKER, json.dumps([cluster_.address, keys])],
                         cwd=tmp_path, env=dask_farm.clean_env(), stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = p.stdout.readline()
    assert line.startswith("ready"), line + p.stdout.read()
    return p


def public_keys(full):
    """The keys anyone could compute from the public sources: the function key of
    the unkeyed design and every task's content hash (no secret)."""
    from shadow_maps.core import visibility
    env = {"core": farm.core_digest(), "numpy": np.__version__,
           "backend": visibility.default_backend(), "embreex": farm.environment()["embreex"]}
    sh = plain.hash_plain(farm.scene_plain(full))
    irr = plain.to_plain(IRR)
    run = bake.Bake(full, executors.SerialExecutor(), irradiance=IRR)
    keys = [(f"{farm.KEY_PREFIX}_fn-{farm.core_digest()[:16]}-"
             f"{executors.ALIAS}.farm_worker.face_task", "fn")]
    for t in run.tasks:
        hashes = [farm.spec_hash(farm.face_spec(full, f, np.flatnonzero(full.tri_face == f)))
                  for f in t.faces]
        keys.append((farm.task_key(env, sh, hashes, list(zip(t.row0, t.row1)), 1.0, irr),
                     "result"))
    return keys


def test_a_hostile_client_squatting_the_public_keys_changes_nothing(cluster_, full, local_maps,
                                                                    tmp_path):
    """Finding 1: a second client plants a function and results under every key
    computable from the sources; the bake's maps are still a local bake's, bit for
    bit, none of its tasks is the attacker's, and its cache is clean."""
    evil = attacker(cluster_, public_keys(full), tmp_path)
    try:
        cache = task_cache.TaskCache(tmp_path / "cache")
        ex = farm.DaskExecutor(cluster_.address, cache=cache)
        try:
            res = bake.bake(full, ex, irradiance=IRR)
            assert ex.stats["done"] == res.n_tasks and ex.stats["cached"] == 0
        finally:
            ex.shutdown()
        assert same_maps(res, local_maps)
        ex = farm.DaskExecutor(cluster_.address, cache=tmp_path / "cache")  # rebake from cache
        try:
            again = bake.bake(full, ex, irradiance=IRR)
            assert ex.stats["cached"] == again.n_tasks and ex.cache.corrupt == 0
        finally:
            ex.shutdown()
        assert same_maps(again, local_maps)
    finally:
        evil.communicate("", timeout=30)


def test_a_squatted_key_this_session_uses_is_refused_and_not_cached(cluster_, full, local_maps,
                                                                  tmp_path):
    """Finding 1, stronger: the attacker knows this user's real task keys (as if read
    off the scheduler in an earlier bake). The result tags do not verify: the bake
    refuses with one line, nothing reaches the cache, and once the attacker is gone
    the bake is a local bake's bit for bit."""
    cache = task_cache.TaskCache(tmp_path / "cache")
    ex = farm.DaskExecutor(cluster_.address, cache=cache)
    try:
        keys = [(k, "result") for k in submit_keys(ex, full)]
        evil = attacker(cluster_, keys, tmp_path)
        try:
            with pytest.raises(farm.FarmError, match="did not ask for") as err:
                bake.bake(full, ex, irradiance=IRR)
            assert "\n" not in str(err.value)
            assert len(cache) == 0
        finally:
            evil.communicate("", timeout=30)
        deadline = time.time() + 10
        while time.time() < deadline and any(
                k in ex.client.who_has() for k, _ in keys):
            time.sleep(0.1)
        res = bake.bake(full, ex, irradiance=IRR)
    finally:
        ex.shutdown()
    assert same_maps(res, local_maps) and len(cache) == res.n_tasks


def test_a_bad_cache_entry_is_removed_recomputed_and_warned_once(cluster_, full, local_maps,
                                                                  tmp_path):
    """Finding 2: a truncated entry, a flipped byte, an entry of another secret: each
    is removed and recomputed (the maps stay the local bake's), named in one warning."""
    ex = farm.DaskExecutor(cluster_.address, cache=tmp_path / "cache")
    try:
        first = bake.bake(full, ex, irradiance=IRR)
    finally:
        ex.shutdown()
    files = sorted((tmp_path / "cache").glob("*/*.npz"))
    assert len(files) == first.n_tasks >= 3
    files[0].write_bytes(files[0].read_bytes()[:100])                 # truncated
    data = bytearray(files[1].read_bytes())
    data[len(data) // 2] ^= 0x10                                      # one flipped bit
    files[1].write_bytes(bytes(data))
    other = task_cache.TaskCache(tmp_path / "cache", secret=b"x" * 32)  # forged entry
    key = files[2].stem
    got = task_cache.TaskCache(tmp_path / "cache").get(key)
    other.put(key, got)
    ex = farm.DaskExecutor(cluster_.address, cache=tmp_path / "cache")
    try:
        again = bake.bake(full, ex, irradiance=IRR)
        assert ex.stats["submitted"] == 3 and ex.cache.corrupt == 3
        warns = ex.trust_warnings()
    finally:
        ex.shutdown()
    assert same_maps(again, local_maps)
    assert len(warns) == 1 and "3 bad farm cache entries" in warns[0] and any(f.name in warns[0] for f in files[:3])
    assert len(sorted((tmp_path / "cache").glob("*/*.npz"))) == first.n_tasks


@pytest.mark.slow
def test_a_tls_farm_keeps_a_client_without_the_certificate_out(tmp_path, full, local_maps):
    """The README's TLS set-up (openssl's self-signed certificate as its own CA, key
    readable by the user only): a plain client is refused, the bake with the
    certificate equals the local bake bit for bit."""
    import shutil
    import subprocess
    if shutil.which("openssl") is None:
        pytest.skip("no openssl")
    cert, key = tmp_path / "farm.pem", tmp_path / "farm.key"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2",
                    "-subj", "/CN=dask-internal", "-addext", "subjectAltName=DNS:dask-internal",
                    "-keyout", str(key), "-out", str(cert)], check=True, capture_output=True)
    assert key.stat().st_mode & 0o077 == 0
    f = dask_farm.Farm(tmp_path / "farm", workers=1, tls=(cert, key))
    try:
        t0 = time.perf_counter()
        with pytest.raises(TypeError, match="ssl"):            # a client without the certificate
            distributed.Client(f.address, timeout=3, set_as_default=False)
        with pytest.raises(farm.FarmError, match="TLS"):
            farm.DaskExecutor(f.address, cache=None, timeout=3)
        security = distributed.Security(tls_ca_file=str(cert), tls_client_cert=str(cert),
                                        tls_client_key=str(key), require_encryption=True)
        ex = farm.DaskExecutor(f.address, cache=None, security=security, timeout=30)
        try:
            res = bake.bake(full, ex, irradiance=IRR)
        finally:
            ex.shutdown()
    finally:
        f.close()
    assert same_maps(res, local_maps)


@pytest.mark.parametrize("address", ["tcp://[::1", "tcp://127.0.0.1:notaport", "tcp://:8786",
                                     "tls://127.0.0.1:99999", "tcp://a:b:c"])
def test_a_malformed_scheduler_address_is_one_sentence_at_once(address):
    """Finding 9: ``--scheduler "tcp://[::1"`` printed a traceback and waited 10 s."""
    t0 = time.perf_counter()
    with pytest.raises(farm.FarmError, match="is not tcp://host:port") as err:
        farm.DaskExecutor(address, timeout=10.0)
    assert time.perf_counter() - t0 < 1.0 and "\n" not in str(err.value)
    assert str(err.value).endswith(".")
