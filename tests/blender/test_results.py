"""Baked images, their storage and the non-destructive hook-up (addon/results.py)."""
import os

import bpy
import numpy as np
import pytest

from shadow_maps.addon import map_images, materials, mesh_layout, results, scene_io
from shadow_maps.core import map_files
from shadow_maps.operators import clear as clear_ops
from shadow_maps.operators import live as live_ops

HALF = 1e-6           # the EXRs are float32: values come back exactly


@pytest.fixture(scope="module", autouse=True)
def operators():
    """Register this task's operators unless operators/__init__.py already does."""
    mine = [c for c in (*clear_ops.classes, *live_ops.classes)
            if not hasattr(bpy.types, c.__name__)]
    for cls in mine:
        bpy.utils.register_class(cls)
    yield
    for cls in reversed(mine):
        bpy.utils.unregister_class(cls)


def gradient(width, height, offset=0.0):
    """RGBA linear in u, v at texel centres (bilinear filtering reproduces it)."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    px = np.ones((height, width, 4), np.float32)
    px[..., 0] = offset + 2.0 * u[None, :]
    px[..., 1] = 0.1 + 0.8 * v[:, None]
    px[..., 2] = 0.25 + offset
    return px


def plane(name, location=(0.0, 0.0, 0.0), uv_offset=(0.0, 0.0)):
    """A 2×2 plane with a ShadowMap UV map = its UVMap shifted by uv_offset."""
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=location)
    obj = bpy.context.active_object
    obj.name = name
    mesh = obj.data
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers["UVMap"].data.foreach_get("uv", uv)
    scene_io.write_uv_map(mesh, uv.reshape(-1, 2) + np.asarray(uv_offset, np.float32))
    return obj


def read_pixels(image):
    px = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(px)
    return px.reshape(image.size[1], image.size[0], image.channels)


def object_level(slot):
    link = slot.link
    slot.link = 'OBJECT'
    material = slot.material
    slot.link = link
    return material


def snapshot(*objects):
    """What clear/restore must give back exactly."""
    state = {"images": sorted(bpy.data.images.keys()),
             "materials": sorted(bpy.data.materials.keys()),
             "meshes": sorted(bpy.data.meshes.keys())}
    for obj in objects:
        mesh = obj.data
        state[obj.name] = dict(
            slots=[(s.link, s.material and s.material.name,
                    object_level(s) and object_level(s).name) for s in obj.material_slots],
            mesh_materials=[m and m.name for m in mesh.materials],
            attributes=sorted(a.name for a in mesh.attributes if not a.name.startswith(".")),
            uv_layers=[uv.name for uv in mesh.uv_layers],
            color_attributes=[c.name for c in mesh.color_attributes],
            object_keys=sorted(obj.keys()), mesh_keys=sorted(mesh.keys()))
    return state


def test_single_page_image_keeps_float32_pixels():
    px = gradient(5, 3)
    px[0, 0, 0] = 123.456
    image = map_images.new_atlas_image("A", [(5, 3)], [px])
    assert image.is_float and image.source == 'FILE' and tuple(image.size) == (5, 3)
    assert image.packed_file is not None and image.colorspace_settings.name == 'Linear Rec.709'
    np.testing.assert_array_equal(read_pixels(image), px)
    with pytest.raises(ValueError):
        map_images.new_atlas_image("bad", [(5, 3)], [np.zeros((5, 3, 4), np.float32)])


def test_pages_become_udim_tiles_saved_next_to_the_blend(tmp_path):
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    pages = [(8, 4), (4, 6), (2, 2)]
    pixels = [gradient(w, h, offset=k) for k, (w, h) in enumerate(pages)]
    image = map_images.new_atlas_image("Tiled", pages, pixels)
    assert image.source == 'TILED'
    assert [(t.number, tuple(t.size)) for t in image.tiles] == [
        (1001, (8, 4)), (1002, (4, 6)), (1003, (2, 2))]
    assert len(image.packed_files) == 3                       # self-contained until stored

    path = map_images.store_image(image, bpy.data.filepath, bpy.context.scene.name, "Tiled")
    assert path == "//shadow_maps/Scene/Tiled.<UDIM>.exr" == image.filepath
    assert len(image.packed_files) == 0
    folder = tmp_path / "shadow_maps" / "Scene"
    assert sorted(os.listdir(folder)) == [map_files.MANIFEST, "Tiled.1001.exr", "Tiled.1002.exr",
                                          "Tiled.1003.exr"]      # the record of what it wrote
    for k, px in enumerate(pixels):
        tile = bpy.data.images.load(str(folder / f"Tiled.{1001 + k}.exr"))
        np.testing.assert_allclose(read_pixels(tile), px, rtol=HALF)


def test_saved_blend_writes_relative_exr(tmp_path):
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    bpy.context.scene.name = "Living Room"
    px = gradient(6, 4)
    image = map_images.new_atlas_image("Cube", [(6, 4)], [px])
    path = map_images.store_image(image, bpy.data.filepath, "Living Room", "Cube")
    assert path == image.filepath == "//shadow_maps/Living Room/Cube.exr"
    assert (tmp_path / "shadow_maps" / "Living Room" / "Cube.exr").is_file()
    assert image.packed_file is None
    image.reload()
    np.testing.assert_allclose(read_pixels(image), px, rtol=HALF)


def test_unsaved_blend_packs_and_survives_save_and_reload(tmp_path):
    assert bpy.data.filepath == ''
    single = map_images.new_atlas_image("Single", [(4, 4)], [gradient(4, 4)])
    tiled = map_images.new_atlas_image("Pages", [(4, 2), (2, 4)],
                                    [gradient(4, 2), gradient(2, 4, 1.0)])
    for image in (single, tiled):
        assert map_images.store_image(image, '', "Scene", image.name) == ''
    assert single.packed_file is not None and len(tiled.packed_files) == 2
    a, b = plane("A"), plane("B", location=(3, 0, 0), uv_offset=(1, 0))
    results.hook_up(a, single)
    results.hook_up(b, tiled)
    blend = tmp_path / "later.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    single, tiled = bpy.data.images["Single"], bpy.data.images["Pages"]
    assert single.packed_file is not None and len(tiled.packed_files) == 2
    np.testing.assert_array_equal(read_pixels(single), gradient(4, 4))   # float32 kept
    assert [(t.number, tuple(t.size)) for t in tiled.tiles] == [(1001, (4, 2)), (1002, (2, 4))]
    a = bpy.data.objects["A"]
    assert results.is_baked(a) and a.material_slots[0].material.name == "ShadowMaps Single"
    assert results.restore(a) and len(a.material_slots) == 0      # it had no slots


def test_hook_up_restore_reapply_are_exact():
    obj = plane("P")
    mesh_a, mesh_b, mesh_c = (bpy.data.materials.new(n) for n in ("MeshA", "MeshB", "MeshC"))
    own_b, hidden = bpy.data.materials.new("OwnB"), bpy.data.materials.new("Hidden")
    for m in (mesh_a, mesh_b, mesh_c):
        obj.data.materials.append(m)
    obj.material_slots[0].link = 'OBJECT'            # object-level material hidden behind
    obj.material_slots[0].material = hidden          # a DATA link
    obj.material_slots[0].link = 'DATA'
    obj.material_slots[1].link = 'OBJECT'
    obj.material_slots[1].material = own_b
    obj.material_slots[2].link = 'OBJECT'            # object link, empty
    before = snapshot(obj)

    image = map_images.new_atlas_image("Bake P", [(2, 2)], [gradient(2, 2)])
    hook = results.hook_up(obj, image)
    assert hook.name == "ShadowMaps Bake P"
    assert [(s.link, s.material) for s in obj.material_slots] == [('OBJECT', hook)] * 3
    assert [m.name for m in obj.data.materials] == ["MeshA", "MeshB", "MeshC"]  # untouched
    assert materials.object_materials(obj) == [mesh_a, own_b, None]          # user's view
    assert results.hook_up(obj, image) == hook                               # idempotent

    assert results.restore(obj)
    after = snapshot(obj)
    keys = after[obj.name].pop("object_keys")
    assert keys == sorted(before[obj.name]["object_keys"] + [results.HOOK_KEY])
    assert after[obj.name] == {k: v for k, v in before[obj.name].items() if k != "object_keys"}
    assert set(after["materials"]) == set(before["materials"]) | {hook.name}  # kept for toggling
    assert after["images"] == [image.name]
    assert results.has_bake(obj) and not results.is_baked(obj)
    assert results.reapply(obj) and obj.material_slots[2].material == hook
    assert results.restore(obj) and snapshot(obj)[obj.name] == dict(
        before[obj.name], object_keys=keys)
    hook_name, image_name = hook.name, image.name
    assert results.clear(obj)
    assert snapshot(obj)[obj.name] == dict(before[obj.name], uv_layers=["UVMap"],
                                           attributes=["UVMap", "position", "sharp_face"])
    assert hook_name not in bpy.data.materials and image_name not in bpy.data.images


def test_object_without_slots_gets_one_and_loses_it_again():
    bpy.ops.mesh.primitive_plane_add()
    obj = bpy.context.active_object
    before = snapshot(obj)
    scene_io.write_uv_map(obj.data, np.zeros((4, 2)))
    image = map_images.new_atlas_image("Bare", [(2, 2)], [gradient(2, 2)])
    results.hook_up(obj, image)
    assert len(obj.data.materials) == 1 and obj.material_slots[0].link == 'OBJECT'
    results.restore(obj)
    assert len(obj.data.materials) == 0
    results.clear(obj)
    assert snapshot(obj) == before


def test_shared_atlas_survives_clearing_one_of_its_objects():
    a, b = plane("A"), plane("B", location=(3, 0, 0))
    image = map_images.new_atlas_image("Scene atlas", [(2, 2)], [gradient(2, 2)])
    hook = results.hook_up(a, image)
    assert results.hook_up(b, image) == hook           # one hook material per image
    assert results.clear(a)
    assert hook.name in bpy.data.materials and image.name in bpy.data.images
    assert results.is_baked(b) and b.material_slots[0].material == hook
    assert results.clear(b)
    assert "ShadowMaps Scene atlas" not in bpy.data.materials
    assert "Scene atlas" not in bpy.data.images


def test_operators_toggle_and_clear_to_the_state_before_any_operator():
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    user = bpy.data.materials.new("User")
    cube.data.materials.append(user)
    other = plane("Other", location=(4, 0, 0))
    other.data.uv_layers.remove(other.data.uv_layers[scene_io.UV_MAP])
    before = snapshot(cube, other)

    assert not bpy.ops.shadow_maps.clear.poll()        # nothing selected is baked yet
    assert not bpy.ops.shadow_maps.live_lighting.poll()
    assert not bpy.ops.shadow_maps.baked_lighting.poll()
    for o in bpy.context.scene.objects:
        o.select_set(o == cube)
    bpy.context.view_layer.objects.active = cube
    assert bpy.ops.shadow_maps.cluster(show=True) == {'FINISHED'}
    assert bpy.ops.shadow_maps.views() == {'FINISHED'}
    assert mesh_layout.LAYOUT_KEY in cube.data.keys()
    image = map_images.new_atlas_image("Cube", [(8, 8), (4, 4)],
                                    [gradient(8, 8), gradient(4, 4)])
    map_images.store_image(image, bpy.data.filepath, "Scene", "Cube")
    results.hook_up(cube, image)

    assert bpy.ops.shadow_maps.live_lighting() == {'FINISHED'}
    assert cube.material_slots[0].material == user
    assert not bpy.ops.shadow_maps.live_lighting.poll()
    assert bpy.ops.shadow_maps.baked_lighting() == {'FINISHED'}
    assert cube.material_slots[0].material.name == "ShadowMaps Cube"

    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    after = snapshot(cube, other)
    for key in before:
        assert after[key] == before[key], key
    assert not bpy.ops.shadow_maps.clear.poll()


def render_engine_eevee(scene):
    engines = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    scene.render.engine = 'BLENDER_EEVEE_NEXT' if 'BLENDER_EEVEE_NEXT' in engines \
        else 'BLENDER_EEVEE'


def eevee_exact(scene, width, height, path):
    """Eevee, one sample, no pixel filter, no view transform, a float32 EXR at ``path``."""
    render_engine_eevee(scene)
    render = scene.render
    render.resolution_x, render.resolution_y, render.resolution_percentage = width, height, 100
    render.filter_size = 0.0
    scene.eevee.taa_render_samples = 1
    scene.view_settings.view_transform = 'Standard'
    scene.view_settings.look = 'None'
    scene.view_settings.exposure, scene.view_settings.gamma = 0.0, 1.0
    render.image_settings.file_format = 'OPEN_EXR'
    render.image_settings.color_depth = '32'
    render.filepath = str(path)


BLOCKS = np.array([[[0.05, 0.5, 1.7], [6.0, 0.2, 0.01]],
                   [[0.3, 3.0, 0.7], [1.0, 1.0, 1.0]]], np.float32)    # [row, column] rgb


def blocks(width, height, scale=1.0):
    """2×2 blocks of constant HDR colour: bilinear filtering is exact inside them."""
    px = np.ones((height, width, 4), np.float32)
    rows = (np.arange(height) * 2) // height
    columns = (np.arange(width) * 2) // width
    px[..., :3] = scale * BLOCKS[rows[:, None], columns[None, :]]
    return px


def test_eevee_shows_exactly_the_baked_radiance_under_strong_light(tmp_path):
    """One Eevee render: a single-page bake on the left, tile 1002 of a UDIM bake on the
    right, a strong sun and a bright world; rendered values must equal the bakes."""
    scene = bpy.context.scene
    left = plane("Left", location=(-1, 0, 0))
    right = plane("Right", location=(1, 0, 0), uv_offset=(1, 0))
    for obj in (left, right):
        user = bpy.data.materials.new(f"User {obj.name}")
        obj.data.materials.append(user)
    junk = np.full((4, 4, 4), 7.0, np.float32)
    results.hook_up(left, map_images.new_atlas_image("L", [(8, 8)], [blocks(8, 8)]))
    results.hook_up(right, map_images.new_atlas_image("R", [(4, 4), (12, 8)],
                                                   [junk, blocks(12, 8, 0.5)]))

    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy = 20.0
    scene.collection.objects.link(bpy.data.objects.new("Sun", sun))
    world = bpy.data.worlds.new("Bright")
    world.color = (1.0, 1.0, 1.0)
    if world.node_tree is not None:
        world.node_tree.nodes["Background"].inputs["Strength"].default_value = 5.0
    scene.world = world
    camera = bpy.data.cameras.new("Camera")
    camera.type, camera.ortho_scale = 'ORTHO', 4.0
    cam = bpy.data.objects.new("Camera", camera)
    cam.location = (0.0, 0.0, 5.0)
    scene.collection.objects.link(cam)
    scene.camera = cam

    eevee_exact(scene, 128, 64, tmp_path / "render.exr")
    bpy.ops.render.render(write_still=True)
    out = read_pixels(bpy.data.images.load(str(tmp_path / "render.exr")))[..., :3]

    # pixel centres → plane UVs: x ∈ [-2, 2] over 128 px, y ∈ [-1, 1] over 64 px
    x = -2.0 + (np.arange(128) + 0.5) * 4.0 / 128
    v = (np.arange(64) + 0.5) / 64
    for columns, width, height, scale in ((x < 0, 8, 8, 1.0), (x > 0, 12, 8, 0.5)):
        u = (x[columns] - x[columns].min()) / 2.0 + 0.5 / 128 * 4.0 / 2.0
        expected = scale * BLOCKS[(v * 2).astype(int)[:, None], (u * 2).astype(int)[None, :]]

        def inside(t, texels):   # ≥ 0.5 texel (bilinear reach) + 0.25 texel from a block edge
            edge = np.abs(t * texels - np.round(t * 2) * texels / 2)
            return edge > 0.75
        mask = inside(v, height)[:, None] & inside(u, width)[None, :]
        assert mask.sum() > 300
        got = out[:, columns][mask]
        # GPU textures and the film are half float: measured max 1.5e-3 relative
        np.testing.assert_allclose(got, expected[mask], rtol=3e-3, atol=1e-4)



def _grazing_render(tmp_path, name, material, uv0, uv1):
    """Eevee's view of a 2 × 2 plane under ``material`` whose ShadowMap UVs span
    [uv0, uv1], 50° off its normal and small (12 px across: about ten map texels a
    pixel): (H, W, 3) and the mask of the plane's pixels."""
    scene = bpy.context.scene
    obj = plane(name)
    uv = np.empty(len(obj.data.loops) * 2, np.float32)
    obj.data.uv_layers["UVMap"].data.foreach_get("uv", uv)
    scene_io.write_uv_map(obj.data, (uv0 + uv.reshape(-1, 2) * (uv1 - uv0)).astype(np.float32))
    obj.data.materials.clear()
    obj.data.materials.append(material)
    camera = bpy.data.cameras.new(name)
    camera.type, camera.ortho_scale = 'ORTHO', 16.0
    cam = bpy.data.objects.new(name, camera)
    angle = np.radians(40.0)                   # 50° off the normal
    cam.location = (0.0, -20.0 * np.cos(angle), 20.0 * np.sin(angle))
    cam.rotation_euler = (np.pi / 2 - angle, 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    scene.world = None
    eevee_exact(scene, 96, 96, tmp_path / f"{name}.exr")
    try:
        bpy.ops.render.render(write_still=True)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.objects.remove(cam)
    out = read_pixels(bpy.data.images.load(str(tmp_path / f"{name}.exr")))[..., :3]
    return out, out.sum(-1) > 1e-3


def test_a_map_seen_small_and_obliquely_shows_no_light_of_the_next_chart(tmp_path):
    """The map's chart (radiance 1) lies 3 texels from another chart 100 × brighter.
    Seen small and obliquely, Eevee's *Linear* lookup (mipmaps and
    Blender's default 2× anisotropic filtering) mixes the bright chart in; the hook
    material's four-texel bilinear lookup (``addon/map_sampler.py``) never reaches past
    one texel, which the margin covers: every plane pixel within 0.2 % of 1 (GPU half
    floats), where the *Linear* lookup of the same map is asserted > 10 % brighter
    somewhere (the test sees the bleeding it guards against)."""
    size = 256
    px = np.ones((size, size, 4), np.float32)
    px[:, 128:, :3] = 100.0                     # the next chart, from column 128
    image = map_images.new_atlas_image("Grazing", [(size, size)], [px])
    uv0, uv1 = np.array([2.5, 2.5]) / size, np.array([124.5, 253.5]) / size

    linear = bpy.data.materials.new("Linear lookup")
    if bpy.app.version < (5, 0, 0):
        linear.use_nodes = True
    tree = linear.node_tree
    tree.nodes.clear()
    uvn = tree.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = scene_io.UV_MAP
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image, tex.interpolation, tex.extension = image, 'Linear', 'EXTEND'
    emission = tree.nodes.new("ShaderNodeEmission")
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(uvn.outputs["UV"], tex.inputs["Vector"])
    tree.links.new(tex.outputs["Color"], emission.inputs["Color"])
    tree.links.new(emission.outputs[0], out.inputs["Surface"])

    hook_px, mask = _grazing_render(tmp_path, "Grazing hook", results.hook_material(image),
                                    uv0, uv1)
    linear_px, linear_mask = _grazing_render(tmp_path, "Grazing linear", linear, uv0, uv1)
    assert mask.sum() > 40
    print(f"hook: {hook_px[mask].min():.4f} .. {hook_px[mask].max():.4f}; "
          f"Linear: up to {linear_px[linear_mask].max():.3f}")
    np.testing.assert_allclose(hook_px[mask], 1.0, rtol=2e-3)
    assert linear_px[linear_mask].max() > 1.1
