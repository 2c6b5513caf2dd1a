"""Light groups in real Blender: a room lit by a lamp (group 'lamp') and by the sky
through a window (the world's group 'sky'); each group's maps against a Cycles render
of its light alone, the groups' sum against the full bake, the display's intensity
against Eevee, linear and without a rebake."""
import pathlib
import time

import bpy
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
import render_compare as rc  # noqa: E402
from helpers import set_world, slab, window_room_shell  # noqa: E402
import build_samples as bs  # noqa: E402
import pytest

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

SIZE = 32


def room(scene):
    """The window room of test_world (3 x 3 x 2.4 m, 1 x 1 m window) under a uniform
    sky, with a 150 W point lamp inside; 0.1 m texels."""
    w = set_world(scene, (0.6, 0.7, 0.9), 1.0)
    w.lightgroup = "sky"
    window_room_shell(scene)
    data = bpy.data.lights.new("Lamp", 'POINT')
    data.energy = 150.0
    data.color = (1.0, 0.8, 0.6)
    data.shadow_soft_size = 0.1
    lamp = bpy.data.objects.new("Lamp", data)
    lamp.location = (-0.6, 0.6, 1.8)
    lamp.lightgroup = "lamp"
    scene.collection.objects.link(lamp)
    bs.add_camera(scene, (-1.2, 1.2, 2.2), (0.2, -0.6, 0.0), lens=18.0, sensor=36.0)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.1
    scene.shadow_maps.indirect = True
    return scene


def _pixels(image):
    a = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(a)
    return a.reshape(-1, 4)


def _eevee(scene, lamp, sky):
    groups = scene.shadow_maps.light_groups
    groups["lamp"].intensity, groups["sky"].intensity = lamp, sky
    return rc.render_linear(scene, rc.eevee_engine(), SIZE, samples=16)[0]


def test_two_light_groups_sum_dim_and_match_cycles(empty_scene):
    scene = room(empty_scene)
    t0 = time.perf_counter()
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    seconds = time.perf_counter() - t0
    groups = scene.shadow_maps.light_groups
    assert sorted(g.name for g in groups) == ["lamp", "sky"]
    floor = bpy.data.objects["Floor"]
    image = next(i for i in bpy.data.images if i.name.startswith("ShadowMap")
                 and floor.name in i.name and "[" not in i.name)
    from shadow_maps.addon import light_groups
    parts = light_groups.group_images(image)
    assert [label for label, _ in parts] == ["lamp", "sky"]
    # (1) the groups at intensity 1 add up to the full bake (float32 rounding)
    full = _pixels(image)
    total = sum(_pixels(gi).astype(np.float64) for _, gi in parts)
    np.testing.assert_allclose(total[:, :3], full[:, :3], rtol=1e-6, atol=1e-7)
    lamp_px, sky_px = (_pixels(gi)[:, :3].sum() for _, gi in parts)
    assert lamp_px > 0.05 * full[:, :3].sum() and sky_px > 0.05 * full[:, :3].sum()
    # (2) the display: linear in each group's intensity, no rebake.  Eevee's film is half
    # float (11-bit mantissa, 4.9e-4 relative per value; three renders enter each
    # comparison): measured max 2.4e-3 relative over 2,538 values
    mask = rc.comparison_mask(scene, SIZE, set())
    both = _eevee(scene, 1.0, 1.0)
    lamp_only = _eevee(scene, 1.0, 0.0)
    sky_only = _eevee(scene, 0.0, 1.0)
    lamp_double = _eevee(scene, 2.0, 1.0)
    np.testing.assert_allclose(lamp_only[mask] + sky_only[mask], both[mask], rtol=5e-3,
                               atol=1e-5)
    np.testing.assert_allclose(lamp_double[mask], both[mask] + lamp_only[mask], rtol=5e-3,
                               atol=1e-5)
    groups["lamp"].intensity = groups["sky"].intensity = 1.0
    # (3) each group against Cycles with that group's light alone, two seeds each: the
    # reference's own noise (their difference / 2, relative) bounds what a 3 % RMSE
    # criterion can see at these sample counts
    bpy.ops.shadow_maps.live_lighting()
    lamp_obj = bpy.data.objects["Lamp"]
    bg = scene.world.node_tree.nodes["Background"].inputs["Strength"]

    def cycles(samples):
        a, b = (rc.render_linear(scene, 'CYCLES', SIZE, samples=samples, max_bounces=64,
                                 seed=s)[0] for s in (0, 1))
        noise = rc.relative_rmse(a, b, mask)[0] / 2.0      # of their mean
        return 0.5 * (a + b), noise
    bg.default_value = 0.0
    cyc_lamp = cycles(1024)
    bg.default_value = 1.0
    lamp_obj.hide_render = True
    cyc_sky = cycles(4096)
    lamp_obj.hide_render = False
    out = {}
    for name, ours, (ref, noise) in (("lamp", lamp_only, cyc_lamp), ("sky", sky_only, cyc_sky)):
        out[name] = rc.relative_rmse(ours, ref, mask) + (noise,)
    settings = scene.shadow_maps
    print(f"\nbake {seconds:.1f} s, of which the light groups "
          f"{settings.last_bake_group_seconds:.1f} s; "
          f"Eevee vs Cycles (mean of 2 seeds), {SIZE} px: "
          + "; ".join(f"{k} RMSE {100 * v[0]:.2f} % (reference noise {100 * v[3]:.2f} %) "
                      f"mean {np.round(100 * v[1], 2)} % over {v[2]} px"
                      for k, v in out.items()))
    for name, (rmse, mean, count, noise) in out.items():
        assert count > 100
        assert np.all(np.abs(mean) < 0.03), (name, mean)
        assert rmse ** 2 < 0.03 ** 2 + noise ** 2, (name, rmse, noise)


def _lamp(scene, name, location, energy, group):
    data = bpy.data.lights.new(name, 'POINT')
    data.energy = energy
    ob = bpy.data.objects.new(name, data)
    ob.location = location
    ob.lightgroup = group
    scene.collection.objects.link(ob)
    return ob


def test_group_settings_drivers_and_clear(empty_scene):
    """Direct light on a slab from two lamps in groups 'a' and ''; the settings get an
    entry per group, the display's factors are driven by them, an intensity keyframe
    reaches the node, a second bake keeps the user's intensity, and Clear removes the
    group images with the bake's."""
    scene = empty_scene
    grey = bs.diffuse_material("Grey", (0.5, 0.5, 0.5))
    slab("Ground", (-1, -1, -0.1), (1, 1, 0.0), grey, scene)
    _lamp(scene, "A", (-0.5, 0, 1), 50.0, "a")
    _lamp(scene, "B", (0.5, 0, 1), 50.0, "")
    s = scene.shadow_maps
    s.objects, s.texel_size, s.indirect, s.use_world = 'ALL', 0.2, False, False
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    assert sorted(g.name for g in s.light_groups) == ["Ungrouped", "a"]
    s.light_groups["a"].intensity = 0.25
    s.light_groups["a"].keyframe_insert("intensity", frame=1)
    s.light_groups["a"].intensity = 3.0
    s.light_groups["a"].keyframe_insert("intensity", frame=10)
    scene.frame_set(10)
    from shadow_maps.addon import light_groups, results
    ground = bpy.data.objects["Ground"]
    image = results.baked_image(ground)
    parts = light_groups.group_images(image)
    assert [label for label, _ in parts] == ["", "a"]
    mat = next(m for m in bpy.data.materials if m.get(results.HOOK_IMAGE_KEY) == image)
    node = mat.node_tree.nodes["Light Group a Intensity"]
    drivers = {d.data_path for d in mat.node_tree.animation_data.drivers}
    assert f'nodes["{node.name}"].outputs[0].default_value' in drivers
    assert abs(node.outputs[0].default_value - 3.0) < 1e-6
    scene.frame_set(1)
    assert abs(node.outputs[0].default_value - 0.25) < 1e-6
    # a second bake keeps the user's settings
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    assert abs(s.light_groups["a"].intensity - 0.25) < 1e-6
    names = {gi.name for _, gi in light_groups.group_images(results.baked_image(ground))}
    assert len(names) == 2
    ground.select_set(True)
    bpy.context.view_layer.objects.active = ground
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    assert not names & {i.name for i in bpy.data.images}


def _two_lamps_over_ground(scene):
    """A 2 m ground lit by two 50 W lamps in groups 'a' and 'b', direct light only at
    0.2 m texels; returns the scene's settings."""
    slab("Ground", (-1, -1, -0.1), (1, 1, 0.0), bs.diffuse_material("G", (0.5,) * 3), scene)
    _lamp(scene, "A", (-0.5, 0, 1), 50.0, "a")
    _lamp(scene, "B", (0.5, 0, 1), 50.0, "b")
    s = scene.shadow_maps
    s.objects, s.texel_size, s.indirect, s.use_world = 'ALL', 0.2, False, False
    return s


def test_lighting_maps_bake_one_map_set_and_say_so(empty_scene):
    """Light groups are radiance maps' only: a lighting-maps bake of a grouped scene
    makes no group images and reports it."""
    scene = empty_scene
    s = _two_lamps_over_ground(scene)
    s.map_mode = 'LIGHTING'
    from shadow_maps.addon import bake_session, light_groups, results
    session = bake_session.BakeSession(bpy.context, [bpy.data.objects["Ground"]])
    for _ in session.steps():
        pass
    session.finish()
    assert session.group_pages is None
    assert any("light groups" in w for w in session.warnings)
    assert light_groups.group_images(results.baked_image(bpy.data.objects["Ground"])) == []
    assert len(s.light_groups) == 0


def test_gltf_export_writes_the_sum(empty_scene, tmp_path):
    """docs/gltf.md: a grouped bake exports one map per object, the full bake's pixels
    (the groups' sum), not one per group."""
    import json as json_mod
    from shadow_maps.addon import gltf_export, results
    scene = empty_scene
    s = _two_lamps_over_ground(scene)
    s.atlas_scope = 'SCENE'
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    image = results.baked_image(bpy.data.objects["Ground"])
    report = gltf_export.export_gltf(bpy.context, str(tmp_path / "groups.glb"))
    data = (tmp_path / "groups.glb").read_bytes()
    length = int.from_bytes(data[12:16], "little")
    doc = json_mod.loads(data[20:20 + length])
    assert report["images"] == 1 and len(doc["images"]) == 1
    assert image.name in report["clipped"]
