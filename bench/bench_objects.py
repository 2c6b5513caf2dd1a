"""Scaling of a bake with the number of objects (issue 32, finding 12).

N small cubes (one lamp, direct light only, 0.5 m texels: about 24 texels each) are
baked with the add-on's session in Blender (bpy wheel), the maps written beside a
saved .blend; printed per phase: session set-up, layout, direct pass, writing
(images, files, hook-ups), and the .blend's save, in seconds and per 1,000 objects.

Run: ``.venv/bin/python bench/bench_objects.py [--objects 250 1000] [--profile]``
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


def build(n, path):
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
    s.objects, s.texel_size, s.indirect, s.use_world = 'ALL', 0.5, False, False
    bpy.ops.wm.save_as_mainfile(filepath=path)


def run(n, folder, profile):
    from shadow_maps.addon import bake_session, scene_io
    path = os.path.join(folder, f"objects_{n}.blend")
    build(n, path)
    times = {}
    t = time.perf_counter()
    objects = scene_io.target_objects(bpy.context, 'ALL', bakeable=True)
    session = bake_session.BakeSession(bpy.context, objects)
    times["set-up"] = time.perf_counter() - t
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
    args = ap.parse_args(argv)
    from shadow_maps import register
    register()
    with tempfile.TemporaryDirectory() as folder:
        for n in args.objects:
            times = run(n, folder, args.profile)
            line = ", ".join(f"{k} {v:.1f} s ({1000 * v / n:.2f} s/1000)"
                             for k, v in times.items())
            print(f"{n} objects: {line}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
