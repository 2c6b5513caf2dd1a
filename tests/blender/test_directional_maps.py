"""Directional lighting maps (issue 19, item 3): normal maps respond to the baked light.

A wall with a strong tangent-space normal map, lit from one side by a point light:
Eevee showing directional lighting maps against Cycles rendering the original
material; the plain lighting map's figure beside it.  Plus the hook-up: the
direction image is made, shown, restored and cleared with its lighting map.
"""
import bpy
import numpy as np
import pytest

from shadow_maps.addon import directional, results
from render_compare import eevee_engine, relative_rmse, render_linear
from helpers import EEVEE_FILTER, SIZE, TEXEL, bake_scene, build_cube, data_state, hdri_image, lighting_image, lit_plane, node_state, ok, one_error, run_cli, set_world, slot_state, snapshot, tree, user_scene

#: height-field slope amplitude of the normal map (max tilt atan(SLOPE * sqrt 2) = 32 deg)
SLOPE = 0.45
PERIODS = 8


def normal_map_image(n=512, periods=PERIODS, slope=SLOPE):
    """A tangent-space normal map (n x n, Non-Color) of the height field
    h = a (sin(k u) + sin(k v)) with slopes ``slope`` cos(k u), ``slope`` cos(k v)."""
    t = (np.arange(n) + 0.5) / n * 2.0 * np.pi * periods
    gu = slope * np.cos(t)[None, :]                   # d h / d u along x (columns)
    gv = slope * np.cos(t)[:, None]                   # d h / d v along y (rows, V up)
    nrm = np.stack(np.broadcast_arrays(-gu, -gv, np.ones((n, n))), axis=-1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    px = np.ones((n, n, 4), np.float32)
    px[..., :3] = 0.5 * nrm + 0.5
    image = bpy.data.images.new("Bumps", n, n, float_buffer=True, alpha=False)
    image.colorspace_settings.name = 'Non-Color'
    image.pixels.foreach_set(px.ravel())
    image.update()
    return image


def bumpy_material(image, base=(0.7, 0.7, 0.7)):
    """Principled (no specular, roughness 1: Lambertian in both renderers) with a
    Normal Map node (tangent space, UVMap) fed by ``image``."""
    material = bpy.data.materials.new("Bumpy")
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == 'BSDF_PRINCIPLED')
    bsdf.inputs["Base Color"].default_value = (*base, 1.0)
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    bsdf.inputs["Roughness"].default_value = 1.0
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = "UVMap"
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = 'Linear'
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    normal_map.space = 'TANGENT'
    normal_map.uv_map = "UVMap"
    normal_map.inputs["Strength"].default_value = 1.0
    tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    tree.links.new(tex.outputs["Color"], normal_map.inputs["Color"])
    tree.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    return material


def wall_scene(material, texel=0.05, light=(-1.8, 0.3, 1.1)):
    """A 2 m wall (the plane z = 0) lit from its -x side by a small point light
    (:func:`test_lighting_maps.lit_plane`)."""
    light_data = bpy.data.lights.new("light", 'POINT')
    light_data.energy = 400.0
    light_data.shadow_soft_size = 0.05
    lamp = bpy.data.objects.new("light", light_data)
    lamp.location = light
    return lit_plane(material, "wall", lamp, texel)


def figure(scene, reference):
    ours, _ = render_linear(scene, eevee_engine(), SIZE, samples=16, filter_size=EEVEE_FILTER)
    mask = np.ones((SIZE, SIZE), bool)
    mask[:1], mask[-1:], mask[:, :1], mask[:, -1:] = False, False, False, False
    rmse, mean, _ = relative_rmse(ours, reference, mask)
    return rmse, mean


def with_and_without_directions(scene, cycles, label):
    """Bake lighting maps with and then without *Directional* and compare each Eevee
    render with ``cycles``: ``(with, without)``, each (RMSE, mean (3,)), printed."""
    scene.shadow_maps.directional = True
    bake_scene(scene, 'LIGHTING')
    with_dirs = figure(scene, cycles)
    bpy.ops.shadow_maps.live_lighting()
    scene.shadow_maps.directional = False
    bake_scene(scene, 'LIGHTING')
    plain = figure(scene, cycles)
    print(f"\n{label} vs Cycles: directional RMSE {100 * with_dirs[0]:.2f} % (mean "
          f"{np.round(100 * with_dirs[1], 2)} %), plain lighting map RMSE "
          f"{100 * plain[0]:.2f} % (mean {np.round(100 * plain[1], 2)} %)")
    return with_dirs, plain


@pytest.mark.slow
def test_directional_maps_follow_a_normal_map_within_five_percent_of_cycles():
    """A 2 m wall with a 512² normal map (8 periods of bumps tilting up to 32°), baked
    at 5 cm texels, lit from one side by a point light 33° above the wall's plane at
    its centre, 128 px: directional lighting maps within 5 % relative RMSE of Cycles
    (the issue's bound; measured 1.74 %, mean +0.71 %; without the display's bump
    shadowing term 2.25 %, +1.96 %); the plain lighting map shows the wall flat
    (measured 36.3 %, mean +7.8 %; printed; must be over twice the directional figure
    and above 10 %)."""
    image = normal_map_image()
    material = bumpy_material(image)
    scene, wall = wall_scene(material)
    cycles, _ = render_linear(scene, 'CYCLES', SIZE, samples=128, max_bounces=0)
    scene.shadow_maps.directional = True
    bake_scene(scene, 'LIGHTING')
    lit = results.baked_image(wall)
    direction = directional.direction_image(lit)
    assert direction is not None and direction.name == "ShadowMap wall_dir"
    assert direction[results.IMAGE_MODE_KEY] == directional.MODE
    shown = wall.material_slots[0].material
    assert any(n.type == 'TEX_IMAGE' and n.image == direction for n in shown.node_tree.nodes)
    with_dirs = figure(scene, cycles)
    bpy.ops.shadow_maps.live_lighting()
    scene.shadow_maps.directional = False
    bake_scene(scene, 'LIGHTING')
    assert directional.direction_image(results.baked_image(wall)) is None
    assert "ShadowMap wall_dir" not in bpy.data.images
    plain = figure(scene, cycles)
    print(f"\nnormal-mapped wall vs Cycles: directional lighting maps RMSE "
          f"{100 * with_dirs[0]:.2f} % (mean {np.round(100 * with_dirs[1], 2)} %), plain "
          f"lighting map RMSE {100 * plain[0]:.2f} % (mean {np.round(100 * plain[1], 2)} %)")
    assert with_dirs[0] < 0.05
    assert plain[0] > max(0.10, 2 * with_dirs[0])


@pytest.mark.slow
def test_directional_maps_follow_the_sun_of_an_hdri_world():
    """The normal-mapped wall lit by an equirectangular world instead of a lamp: a dim
    sky and a small sun about 51 degrees from the wall's normal (``test_world.hdri_image``).
    The sun's part keeps its direction (its pixels' mean), the sky's goes in as
    plain light."""
    material = bumpy_material(normal_map_image())
    scene, wall = wall_scene(material)
    bpy.data.objects.remove(bpy.data.objects["light"])
    world = set_world(scene)
    tex = world.node_tree.nodes.new("ShaderNodeTexEnvironment")
    tex.image = hdri_image()
    world.node_tree.links.new(tex.outputs["Color"],
                              world.node_tree.nodes["Background"].inputs["Color"])
    cycles, _ = render_linear(scene, 'CYCLES', SIZE, samples=128, max_bounces=0)
    with_dirs, plain = with_and_without_directions(scene, cycles,
                                                   "normal-mapped wall under an HDRI sun")
    assert with_dirs[0] < 0.05
    assert plain[0] > max(0.10, 2 * with_dirs[0])


def height_image(n=512, periods=PERIODS):
    """A height field image (n x n, Non-Color): 0.5 + (sin(k u) + sin(k v)) / 4."""
    t = (np.arange(n) + 0.5) / n * 2.0 * np.pi * periods
    h = 0.5 + 0.25 * (np.sin(t)[None, :] + np.sin(t)[:, None])
    px = np.ones((n, n, 4), np.float32)
    px[..., :3] = h[..., None]
    image = bpy.data.images.new("Height", n, n, float_buffer=True, alpha=False)
    image.colorspace_settings.name = 'Non-Color'
    image.pixels.foreach_set(px.ravel())
    image.update()
    return image


@pytest.mark.slow
def test_directional_maps_follow_a_bump_node():
    """The same wall with a Bump node (distance 0.1 m on that height field: tilts up to
    about 32 degrees) instead of the normal map: directional maps 0.83 % relative RMSE
    against Cycles, the plain lighting map 44.8 % (measured; Eevee's own live render of
    the material: 2.8 %, it has no bump shadowing term)."""
    material = bumpy_material(height_image())
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == 'BSDF_PRINCIPLED')
    tex = next(n for n in tree.nodes if n.type == 'TEX_IMAGE')
    tex.interpolation = 'Cubic'
    for node in [n for n in tree.nodes if n.type == 'NORMAL_MAP']:
        tree.nodes.remove(node)
    bump = tree.nodes.new("ShaderNodeBump")
    bump.inputs["Distance"].default_value = 0.1
    tree.links.new(tex.outputs["Color"], bump.inputs["Height"])
    tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    scene, wall = wall_scene(material)
    cycles, _ = render_linear(scene, 'CYCLES', SIZE, samples=128, max_bounces=0)
    with_dirs, plain = with_and_without_directions(scene, cycles, "bumped wall")
    assert with_dirs[0] < 0.05
    assert plain[0] > max(0.10, 2 * with_dirs[0])


def test_directional_bake_live_baked_and_clear_restore_everything():
    """Directional bake, Live, Baked, Clear: the user's material (its nodes), the
    slots and the images are as before; the direction image goes with its map."""
    image = normal_map_image(64, 2)
    material = bumpy_material(image)
    scene, wall = wall_scene(material, texel=0.2)
    before, before_nodes, before_slots = snapshot(), node_state(material), slot_state(wall)
    scene.shadow_maps.directional = True
    bake_scene(scene, 'LIGHTING')
    assert "ShadowMap wall_dir" in bpy.data.images
    assert bpy.ops.shadow_maps.live_lighting() == {'FINISHED'}
    assert slot_state(wall) == before_slots and node_state(material) == before_nodes
    assert bpy.ops.shadow_maps.baked_lighting() == {'FINISHED'}
    shown = wall.material_slots[0].material
    assert any(n.type == 'TEX_IMAGE' and n.image.name == "ShadowMap wall_dir"
               for n in shown.node_tree.nodes)
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    assert snapshot() == before and node_state(material) == before_nodes
    assert "ShadowMap wall_dir" not in bpy.data.images


def test_hook_up_with_a_direction_image_restores_and_clears_exactly():
    """A lighting image with a direction image on a plane of several slots (the
    lighting maps' hook-up scene): every converted BSDF reads the direction image;
    restore gives back the slots and the user's materials exactly; clear removes
    both images."""
    obj = user_scene()
    before_slots, before_data = slot_state(obj), data_state()
    image = lighting_image()
    direction = directional.new_image(image, "Bake P_dir", [(2, 2)],
                                      [np.ones((2, 2, 4), np.float32)])
    results.hook_up(obj, image)
    shown = [s.material for s in obj.material_slots]
    reads = [any(n.type == 'TEX_IMAGE' and n.image == direction for n in m.node_tree.nodes)
             for m in shown]
    assert reads == [True, True, False]           # the mean-colour fallback stays plain
    assert {k: v for k, v in data_state()["materials"].items()
            if not k.startswith(results.HOOK_PREFIX)} == before_data["materials"]
    assert results.restore(obj) and slot_state(obj) == before_slots
    assert data_state() == dict(before_data, images=sorted(before_data["images"]
                                                           + ["Bake P", "Bake P_dir"]))
    assert results.reapply(obj) and results.clear(obj)
    assert slot_state(obj) == before_slots and data_state() == before_data


def test_cli_directional_option(tmp_path):
    """``--maps lighting --directional --save --out`` writes ``<map>_dir.exr`` beside
    the lighting map (and into the ``--out`` folder) and the saved scene shows it; ``--directional`` with radiance maps is
    one error line naming the option, and nothing is written."""
    blend = build_cube(tmp_path / "scene" / "cube.blend")
    before = tree(blend.parent)
    one_error(run_cli("bake", blend, "--maps", "radiance", "--directional", "--save"),
              "--directional")
    assert tree(blend.parent) == before
    ok(run_cli("bake", blend, "--texel-size", TEXEL, "--direct-only", "--maps", "lighting",
               "--directional", "--save", "--out", tmp_path / "out"))
    assert sorted(p.name for p in (tmp_path / "out").glob("*.exr")) == [
        "ShadowMap Cube.exr", "ShadowMap Cube_dir.exr"]
    folder = blend.parent / "shadow_maps" / "Scene"
    assert (folder / "ShadowMap Cube.exr").is_file()
    assert (folder / "ShadowMap Cube_dir.exr").is_file()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    cube = bpy.data.objects["Cube"]
    direction = directional.direction_image(results.baked_image(cube))
    assert direction is not None and direction.name == "ShadowMap Cube_dir"
    assert bpy.path.abspath(direction.filepath_raw).endswith("ShadowMap Cube_dir.exr")
    px = np.array(direction.pixels[:]).reshape(-1, 4)
    on = px[:, 3] > 0
    assert on.sum() > 50 and np.isfinite(px).all() and np.abs(px[on, :3]).max() > 0.1


def test_directional_bake_with_bounces_keeps_the_lighting_map():
    """Two walls and bounced light: the directional bake's lighting map is bit for bit
    the plain bake's, and its direction image says which share of each texel's light
    has a direction (``f = r . n0``, at most 1; below 1 where the bounce from the other
    wall adds to the lamp's light)."""
    material = bumpy_material(normal_map_image(64, 2))
    scene, wall = wall_scene(material, texel=0.2)
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(1.0, 0.0, 1.0),
                                     rotation=(0.0, 1.5707963, 0.0))
    bpy.context.active_object.name = "side"
    scene.shadow_maps.indirect = True
    pixels = {}
    for on in (False, True):
        scene.shadow_maps.directional = on
        bake_scene(scene, 'LIGHTING')
        image = results.baked_image(wall)
        pixels[on] = np.array(image.pixels[:], np.float32)
        if on:
            r = np.array(directional.direction_image(image).pixels[:]).reshape(-1, 4)
        bpy.ops.shadow_maps.live_lighting()
    assert np.array_equal(pixels[False], pixels[True])
    baked = r[:, 3] > 0
    f = r[baked, 2]                       # r . n0 on the wall (n0 = +z)
    assert baked.sum() > 50 and np.all(f <= 1.0 + 1e-4) and f.min() >= 0.0
    assert 0.5 < np.median(f) < 0.9999   # the bounce is part of the light, not all of it
