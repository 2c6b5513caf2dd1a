"""The bake through the real operators and session, in real Blender."""
import json
import pathlib

import bpy
import numpy as np
import pytest

from shadow_maps.addon import bake_session, mesh_layout, results, scene_io
from shadow_maps.core import executors
from helpers import image_bytes, snapshot

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("stop_after", [0, 1, 3])
def test_cancel_at_any_step_leaves_the_scene_unchanged(cornell, stop_after):
    before = snapshot()
    with executors.SerialExecutor() as executor:
        session = bake_session.BakeSession(bpy.context, scene_io.target_objects(bpy.context, 'ALL'),
                                           executor=executor)
        steps = session.steps()
        for _ in range(stop_after + 1):
            next(steps)
        session.cancel()
    assert snapshot() == before


def test_bake_writes_maps_hooks_materials_and_is_repeatable(cornell):
    before = snapshot()
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    floor = bpy.data.objects["floor"]
    image = results.baked_image(floor)
    assert image is not None and image.name == "ShadowMap floor"
    assert image.packed_files   # never saved: packed
    assert "ShadowMap" in floor.data.uv_layers and "shadow_map_face" in floor.data.attributes
    assert all(s.link == 'OBJECT' for s in floor.material_slots)
    first = {o.name: image_bytes(results.baked_image(o)) for o in bpy.data.objects
             if o.type == 'MESH'}
    assert bpy.context.scene.shadow_maps.last_bake_texels > 0

    # baking twice gives identical images
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    again = {o.name: image_bytes(results.baked_image(o)) for o in bpy.data.objects
             if o.type == 'MESH'}
    assert again == first
    assert len([i for i in bpy.data.images if i.name.startswith("ShadowMap")]) == len(first)

    # back to live lighting: materials and lights exactly as before the bake
    assert bpy.ops.shadow_maps.live_lighting() == {'FINISHED'}
    live = snapshot()
    for name, entry in before["objects"].items():
        assert live["objects"][name]["slots"] == entry["slots"]
    assert {k: v for k, v in live.items() if k.startswith("light ")} == \
        {k: v for k, v in before.items() if k.startswith("light ")}
    for k, v in before.items():
        if k.startswith("nodes "):
            assert live[k] == v

    # clear removes everything the bake added
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    assert snapshot() == before


def test_baking_one_object_leaves_the_others_maps_intact(cornell):
    bpy.ops.shadow_maps.bake()
    others = {o.name: image_bytes(results.baked_image(o)) for o in bpy.data.objects
              if o.type == 'MESH' and o.name != "floor"}
    floor = bpy.data.objects["floor"]
    for o in bpy.context.scene.objects:
        o.select_set(o == floor)
    bpy.context.scene.shadow_maps.objects = 'SELECTED'
    bpy.context.scene.shadow_maps.texel_size = 0.02
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    assert json.loads(floor.data[mesh_layout.LAYOUT_KEY])["texel_size"] == pytest.approx(0.02)
    for name, data in others.items():
        assert image_bytes(results.baked_image(bpy.data.objects[name])) == data


def test_bake_without_emitters_fails_cleanly(empty_scene):
    bpy.ops.mesh.primitive_plane_add()
    before = snapshot()
    with pytest.raises(RuntimeError, match="no emitters"):
        bpy.ops.shadow_maps.bake()
    assert snapshot() == before


def test_eevee_render_of_baked_cornell_box_matches_cycles_direct_light(cornell):
    """Eevee showing the maps vs Cycles path tracing with indirect light off.

    Tolerance 3 % relative RMSE over the lit surfaces (emitters, the pixels next to
    them and edge pixels left out, see render_compare); measured 1.2 %, mean -0.3 %.
    Cycles' own noise at 256 samples is about 0.5 % here (two seeds compared); the
    rest is the maps' bilinear reconstruction at 1 cm texels and penumbra sampling.
    """
    import render_compare as rc
    cornell.shadow_maps.texel_size = 0.01
    cornell.shadow_maps.indirect = False
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    size = 96
    rmse, mean, count = rc.baked_vs_cycles(cornell, size, samples=256, max_bounces=0)
    print(f"\nCornell direct, Eevee(baked) vs Cycles: relative RMSE {100 * rmse:.2f} % over "
          f"{count} px, mean {np.round(100 * mean, 2)} %")
    assert count > 0.4 * size * size
    assert rmse < 0.03
    assert np.all(np.abs(mean) < 0.015)


def test_process_pool_bake_from_blender_equals_in_process_bake(cornell):
    """Workers spawned from Blender run core by path and give the same maps bit for bit."""
    objects = scene_io.target_objects(bpy.context, 'ALL')
    pages = []
    for make in (executors.SerialExecutor, lambda: executors.ProcessExecutor(2)):
        with make() as executor:
            session = bake_session.BakeSession(bpy.context, objects, executor=executor)
            for _ in session.steps():
                pass
            pages.append([p.copy() for p in session.run.result().pages])
    assert len(pages[0]) == len(pages[1]) > 0
    for a, b in zip(*pages):
        assert np.array_equal(a, b)
