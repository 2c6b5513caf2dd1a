"""Both sides of thin surfaces (core/two_sided.py, the display's Backfacing mix) in
real Blender: single-sided planes lit on both sides, Eevee of the maps against Cycles
path tracing over the pixels that show one flat surface.

Bounds (the issue's): 3 % relative RMSE, mean within 1 % per channel.  Scenes are
small and renders low-resolution so each test stays within a minute or two on a
loaded 2-core machine; Cycles' noise at the chosen samples is well below the bounds
(stated per test)."""
import math
import pathlib
import time

import bpy
import numpy as np
import pytest

from shadow_maps.addon import map_sampler, scene_io

ROOT = pathlib.Path(__file__).resolve().parents[2]
import render_compare as rc  # noqa: E402
import build_samples as bs  # noqa: E402
import scenes  # noqa: E402

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier


def set_world(scene, colour, strength=1.0):
    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (*colour, 1.0)
    bg.inputs["Strength"].default_value = strength
    scene.world = world
    return world


def quad(o, u, v, flip=False):
    tris = scenes.quad_grid(np.asarray(o, float), np.asarray(u, float), np.asarray(v, float))
    return tris[:, ::-1] if flip else tris


def bake(scene, indirect):
    scene.shadow_maps.indirect = indirect
    t0 = time.perf_counter()
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    return time.perf_counter() - t0


def compare(scene, label, indirect, samples, size, camera=None, bake_first=True):
    if bake_first:
        seconds = bake(scene, indirect)
    else:
        seconds = 0.0
        assert bpy.ops.shadow_maps.baked_lighting() == {'FINISHED'}
    if camera is not None:
        scene.camera = camera
    rmse, mean, count = rc.baked_vs_cycles(scene, size, samples=samples,
                                           max_bounces=64 if indirect else 0, emitters=())
    print(f"\n{label}: bake {seconds:.1f} s, Eevee(baked) vs Cycles {samples} spp: RMSE "
          f"{100 * rmse:.2f} % over {count} px, mean {np.round(100 * mean, 2)} %")
    return rmse, mean, count


def back_faces(obj):
    """Faces of ``obj`` whose two UV maps differ (they show a back map)."""
    mesh = obj.data
    a, b = (mesh.uv_layers.get(n) for n in (scene_io.UV_MAP, scene_io.BACK_UV_MAP))
    if b is None:
        return 0
    ua, ub = (np.empty(2 * len(mesh.loops), np.float32) for _ in range(2))
    a.data.foreach_get("uv", ua)
    b.data.foreach_get("uv", ub)
    total = np.empty(len(mesh.polygons), np.int64)
    mesh.polygons.foreach_get("loop_total", total)
    poly = np.repeat(np.arange(len(total)), total)
    return len(np.unique(poly[np.any((ua != ub).reshape(-1, 2), axis=1)]))


def test_thin_panel_lit_from_both_sides_by_different_lights(empty_scene):
    """A single-sided 1 m panel between a warm area light on one side and a blue point
    light on the other, seen from each side: each side shows its own light (one map
    would show the brighter side's on both, about 100 % off on the dimmer side).
    Direct light (nothing else to bounce from), 64 px, Cycles 256 spp."""
    scene = empty_scene
    scene.world = None
    white = bs.diffuse_material("White", (0.8, 0.8, 0.8))
    panel = bs.mesh_object("Panel", quad((-0.5, 0, 0), (1, 0, 0), (0, 0, 1)), white,
                           scene.collection)
    warm = bpy.data.lights.new("Warm", 'AREA')
    warm.size, warm.energy, warm.color = 0.5, 60.0, (1.0, 0.6, 0.3)
    ow = bpy.data.objects.new("Warm", warm)
    scene.collection.objects.link(ow)
    ow.location = (0.3, -1.0, 0.8)
    ow.rotation_euler = (math.radians(90), 0, 0)           # faces +y, towards the panel
    blue = bpy.data.lights.new("Blue", 'POINT')
    blue.energy, blue.color, blue.shadow_soft_size = 40.0, (0.3, 0.5, 1.0), 0.05
    ob = bpy.data.objects.new("Blue", blue)
    scene.collection.objects.link(ob)
    ob.location = (-0.2, 0.9, 0.3)
    front = bs.add_camera(scene, (0.0, -2.2, 0.5), (0.0, 0.0, 0.5), lens=35.0, sensor=36.0)
    back = bs.add_camera(scene, (0.0, 2.2, 0.5), (0.0, 0.0, 0.5), lens=35.0, sensor=36.0)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.05
    results = [compare(scene, "panel, warm side", False, 256, 64, camera=front)]
    assert back_faces(panel) == 1
    results.append(compare(scene, "panel, blue side", False, 256, 64, camera=back,
                           bake_first=False))
    for rmse, mean, count in results:
        assert count > 300
        assert rmse < 0.03 and np.all(np.abs(mean) < 0.01)


def courtyard_scene(scene, sun=False):
    """An open 4 x 4 m courtyard of four single-quad walls (2 m high, two wound
    outwards, two inwards), a single-quad ground (8 x 8 m) and a closed box, under a
    uniform bluish sky (and a sun)."""
    set_world(scene, (0.35, 0.45, 0.6))
    white = bs.diffuse_material("White", (0.75, 0.75, 0.75))
    red = bs.diffuse_material("Red", (0.7, 0.3, 0.25))
    bs.mesh_object("Ground", quad((-4, -4, 0), (8, 0, 0), (0, 8, 0)), white, scene.collection)
    H = 2.0
    bs.mesh_object("Wall -y", quad((-2, -2, 0), (4, 0, 0), (0, 0, H)), white, scene.collection)
    bs.mesh_object("Wall +y", quad((-2, 2, 0), (4, 0, 0), (0, 0, H), flip=True), red,
                   scene.collection)
    bs.mesh_object("Wall -x", quad((-2, -2, 0), (0, 4, 0), (0, 0, H), flip=True), white,
                   scene.collection)
    bs.mesh_object("Wall +x", quad((2, -2, 0), (0, 4, 0), (0, 0, H)), white, scene.collection)
    bs.mesh_object("Box", scenes.box((-0.6, -0.4, 0.0), (0.2, 0.4, 0.7)), red, scene.collection)
    if sun:
        light = bpy.data.lights.new("Sun", 'SUN')
        light.energy, light.angle = 3.0, math.radians(3.0)
        o = bpy.data.objects.new("Sun", light)
        scene.collection.objects.link(o)
        o.rotation_euler = (math.radians(40), 0, math.radians(30))
    bs.add_camera(scene, (-1.6, -1.7, 3.6), (0.6, 0.8, 0.3), lens=16.0, sensor=36.0)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.1
    return scene


def test_open_courtyard_of_single_quad_walls_under_a_sky(empty_scene):
    """Inside the courtyard every wall shows its inner side, the light of the sky
    and the court (one map per face showed each wall's brighter outer side: +54..+67 %).
    Full bake, 48 px, Cycles 1024 spp, 64 bounces."""
    scene = courtyard_scene(empty_scene, sun=True)
    rmse, mean, count = compare(scene, "courtyard", True, 1024, 48)
    walls = [bpy.data.objects[n] for n in ("Wall -y", "Wall +y", "Wall -x", "Wall +x")]
    assert all(back_faces(w) == 1 for w in walls)
    assert back_faces(bpy.data.objects["Box"]) == 0
    image = bpy.data.images["ShadowMap Wall -y"]
    assert image.get(map_sampler.TWO_SIDED_KEY) == 1
    assert count > 500
    assert rmse < 0.03 and np.all(np.abs(mean) < 0.01)


def room_shell_scene(scene):
    """A 3 x 3 x 2.4 m room of single-sided quads wound inwards (one object, its +x
    wall around a 2 x 1.4 m window), lit only through the window by a uniform sky."""
    set_world(scene, (0.5, 0.55, 0.6), 2.0)
    white = bs.diffuse_material("White", (0.75, 0.75, 0.75))
    W, H = 1.5, 2.4
    y0, y1, z0, z1 = -1.0, 1.0, 0.6, 2.0
    parts = [quad((-W, -W, 0), (0, 2 * W, 0), (2 * W, 0, 0)),            # floor, up
             quad((-W, -W, H), (2 * W, 0, 0), (0, 2 * W, 0)),            # ceiling, down
             quad((-W, -W, 0), (2 * W, 0, 0), (0, 0, H)),                # y = -W, +y
             quad((-W, W, 0), (0, 0, H), (2 * W, 0, 0)),                 # y = +W, -y
             quad((-W, -W, 0), (0, 0, H), (0, 2 * W, 0)),                # x = -W, +x
             # x = +W facing -x, around the window
             quad((W, -W, 0), (0, 0, z0), (0, 2 * W, 0)),
             quad((W, -W, z1), (0, 0, H - z1), (0, 2 * W, 0)),
             quad((W, -W, z0), (0, 0, z1 - z0), (0, y0 + W, 0)),
             quad((W, y1, z0), (0, 0, z1 - z0), (0, W - y1, 0))]
    bs.mesh_object("Shell", np.concatenate(parts), white, scene.collection)
    bs.add_camera(scene, (-1.3, 1.3, 2.1), (0.4, -0.6, 0.4), lens=16.0, sensor=36.0)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.1
    return scene


def test_single_sided_room_shell_lit_through_a_window_by_a_sky(empty_scene):
    """Inside the shell every face shows its inner side (one map showed the outside's
    sky light inside: +131 %).  Full bake, 32 px, Cycles 4096 spp, 64 bounces: two such references (seeds 0, 1)
    differ by 3.15 % RMSE (2.2 % each), so the bound leaves little room for more
    noise (2048 spp: 5.9 %; a 1.4 x 1.2 m window: noisier still).  Measured 2.40 %,
    mean -0.20 / -0.20 / -0.19 % (against the mean of both references 1.75 %)."""
    scene = room_shell_scene(empty_scene)
    rmse, mean, count = compare(scene, "room shell", True, 4096, 32)
    assert back_faces(bpy.data.objects["Shell"]) > 0
    assert count > 300
    assert rmse < 0.03 and np.all(np.abs(mean) < 0.01)
