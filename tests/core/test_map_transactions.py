"""Map files as transactions (core/map_files.py; issue 32, findings 3, 4 and 10): a
write interrupted at any step leaves the old files and record or the new ones, never
a mix; the next run settles it; files get the user's umask and no link is followed.

Interruptions are real: a child process doing the write is killed with SIGKILL
after its k-th file operation (counted through ``os.replace``), k over every step.
"""
import hashlib
import os
import stat
import subprocess
import sys

import pathlib

import pytest

from shadow_maps.core import map_files

SCRIPTS = pathlib.Path(__file__).resolve().parents[2] / "scripts"

CHILD = r'''
import os, sys
sys.path.insert(0, %(scripts)r)
from checkout import alias_checkout
alias_checkout()
from shadow_maps.core import map_files
stop, folder, gen, version = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
count = [0]
real = os.replace
def counting(a, b):
    count[0] += 1
    if count[0] == stop:
        os.kill(os.getpid(), 9)
    real(a, b)
os.replace = counting
f = map_files.MapFolder(folder, blend="scene.blend", generation=gen or None)
if gen:
    f.begin(gen)
f.write([(f"m{k}.exr", (version + str(k)) .encode() * 100, f"m{k}") for k in range(3)])
if gen:
    open(os.path.join(folder, "..", "scene.blend"), "w").write(gen)   # the .blend's save
    count[0] += 1
    if count[0] == stop:
        os.kill(os.getpid(), 9)
    f.commit()
'''


def state(folder):
    """{file name: content} of the maps and the record's {file: sha256}."""
    files = {n: open(os.path.join(folder, n), "rb").read()
             for n in sorted(os.listdir(folder)) if n.endswith(".exr")}
    record = {k: v["sha256"] for k, v in map_files.MapFolder(folder).manifest().items()}
    return files, record


def run_child(folder, stop, gen, version):
    src = CHILD % {"scripts": str(SCRIPTS)}
    return subprocess.run([sys.executable, "-c", src, str(stop), str(folder), gen or "",
                           version], capture_output=True, text=True).returncode


def consistent(folder, version):
    files, record = state(folder)
    want = {f"m{k}.exr": (version + str(k)).encode() * 100 for k in range(3)}
    return files == want and record == {n: hashlib.sha256(d).hexdigest()
                                        for n, d in want.items()}


@pytest.mark.parametrize("saved", [False, True], ids=["own", "with-blend-save"])
@pytest.mark.slow
def test_a_write_killed_at_any_step_leaves_all_old_or_all_new(tmp_path, saved):
    """Findings 3 and 4: SIGKILL after each file operation of a rebake, then the next
    run: the maps and the record are all the old or all the new, matching what the
    .blend holds; no temporary file, backup or journal is left; the next bake works."""
    folder = tmp_path / "maps"
    blend = tmp_path / "scene.blend"
    outcomes = set()
    for stop in range(1, 12):
        for p in tmp_path.iterdir():
            if p.is_dir():
                for q in p.iterdir():
                    q.unlink()
        blend.write_text("g1")
        assert run_child(folder, 0, "g1" if saved else "", "old") == 0
        assert consistent(folder, "old")
        rc = run_child(folder, stop, "g2" if saved else "", "new")
        # the next run: the .blend on disk says which generation the maps must be
        held = blend.read_text() if saved else None
        map_files.MapFolder(folder, generation=held).recover()
        version = "new" if (saved and held == "g2") or (not saved and rc == 0) else "old"
        if not saved and rc != 0:
            version = "new" if consistent(folder, "new") else "old"
        assert consistent(folder, version), (stop, rc, os.listdir(folder))
        assert sorted(n for n in os.listdir(folder) if not n.endswith(".exr")) == \
            [map_files.MANIFEST], (stop, os.listdir(folder))
        outcomes.add((rc == 0, version))
        f = map_files.MapFolder(folder, blend="scene.blend")
        f.write([("m0.exr", b"again", "m0")])                # the next bake is not refused
    assert {v for _, v in outcomes} == {"old", "new"}        # both ends were reached


def test_maps_and_record_get_the_users_umask_and_links_are_refused(tmp_path):
    """Finding 10: under umask 022 maps and record are 0644 like the .blend; a link
    planted at a map's name is refused, never written through."""
    old = os.umask(0o022)
    try:
        f = map_files.MapFolder(tmp_path / "m", blend="s.blend")
        paths = f.write([("a.exr", b"1", "a")])
        for p in paths + [os.path.join(f.folder, map_files.MANIFEST)]:
            assert stat.S_IMODE(os.stat(p).st_mode) == 0o644, p
        os.umask(0o077)
        f.write([("b.exr", b"1", "b")])
        assert stat.S_IMODE(os.stat(os.path.join(f.folder, "b.exr")).st_mode) == 0o600
    finally:
        os.umask(old)
    target = tmp_path / "victim"
    target.write_bytes(b"keep")
    os.symlink(target, os.path.join(f.folder, "c.exr"))
    with pytest.raises(map_files.MapFileError, match="symbolic link"):
        f.write([("c.exr", b"evil", "c")])
    assert target.read_bytes() == b"keep"
