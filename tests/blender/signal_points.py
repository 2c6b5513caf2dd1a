"""SIGINT / SIGTERM at chosen points of each phase of a ``bake --save`` rebake on the
command line (issue 32), shared by ``tests/blender/test_cli_signals.py`` and
``bench/bench_signals.py``.

A phase starts at the first line that names it (the command prints each phase's
first progress line at once: ``shadow_maps: 3 object(s), ...``, ``preparing the
maps``, ``bake``, ``finding texels``, ``writing the maps of``, ``saving``, ``saved``);
"start-up" is from the process's start to the first of them. A point is a fraction
of the phase's length in a reference run, counted from the phase's start line as
the signalled run prints it.
"""
import json
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import bpy

from shadow_maps.addon import mesh_layout, results
from shadow_maps.core import map_files

ROOT = pathlib.Path(__file__).resolve().parents[2]

#: (phase, the text its first line starts with after "shadow_maps: ")
PHASES = (("start-up", None), ("scene read", "object"), ("layout", "preparing the maps"),
          ("direct", "bake "), ("visible", "finding texels"),
          ("writing", "writing the maps of"), ("save", "saving "), ("exit", "saved "))
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def build(path, n=3, lamp_energy=500.0):
    """``n`` cubes in a row (named C0, C1, ...), a point lamp, direct light; saved."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    side = max(1, int(n ** 0.5))
    for k in range(n):
        bpy.ops.mesh.primitive_cube_add(location=(3.0 * (k % side), 3.0 * (k // side), 0.0))
        bpy.context.object.name = f"C{k}"
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    lamp.data.energy = lamp_energy
    lamp.location = (1.5 * side, -3.0, 6.0)
    bpy.context.scene.collection.objects.link(lamp)
    bpy.context.scene.shadow_maps.indirect = False
    path.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def arguments(blend, texel):
    return ["bake", str(blend), "--texel-size", str(texel), "--direct-only", "--save"]


def command(blend, texel):
    return [sys.executable, str(ROOT / "scripts" / "shadow_maps_cli.py")] + arguments(blend, texel)


def phase_of(line):
    """The phase a line of the command's output starts, or None."""
    text = line.strip()
    if not text.startswith("shadow_maps: "):
        return None
    text = text[len("shadow_maps: "):]
    for name, start in PHASES[1:]:
        if name == "scene read":
            if text[:1].isdigit() and " object(s), " in text:
                return name
        elif text.startswith(start):
            return name
    return None


class Run:
    """One command run, its output lines read as they come, each with its time."""

    def __init__(self, argv):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.started = time.perf_counter()
        self.process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        text=True, env=env)
        self.lines = []                    # (seconds since the start, line)
        self.phases = {"start-up": 0.0}    # phase -> when its first line came
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.process.stdout:
            now = time.perf_counter() - self.started
            self.lines.append((now, line.rstrip("\n")))
            phase = phase_of(line)
            if phase is not None and phase not in self.phases:
                self.phases[phase] = now

    def current(self):
        """The phase of the last phase line so far."""
        return max(self.phases, key=self.phases.get)

    def wait_for(self, phase, timeout=120.0):
        """Seconds since the start when ``phase`` began, or None when the run ended first."""
        deadline = time.perf_counter() + timeout
        while phase not in self.phases:
            if self.process.poll() is not None:
                self._reader.join(5)
                return self.phases.get(phase)
            if time.perf_counter() > deadline:
                raise TimeoutError(phase)
            time.sleep(0.005)
        return self.phases[phase]

    def finish(self, timeout=180):
        rc = self.process.wait(timeout=timeout)
        self._reader.join(10)
        return rc

    @property
    def output(self):
        return "\n".join(line for _, line in self.lines)


def reference(blend, texel):
    """A full run: {phase: seconds it lasted} and the run."""
    run = Run(command(blend, texel))
    rc = run.finish()
    assert rc == 0, run.output[-3000:]
    end = run.lines[-1][0] if run.lines else 0.0
    end = max(end, time.perf_counter() - run.started)
    starts = sorted(run.phases.items(), key=lambda kv: kv[1])
    lengths = {}
    for (name, t), nxt in zip(starts, starts[1:] + [("end", end)]):
        lengths[name] = nxt[1] - t
    missing = [name for name, _ in PHASES if name not in lengths]
    assert not missing, (missing, run.output[-3000:])
    return lengths, run


def signal_at(blend, texel, phase, fraction, length, sig):
    """Run a rebake and send ``sig`` ``fraction`` of ``length`` seconds into ``phase``.
    Returns a dict: rc, where (the phase shown when it was sent, or 'after the end'),
    output."""
    run = Run(command(blend, texel))
    began = run.wait_for(phase)
    where = "after the end"
    if began is not None:
        target = run.started + began + fraction * length
        time.sleep(max(0.0, target - time.perf_counter()))
        if run.process.poll() is None:
            where = run.current()
            run.process.send_signal(sig)
    rc = run.finish()
    return {"rc": rc, "where": where, "output": run.output}


def problems(outcome, sig):
    """What is wrong with a signalled run's exit ([] when nothing)."""
    rc, out = outcome["rc"], outcome["output"]
    found = []
    if rc not in (0, 128 + sig):
        found.append(f"exit {rc}")
    if "Traceback" in out or "Segmentation" in out:
        found.append("a traceback or segfault")
    if rc and rc == 128 + sig and out.strip().splitlines()[-1:] != ["shadow_maps: cancelled"]:
        found.append("no 'cancelled' line last")
    return found


def matching_pair(blend):
    """Every baked object's layout record against the map file its image loads, and
    the maps folder holding maps and their record only. Returns the page sizes;
    AssertionError naming the first mismatch."""
    bpy.ops.wm.open_mainfile(filepath=str(blend), load_ui=False)
    sizes = []
    for obj in sorted(bpy.data.objects, key=lambda o: o.name):
        if obj.type != 'MESH':
            continue
        record = json.loads(obj.data[mesh_layout.LAYOUT_KEY])
        image = results.baked_image(obj)
        path = bpy.path.abspath(image.filepath_raw)
        assert os.path.isfile(path), path
        loaded = bpy.data.images.load(path, check_existing=False)
        want = [tuple(p[1:]) for p in record["pages"]]
        assert [tuple(loaded.size)] == want, (obj.name, tuple(loaded.size), want)
        sizes.append(want[0])
        bpy.data.images.remove(loaded)
    folder = blend.parent / "shadow_maps" / "Scene"
    extra = [n for n in os.listdir(folder) if not n.endswith(".exr") and n != map_files.MANIFEST]
    assert not extra, extra
    return sizes
