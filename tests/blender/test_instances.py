"""Instances and every surface type that renders (issue 31, items 3 and 4).

Linked duplicates (objects sharing one mesh) each get their own UVs and light on a
display helper (addon/display_mesh.py); curves and texts are baked as the mesh
Cycles renders and shown the same way. Each test measures the Eevee render of the
maps against Cycles path tracing, per instance (render_compare.instance_labels)."""
import pathlib

import bpy
import numpy as np
import pytest

from shadow_maps.addon import display_mesh, results, scene_io

ROOT = pathlib.Path(__file__).resolve().parents[2]
import render_compare as rc  # noqa: E402
from helpers import diffuse, mesh_state, stack_state

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier


def lights(scene):
    """A sun from the south-west and a square area light over the east end."""
    sun = bpy.data.lights.new("sun", 'SUN')
    sun.energy, sun.angle = 3.0, np.radians(3.0)
    lamp = bpy.data.objects.new("sun", sun)
    lamp.rotation_euler = (np.radians(40.0), 0.0, np.radians(-35.0))
    scene.collection.objects.link(lamp)
    area = bpy.data.lights.new("area", 'AREA')
    area.energy, area.size = 300.0, 1.0
    lamp = bpy.data.objects.new("area", area)
    lamp.location = (1.8, -0.5, 2.0)
    scene.collection.objects.link(lamp)


def camera(scene, location=(0.0, -5.0, 4.5), tilt=48.0):
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.location = location
    cam.rotation_euler = (np.radians(tilt), 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam


def floor(scene, size=6.0):
    bpy.ops.mesh.primitive_plane_add(size=size)
    obj = bpy.context.active_object
    obj.name = "floor"
    obj.data.materials.append(diffuse("grey", (0.7, 0.7, 0.7)))
    return obj


def linked_duplicates_scene(scene, count=5):
    """A floor and ``count`` boxes of one mesh in a row, each turned its own way, under
    the sun and the area light (each box in its own light and shadow)."""
    floor(scene)
    bpy.ops.mesh.primitive_cube_add(size=0.5)
    first = bpy.context.active_object
    first.data.materials.append(diffuse("warm", (0.8, 0.5, 0.3)))
    boxes = [first]
    for k in range(1, count):
        box = first.copy()               # shares first.data
        scene.collection.objects.link(box)
        boxes.append(box)
    for k, box in enumerate(boxes):
        box.name = f"box{k}"
        box.location = (-2.0 + k, 0.3 * (k % 2), 0.25 + 0.1 * k)
        box.rotation_euler = (0.0, 0.0, np.radians(15.0 * k))
    lights(scene)
    camera(scene)
    settings = scene.shadow_maps
    settings.objects, settings.texel_size, settings.indirect = 'ALL', 0.05, False
    return boxes


def check_per_instance(scene, names, size=96, samples=256, bound=0.03, erode=0):
    labels, label_names = rc.instance_labels(scene, size, emitter_names=())
    eevee, _ = rc.render_linear(scene, rc.eevee_engine(), size, samples=16)
    assert bpy.ops.shadow_maps.live_lighting() == {'FINISHED'}
    cycles, _ = rc.render_linear(scene, 'CYCLES', size, samples=samples, max_bounces=0)
    figures = rc.per_instance_rmse(eevee, cycles, labels, label_names, erode=erode)
    print("  labelled:", {n: int((labels == k).sum()) for k, n in enumerate(label_names)})
    for name, (rmse, mean, count) in sorted(figures.items()):
        print(f"  {name}: RMSE {100 * rmse:.2f} % over {count} px, mean "
              f"{np.round(100 * mean, 2)} %")
    missing = [n for n in names if n not in figures]
    assert not missing, f"not seen by the camera: {missing}"
    worst = max(figures[n][0] for n in names)
    assert worst < bound, f"worst instance {100 * worst:.2f} %"
    return figures


@pytest.mark.parametrize("scope", ['OBJECT', 'SCENE'])
def test_linked_duplicates_each_in_their_own_light(empty_scene, scope):
    """Five boxes of one mesh: each its own helper, UVs and texels (in Whole Scene
    scope, one image), the shared mesh untouched; Eevee of the maps against Cycles
    (direct light) within 3 % RMSE per box and on the floor."""
    scene = empty_scene
    boxes = linked_duplicates_scene(scene)
    mesh = boxes[0].data
    before = mesh_state(mesh)
    scene.shadow_maps.atlas_scope = scope
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    assert mesh_state(mesh) == before and scene_io.UV_MAP not in mesh.uv_layers
    helpers = [display_mesh.helper_of(b) for b in boxes]
    assert None not in helpers and len({h.data.name for h in helpers}) == len(boxes)
    uvs = []
    for helper in helpers:
        uv = np.empty(2 * len(helper.data.loops), np.float32)
        helper.data.uv_layers[scene_io.UV_MAP].data.foreach_get("uv", uv)
        uvs.append(uv)
    images = {results.baked_image(b).name for b in boxes}
    assert len(images) == (1 if scope == 'SCENE' else len(boxes))
    if scope == 'SCENE':             # one image: every box its own place in it
        assert all(not np.array_equal(uvs[0], u) for u in uvs[1:])
    print(f"\nlinked duplicates, {scope}:")
    check_per_instance(scene, ["floor"] + [b.name for b in boxes])


def text_and_curve_scene(scene):
    """A floor, an extruded text standing on it and a bevelled Bézier curve above it."""
    ground = floor(scene, 5.0)
    bpy.ops.object.text_add(location=(-1.2, 0.2, 0.0), rotation=(np.pi / 2, 0.0, 0.0))
    text = bpy.context.active_object
    text.name = "text"
    text.data.body = "ShM"
    text.data.extrude, text.data.size = 0.08, 1.2
    text.data.materials.append(diffuse("cool", (0.3, 0.5, 0.8)))
    text.shadow_maps.texel_size = 0.02        # letters' strokes are a few texels wide
    bpy.ops.curve.primitive_bezier_circle_add(radius=0.6, location=(1.0, -0.4, 0.9))
    curve = bpy.context.active_object
    curve.name = "curve"
    curve.data.dimensions = '2D'
    curve.data.extrude, curve.data.fill_mode = 0.15, 'BOTH'     # a flat-topped disc
    curve.data.materials.append(diffuse("warm", (0.8, 0.5, 0.3)))
    lights(scene)
    camera(scene)
    settings = scene.shadow_maps
    settings.objects, settings.texel_size, settings.indirect = 'ALL', 0.04, False
    return ground, text, curve


def test_text_and_curve_are_baked_and_cast_shadows(empty_scene):
    """A text and an extruded curve get maps (their rendered mesh on a helper, shown
    by the UV modifier) and cast shadows: the floor's map loses the light they block
    (against a bake without them), and Eevee of the maps matches Cycles within 3 %
    RMSE on the floor, the text and the curve."""
    scene = empty_scene
    ground, text, curve = text_and_curve_scene(scene)
    for obj in (text, curve):
        obj.hide_render = True
    scene.shadow_maps.objects = 'SELECTED'
    bpy.ops.object.select_all(action='DESELECT')
    ground.select_set(True)
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    alone = np.array(results.baked_image(ground).pixels[:]).reshape(-1, 4)[:, :3].sum()
    for obj in (text, curve):
        obj.hide_render = False
    scene.shadow_maps.objects = 'ALL'
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    for obj in (text, curve):
        assert results.is_baked(obj) and display_mesh.helper_of(obj) is not None
        assert obj.modifiers[-1].name == display_mesh.MODIFIER
    shaded = np.array(results.baked_image(ground).pixels[:]).reshape(-1, 4)[:, :3].sum()
    print(f"\nfloor's map: {100 * (1 - shaded / alone):.2f} % of its light blocked")
    assert shaded < 0.97 * alone
    check_per_instance(scene, ["floor", "text", "curve"], size=160, erode=1)


def test_clear_leaves_instances_curves_and_texts_as_before(empty_scene):
    """Bake, Live, Baked, Clear on linked duplicates, a text and a curve: objects,
    meshes, curves, materials, node groups, modifiers and custom properties as before."""
    scene = empty_scene
    boxes = linked_duplicates_scene(scene, count=3)
    bpy.ops.object.text_add(location=(0.0, 1.5, 0.0))
    text = bpy.context.active_object
    text.data.extrude = 0.05
    bpy.ops.curve.primitive_bezier_circle_add(radius=0.4, location=(1.5, 1.5, 0.5))
    curve = bpy.context.active_object
    curve.data.extrude = 0.1
    text["user"], curve.data["user"] = 1, "kept"

    def state():
        return dict(
            blocks={k: sorted(getattr(bpy.data, k).keys()) for k in (
                "objects", "meshes", "curves", "materials", "node_groups", "images")},
            objects={o.name: (stack_state(o), sorted(o.keys()),
                              [(s.link, s.material and s.material.name) for s in o.material_slots])
                     for o in scene.objects},
            meshes={m.name: (mesh_state(m), sorted(m.keys())) for m in bpy.data.meshes},
            curves={c.name: sorted(c.keys()) for c in bpy.data.curves})
    before = state()
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    assert all(results.is_baked(o) for o in boxes + [text, curve])
    assert bpy.ops.shadow_maps.live_lighting() == {'FINISHED'}
    assert bpy.ops.shadow_maps.baked_lighting() == {'FINISHED'}
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    after = state()
    after["blocks"]["images"] = before["blocks"]["images"]    # the maps' images stay... none
    assert after == before


def collection_instances_scene(scene, count=10):
    """A floor and a collection (a box, in no scene collection) instanced ``count``
    times by empties, each placed, turned and raised its own way, under the sun and
    the area light."""
    floor(scene)
    asset = bpy.data.collections.new("asset")
    bpy.ops.mesh.primitive_cube_add(size=0.4)
    cube = bpy.context.active_object
    cube.name = "box"
    scene.collection.objects.unlink(cube)
    asset.objects.link(cube)
    cube.location = (0.0, 0.0, 0.2)
    cube.data.materials.append(diffuse("warm", (0.8, 0.5, 0.3)))
    empties = []
    for k in range(count):
        empty = bpy.data.objects.new(f"inst{k}", None)
        empty.instance_type, empty.instance_collection = 'COLLECTION', asset
        empty.location = (-2.0 + 0.9 * (k % 5), -0.6 + 1.2 * (k // 5), 0.1 * k)
        empty.rotation_euler = (0.0, 0.0, np.radians(12.0 * k))
        empty.scale = (1.0 + 0.05 * k,) * 3
        scene.collection.objects.link(empty)
        empties.append(empty)
    lights(scene)
    camera(scene)
    settings = scene.shadow_maps
    settings.objects, settings.texel_size, settings.indirect = 'ALL', 0.05, False
    return cube, empties


@pytest.mark.parametrize("scope", ['OBJECT', 'SCENE'])
def test_collection_instances_each_in_their_own_light(empty_scene, scope):
    """A collection instanced ten times by empties: its box laid out once as a block,
    one block per instance in the atlas (one image per collection with Per Object, the
    scene's with Whole Scene), the display shifting the UVs to the instance's block by
    the empty's custom property (an Attribute node of type Instancer). No warning about
    them; Eevee of the maps against Cycles (direct light) within 3 % RMSE on every
    instance and on the floor. After Clear the scene's data is as before."""
    from shadow_maps.addon import bake_session, map_sampler
    scene = empty_scene
    cube, empties = collection_instances_scene(scene)
    scene.shadow_maps.atlas_scope = scope

    def state():
        blocks = {k: sorted(getattr(bpy.data, k).keys()) for k in (
            "objects", "meshes", "materials", "node_groups", "images", "collections")}
        blocks["images"].remove("Render Result") if "Render Result" in blocks["images"] else 0
        return dict(
            blocks=blocks,
            objects={o.name: (stack_state(o), {k: repr(o[k]) for k in o.keys()},
                              [(s.link, s.material and s.material.name) for s in o.material_slots])
                     for o in bpy.data.objects},
            meshes={m.name: (mesh_state(m), sorted(m.keys())) for m in bpy.data.meshes})
    before = state()
    session = bake_session.BakeSession(bpy.context, scene_io.target_objects(
        bpy.context, 'ALL', bakeable=True))
    session.cancel()
    assert not any("inst" in w for w in session.warnings), session.warnings
    assert state() == before
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    assert results.is_baked(cube) and display_mesh.helper_of(cube) is not None
    image = results.baked_image(cube)
    assert image.get(map_sampler.INSTANCED_KEY)
    assert (image == results.baked_image(bpy.data.objects["floor"])) == (scope == 'SCENE')
    shifts = np.array([e[map_sampler.UV_SHIFT] for e in empties])
    assert len(np.unique(np.round(shifts, 6), axis=0)) == len(empties)
    print(f"\ncollection instances, {scope}:")
    check_per_instance(scene, ["floor"] + [n for n in rc.instance_labels(scene, 96)[1]
                                           if n.startswith("box@")])
    assert bpy.ops.shadow_maps.baked_lighting() == {'FINISHED'}
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    after = state()
    for key in before["blocks"]:
        assert after["blocks"][key] == before["blocks"][key], (key, after["blocks"][key])
    assert after == before


def test_object_shown_itself_and_instanced_keeps_its_display(empty_scene):
    """The box of the instanced collection is also in the scene itself (baked): its own
    maps and display stay as for any object, its instances are not baked (warned by
    name) and cast shadows; the box and the floor within 3 % of Cycles."""
    scene = empty_scene
    cube, empties = collection_instances_scene(scene, count=4)
    scene.collection.objects.link(cube)
    cube.location = (1.5, 1.2, 0.2)
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    assert results.is_baked(cube) and display_mesh.helper_of(cube) is None
    assert scene_io.UV_MAP in cube.data.uv_layers
    assert not any(map_sampler_key in e.keys() for e in empties
                   for map_sampler_key in ("shadow_maps_uv_shift", "shadow_maps_instancer"))
    print("\nobject shown itself and instanced:")
    check_per_instance(scene, ["floor", "box"])
