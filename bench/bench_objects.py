"""Scaling of a bake with the number of objects (issue 32, finding 12).

N small cubes (one lamp, direct light only, 0.5 m texels: about 24 texels each) are
baked with the add-on's session in Blender (bpy wheel), the maps written beside a
saved .blend; printed per phase: the scene read (the session's set-up), layout,
direct pass, the texels inside geometry ("visible"; with ``--indirect`` the indirect
pass's phases instead), writing (images, files, hook-ups), and the .blend's save, in
seconds and per 1,000 objects.

``--cli``: the same file baked by the command line (``scripts/shadow_maps_cli.py bake
FILE --direct-only --save``) instead; the phases are timed by the first line of each
(``tests/blender/signal_points.py``), and the longest silence between two lines is
printed (issue 32: a progress line at least every 10 s).

``--rebake``: the same bake again after the first (its materials and images replaced).

Run: ``.venv/bin/python bench/bench_objects.py [--objects 250 1000] [--profile] [--cli]
[--rebake] [--indirect]``
"""
import argparse
import cProfile
import os
import pstats
import sys
import tempfile
import time

import _path  # noqa: F401  (registers the package ``shadow_maps``)

import bpy  # noqa: E402


def build(n, path, indirect=False):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    mesh = None
    side = int(n ** 0.5) + 1
    for k in range(n):
        if mesh is None:
            bpy.ops.mesh.primitive_cube_add(size=1.0)
            obj = bpy.context.object
            mesh = obj.data
        else:
            obj = bpy.data.objects.new(f"Cube.{k:05d}", mesh.copy())
            scene.collection.objects.link(obj)
        obj.location = (2.0 * (k % side), 2.0 * (k // side), 0.0)
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'SUN'))
    scene.collection.objects.link(lamp)
    s = scene.shadow_maps
    s.objects, s.texel_size, s.indirect, s.use_world = 'ALL', 0.5, indirect, False
    bpy.ops.wm.save_as_mainfile(filepath=path)


def run_cli(n, folder, indirect=False):
    """The command line's bake of N cubes: ({phase: seconds}, longest silence (s))."""
    import pathlib
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests" / "blender"))
    import signal_points
    path = os.path.join(folder, f"objects_{n}.blend")
    build(n, path, indirect)
    argv = signal_points.command(path, 0.5)
    if indirect:
        argv.remove("--direct-only")
    run = signal_points.Run(argv + ["--yes"])
    rc = run.finish(timeout=3600)
    end = time.perf_counter() - run.started
    if rc:
        raise SystemExit(f"exit {rc}: {run.output[-3000:]}")
    starts = sorted(run.phases.items(), key=lambda kv: kv[1])
    times = {name: nxt[1] - t for (name, t), nxt in zip(starts, starts[1:] + [("end", end)])}
    stamps = [0.0] + [t for t, _ in run.lines] + [end]
    gaps = sorted(((b - a, k) for k, (a, b) in enumerate(zip(stamps, stamps[1:]))),
                  reverse=True)[:3]
    said = [f"{gap:.1f} s after {run.lines[k - 1][1] if k > 0 else '(the start)'!r}"
            for gap, k in gaps]
    return times, gaps[0][0], "; ".join(said)


def run(n, folder, profile, indirect=False, rebake=False):
    from shadow_maps.addon import bake_session, scene_io
    path = os.path.join(folder, f"objects_{n}.blend")
    build(n, path, indirect)
    times = bake(profile)
    if rebake:        # the same bake again: the first's materials and images replaced
        times.update({f"rebake {k}": v for k, v in bake(profile).items()})
    return times


def bake(profile):
    from shadow_maps.addon import bake_session, scene_io
    times = {}
    t = time.perf_counter()
    objects = scene_io.target_objects(bpy.context, 'ALL', bakeable=True)
    session = bake_session.BakeSession(bpy.context, objects)
    times["scene read"] = time.perf_counter() - t
    phase_t, last = {}, time.perf_counter()
    for _ in session.steps():
        now = time.perf_counter()
        phase_t[session.phase] = phase_t.get(session.phase, 0.0) + now - last
        last = now
    times.update({k.lower(): v for k, v in phase_t.items()})
    t = time.perf_counter()
    prof = cProfile.Profile() if profile else None
    if prof:
        prof.enable()
    session.finish()
    if prof:
        prof.disable()
    times["writing"] = time.perf_counter() - t
    t = time.perf_counter()
    bpy.ops.wm.save_mainfile()
    times["save"] = time.perf_counter() - t
    if prof:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
    return times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, nargs="+", default=[250, 1000])
    ap.add_argument("--profile", action="store_true", help="profile the writing phase")
    ap.add_argument("--cli", action="store_true", help="bake with the command line")
    ap.add_argument("--indirect", action="store_true", help="with the indirect pass")
    ap.add_argument("--rebake", action="store_true", help="bake twice, timing both")
    args = ap.parse_args(argv)
    from shadow_maps import register
    register()
    with tempfile.TemporaryDirectory() as folder:
        for n in args.objects:
            if args.cli:
                times, gap, after = run_cli(n, folder, args.indirect)
            else:
                times = run(n, folder, args.profile, args.indirect, args.rebake)
            line = ", ".join(f"{k} {v:.1f} s ({1000 * v / n:.2f} s/1000)"
                             for k, v in times.items())
            print(f"{n} objects: {line}", flush=True)
            if args.cli:
                print(f"{n} objects: longest silences {after}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
