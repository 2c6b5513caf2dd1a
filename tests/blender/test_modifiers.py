"""Objects whose modifiers change the topology, baked without applying them
(addon/display_mesh.py: a hidden display helper holds the evaluated mesh's
ShadowMap UVs, a Geometry Nodes modifier at the end of the stack shows them)."""
import pathlib

import bpy
import numpy as np
import pytest

from shadow_maps.addon import (bake_session, display_mesh, estimates, mesh_layout, panel_state,
                               scene_io)
from shadow_maps.core import executors
from helpers import diffuse, mesh_state, stack_state

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

ROOT = pathlib.Path(__file__).resolve().parents[2]


def add(op, name, material, **kw):
    op(**kw)
    obj = bpy.context.active_object
    obj.name = name
    obj.data.materials.append(material)
    return obj


def modifier_scene(scene):
    """A floor (Subdivision Surface), a box (Array), a pair of boxes (Mirror), a
    bevelled cube (Bevel), a wall panel (Solidify), under a point light; direct
    light only, 5 cm texels, a camera looking down at 45 degrees."""
    grey = diffuse("grey", (0.7, 0.7, 0.7))
    warm = diffuse("warm", (0.8, 0.5, 0.3))
    cool = diffuse("cool", (0.3, 0.5, 0.8))
    floor = add(bpy.ops.mesh.primitive_plane_add, "floor", grey, size=5.0)
    sub = floor.modifiers.new("Subdivision", 'SUBSURF')   # a flat plane stays flat
    sub.levels = sub.render_levels = 2
    box = add(bpy.ops.mesh.primitive_cube_add, "array", warm, size=0.5,
              location=(-1.6, -0.8, 0.25))
    array = box.modifiers.new("Array", 'ARRAY')
    array.count, array.relative_offset_displace = 3, (1.4, 0.0, 0.0)
    pair = add(bpy.ops.mesh.primitive_cube_add, "mirror", cool, size=0.4,
               location=(0.9, 0.6, 0.2))
    mirror = pair.modifiers.new("Mirror", 'MIRROR')
    mirror.use_axis = (True, False, False)
    mirror.mirror_object = floor                 # mirrored across the floor's YZ plane
    bev = add(bpy.ops.mesh.primitive_cube_add, "bevel", warm, size=0.6,
              location=(0.0, -0.3, 0.3))
    bevel = bev.modifiers.new("Bevel", 'BEVEL')
    bevel.width, bevel.segments = 0.08, 1
    wall = add(bpy.ops.mesh.primitive_plane_add, "solidify", cool, size=1.2,
               location=(0.3, 1.6, 0.6), rotation=(np.pi / 2, 0.0, 0.0))
    solid = wall.modifiers.new("Solidify", 'SOLIDIFY')
    solid.thickness = 0.15
    light = bpy.data.lights.new("light", 'POINT')
    light.energy, light.shadow_soft_size = 800.0, 0.3
    lamp = bpy.data.objects.new("light", light)
    lamp.location = (1.5, -1.5, 3.5)
    scene.collection.objects.link(lamp)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.location = (0.0, -5.2, 4.6)
    cam.rotation_euler = (np.radians(48.0), 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    settings = scene.shadow_maps
    settings.objects, settings.texel_size, settings.indirect = 'ALL', 0.05, False
    return [floor, box, pair, bev, wall]


def test_modifier_objects_bake_without_applying_and_match_cycles(empty_scene):
    """Array, Subdivision Surface, Mirror, Bevel and Solidify kept live: the Eevee
    render of the maps against Cycles path tracing, direct light (max bounces 0).

    Tolerance 3 % relative RMSE over flat-face pixels (render_compare: edge pixels
    and the lamp left out), the issue's bound; as the Cornell direct test, the rest
    is the maps' bilinear reconstruction at 5 cm texels, penumbrae and Cycles' noise
    at 256 samples (about 0.5 %). Measured 2.09 % over 3,747 px, mean -0.17 / -0.14 /
    -0.12 % (R, G, B); the whole test about 8 s on the shared 2-core machine.
    """
    import render_compare as rc
    scene = empty_scene
    objects = modifier_scene(scene)
    stacks = {o.name: [m.name for m in o.modifiers] for o in objects}
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    depsgraph = bpy.context.evaluated_depsgraph_get()
    for obj in objects:
        assert [m.name for m in obj.modifiers] == stacks[obj.name] + [display_mesh.MODIFIER]
        assert scene_io.UV_MAP not in obj.data.uv_layers        # the original mesh untouched
        evaluated = obj.evaluated_get(depsgraph).data
        helper = display_mesh.helper_of(obj).data
        assert len(helper.loops) == len(evaluated.loops) != len(obj.data.loops)
        uv = np.empty(2 * len(evaluated.loops), np.float32)
        evaluated.uv_layers[scene_io.UV_MAP].data.foreach_get("uv", uv)
        mine = np.empty_like(uv)
        helper.uv_layers[scene_io.UV_MAP].data.foreach_get("uv", mine)
        assert np.array_equal(uv, mine)                        # the helper's, corner by corner
        assert not display_mesh.helper_of(obj).users_collection
    size = 96
    rmse, mean, count = rc.baked_vs_cycles(scene, size, samples=256, max_bounces=0)
    print(f"\nmodifiers, direct, Eevee(baked) vs Cycles: relative RMSE {100 * rmse:.2f} % over "
          f"{count} px, mean {np.round(100 * mean, 2)} %")
    assert count > 0.3 * size * size
    assert rmse < 0.03


def test_clear_leaves_modifiers_and_mesh_data_as_before(empty_scene):
    """Bake, Live, Baked, Clear: every modifier's RNA properties, the modifier list
    and the mesh data (vertex coordinates, polygon and loop counts, UV layers,
    attributes, custom properties) exactly as before; no helper object, mesh or node
    group left."""
    objects = modifier_scene(empty_scene)
    before = {o.name: (stack_state(o), mesh_state(o.data), sorted(o.keys())) for o in objects}
    datablocks = (sorted(bpy.data.objects.keys()), sorted(bpy.data.meshes.keys()),
                  sorted(bpy.data.node_groups.keys()))
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    for obj in objects:        # while baked: the user's modifiers as they were
        assert stack_state(obj)[:-1] == before[obj.name][0]
        assert mesh_state(obj.data) == before[obj.name][1]
    assert bpy.ops.shadow_maps.live_lighting() == {'FINISHED'}
    for obj in objects:
        assert stack_state(obj) == before[obj.name][0]
    assert bpy.ops.shadow_maps.baked_lighting() == {'FINISHED'}
    assert all(o.modifiers[-1].name == display_mesh.MODIFIER for o in objects)
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    for obj in objects:
        assert (stack_state(obj), mesh_state(obj.data), sorted(obj.keys())) == before[obj.name]
    assert (sorted(bpy.data.objects.keys()), sorted(bpy.data.meshes.keys()),
            sorted(bpy.data.node_groups.keys())) == datablocks


def test_maps_are_stale_after_a_modifier_edit(empty_scene):
    """The layout record's geometry digest against the evaluated mesh: a modifier
    edit, a mesh edit and a move make the maps stale (the panel lists them); undoing
    the edit makes them current again."""
    objects = modifier_scene(empty_scene)
    box, plain = objects[1], objects[0]
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    graph = bpy.context.evaluated_depsgraph_get
    assert not any(mesh_layout.is_stale(o, graph()) for o in objects)
    assert panel_state.stale_objects(bpy.context, graph()) == []
    box.modifiers["Array"].count = 4
    assert mesh_layout.is_stale(box, graph())
    assert panel_state.stale_objects(bpy.context, graph()) == [box]
    box.modifiers["Array"].count = 3
    assert not mesh_layout.is_stale(box, graph())
    box.modifiers["Array"].show_render = box.modifiers["Array"].show_viewport = False
    assert mesh_layout.is_stale(box, graph())
    box.modifiers["Array"].show_render = box.modifiers["Array"].show_viewport = True
    z = plain.data.vertices[0].co.z
    plain.data.vertices[0].co.z = z + 0.01                # the mesh under the Subdivision
    plain.data.update()
    assert mesh_layout.is_stale(plain, graph())
    plain.data.vertices[0].co.z = z
    plain.data.update()
    assert not mesh_layout.is_stale(plain, graph())
    box.location.x += 0.1
    assert mesh_layout.is_stale(box, graph())


def test_displace_estimate_within_a_factor_two_of_the_texels_made(empty_scene):
    """A cube with Subdivision (simple, 5 levels) and a Displace of a Clouds texture:
    the estimate the Bake button and the command line use (``exact``) against the
    texels the bake's direct pass really makes. Bound: a factor 2 (the issue's).
    Measured: equal (the evaluated mesh is laid out as the bake will); the area of
    the original cube gives 11,040 (24 m² / 5 cm², the estimate before).
    """
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    sub = cube.modifiers.new("Subdivision", 'SUBSURF')
    sub.subdivision_type, sub.levels, sub.render_levels = 'SIMPLE', 5, 5
    texture = bpy.data.textures.new("clouds", 'CLOUDS')
    texture.noise_scale = 0.25
    displace = cube.modifiers.new("Displace", 'DISPLACE')
    displace.texture, displace.strength = texture, 1.5
    lamp = bpy.data.objects.new("light", bpy.data.lights.new("light", 'SUN'))
    empty_scene.collection.objects.link(lamp)
    settings = empty_scene.shadow_maps
    settings.objects, settings.texel_size, settings.indirect = 'ALL', 0.05, False
    objects = scene_io.target_objects(bpy.context, 'ALL')
    estimated = estimates.summary(objects, settings, exact=True)[0]
    panel = estimates.estimate_texels(objects, settings)          # remembered since
    with executors.SerialExecutor() as executor:
        session = bake_session.BakeSession(bpy.context, objects, executor=executor)
        for _ in session.layout_steps():
            pass
        made = session.total
        session.cancel()
    print(f"\nDisplace: estimated {estimated:,} texels, made {made:,} "
          f"({made / estimated:.2f} x)")
    assert made / 2 <= estimated <= 2 * made
    assert panel == estimated


def test_preview_rolled_back_and_a_second_bake_leave_one_helper(empty_scene):
    """A preview rolled back removes the helper it made (objects, meshes, node groups,
    stacks and meshes as before); a second bake replaces the first one's helper."""
    objects = modifier_scene(empty_scene)
    state = lambda: ({o.name: (stack_state(o), mesh_state(o.data), sorted(o.keys()))
                      for o in objects}, sorted(bpy.data.objects.keys()),
                     sorted(bpy.data.meshes.keys()), sorted(bpy.data.node_groups.keys()))
    for baked in (False, True):
        if baked:
            assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
        before = state()
        with executors.SerialExecutor() as executor:
            session = bake_session.BakeSession(bpy.context, objects, executor=executor)
            for _ in session.steps():
                pass
            session.preview()
            assert all(display_mesh.helper_of(o) is not None for o in objects)
            session.rollback()
        assert state() == before
    helpers = [display_mesh.helper_of(o) for o in objects]
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    assert len(bpy.data.objects) == len(before[1])
    assert all(display_mesh.helper_of(o) not in (None, h) for o, h in zip(objects, helpers))
