"""A full disk during a ``bake --save`` rebake (issue 32, findings 3 and 9): the run
exits 1 with one sentence (no "RuntimeError: Success"), the .blend and its maps stay
a matching pair (the old ones), nothing temporary is left, and once there is room
the next bake succeeds.

The disk is a small tmpfs (mounting one needs root: skipped otherwise), filled
with a filler file so that the rebake's maps do not fit, or its maps fit and the
.blend's save does not.
"""
import os
import shutil
import subprocess

import pytest

import signal_points as sp

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root")
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if made.returncode:
        pytest.skip(f"no tmpfs here: {made.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def fill(mount, leave):
    """Fill the disk but ``leave`` bytes (a filler file); returns its path."""
    filler = mount / "filler"
    free = shutil.disk_usage(mount).free
    with open(filler, "wb") as handle:
        handle.write(b"\0" * max(0, free - leave))
    return filler


def bake(blend, texel):
    return subprocess.run(sp.command(blend, texel), capture_output=True, text=True,
                          timeout=120)


def sizes_of(blend):
    """The new maps' bytes and the .blend's bytes of a rebake at 0.25 m (made on the
    ordinary disk beside the test, then removed)."""
    folder = blend.parent / "shadow_maps" / "Scene"
    maps = sum(p.stat().st_size for p in folder.glob("*.exr"))
    return maps, blend.stat().st_size


@pytest.mark.parametrize("where", ["maps", "save"])
def test_a_full_disk_leaves_the_old_pair_and_one_sentence(small_disk, tmp_path, where):
    probe = sp.build(tmp_path / "probe" / "s.blend", n=6)
    assert bake(probe, 0.25).returncode == 0
    new_maps, blend_size = sizes_of(probe)
    blend = sp.build(small_disk / "scene" / "s.blend", n=6)
    first = bake(blend, 0.5)
    assert first.returncode == 0, first.stderr[-2000:]
    old = sp.matching_pair(blend)
    leave = 4096 if where == "maps" else new_maps + 64 * 1024 + blend_size // 4
    filler = fill(small_disk, leave)
    full = bake(blend, 0.25)
    lines = [l for l in full.stderr.splitlines() if l.startswith("shadow_maps: error")]
    assert full.returncode == 1, (full.returncode, full.stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in full.stderr, full.stderr[-2000:]
    assert "Success" not in lines[0] and lines[0].endswith((".", ")")), lines[0]
    said = "the maps could not be written" if where == "maps" else ".blend could not be saved"
    assert said in lines[0], lines[0]
    assert sp.matching_pair(blend) == old               # the old pair, nothing left over
    leftovers = [p.name for p in blend.parent.iterdir() if p.name not in ("s.blend",
                                                                          "shadow_maps")]
    assert not leftovers, leftovers
    filler.unlink()
    again = bake(blend, 0.25)
    assert again.returncode == 0, again.stderr[-2000:]
    assert sp.matching_pair(blend) != old
