"""Lighting maps (issue 19): irradiance maps shown with the material's own colour.

A lighting map stores irradiance / pi; the display material (a copy of the user's,
``addon/display.py``) multiplies it with the material's own base colour at full
resolution, optionally with the specular lobes live in Eevee. *Automatic* maps (the
default since issue 35) are lighting maps for textured materials. Renders are small
(128 px) to keep each test well under a minute.
"""
import bpy
import numpy as np
import pytest

from shadow_maps.addon import map_images, results, scene_io
from render_compare import eevee_engine, relative_rmse, render_linear
from helpers import EEVEE_FILTER, SIZE, TEXEL, RecordingLayout, bake_scene, build_cube, checker_image, data_state, image_bytes, lighting_image, lit_plane, new_session, ok, one_error, principled_material, run_cli, run_until, slot_state, snapshot, tree, user_scene


def floor_scene(material, texel=0.05):
    """A 2 m floor under a 0.6 m square area light (:func:`lit_plane`)."""
    light_data = bpy.data.lights.new("light", 'AREA')
    light_data.size = 0.6
    light_data.energy = 150.0
    light = bpy.data.objects.new("light", light_data)
    light.location = (0.3, -0.2, 1.2)
    light.visible_camera = False
    return lit_plane(material, "floor", light, texel)


def floor_figures(scene, reference, eevee_samples=16):
    """(relative RMSE, mean per channel) of Eevee's render against ``reference``."""
    ours, _ = render_linear(scene, eevee_engine(), SIZE, samples=eevee_samples,
                            filter_size=EEVEE_FILTER)
    mask = np.ones((SIZE, SIZE), bool)
    mask[:1], mask[-1:], mask[:, :1], mask[:, -1:] = False, False, False, False
    rmse, mean, _ = relative_rmse(ours, reference, mask)
    return rmse, mean


@pytest.mark.slow
def test_lighting_maps_keep_a_texture_finer_than_the_texels():
    """A 1024² checker of 32-pixel squares (6.25 cm) over a 2 m floor, baked at 5 cm
    texels, rendered 128 px (1.6 cm a pixel) from above. Lighting maps: Eevee within
    3 % relative RMSE of Cycles (256 spp) over the floor (the issue's bound; measured
    0.22 %, mean -0.15 %: Cycles' noise and the maps' interpolation of a smooth
    light). Radiance maps show each 5 cm texel's mean colour: 54.5 % (printed; must
    stay above 10 %). The texture samples *Closest*: at *Linear* Eevee reads this 8 x
    minified texture through its mipmaps and Cycles integrates the pixel, 23.9 % apart
    with no map at all (an Emission of the texture), so the comparison would measure
    the renderers' texture filtering, not the maps (docs/bake.md, Lighting maps)."""
    image = checker_image()
    material = principled_material("Checker", image=image, specular=0.0, roughness=1.0)
    scene, floor = floor_scene(material)
    cycles, _ = render_linear(scene, 'CYCLES', SIZE, samples=256, max_bounces=0)
    bake_scene(scene, 'LIGHTING')
    lighting = floor_figures(scene, cycles)
    assert results.image_mode(results.baked_image(floor)) == 'LIGHTING'
    shown = floor.material_slots[0].material
    assert results.is_hook_material(shown) and shown != material
    assert any(n.type == 'TEX_IMAGE' and n.image == image for n in shown.node_tree.nodes)
    bpy.ops.shadow_maps.live_lighting()
    bake_scene(scene, 'RADIANCE')
    radiance = floor_figures(scene, cycles)
    bpy.ops.shadow_maps.live_lighting()
    default = scene.shadow_maps.bl_rna.properties["map_mode"].default
    bake_scene(scene, default)                    # the default: Automatic
    auto = floor_figures(scene, cycles)
    print(f"\nchecker floor vs Cycles: lighting maps RMSE {100 * lighting[0]:.2f} % "
          f"(mean {np.round(100 * lighting[1], 2)} %), radiance maps RMSE "
          f"{100 * radiance[0]:.2f} % (mean {np.round(100 * radiance[1], 2)} %), "
          f"default ({default}) RMSE {100 * auto[0]:.2f} %")
    assert lighting[0] < 0.03
    assert np.all(np.abs(lighting[1]) < 0.02)
    assert radiance[0] > 0.10
    # the default keeps the texture: Automatic chose lighting maps for it
    assert default == 'AUTO' and scene.shadow_maps.last_bake_map_mode == 'LIGHTING'
    assert results.image_mode(results.baked_image(floor)) == 'LIGHTING'
    assert auto[0] < 0.03


@pytest.mark.slow
def test_live_specular_brings_the_mean_within_two_percent_of_cycles():
    """A default Principled (Specular IOR Level 0.5, Roughness 0.5) floor under a
    square area light, seen from above (the highlight in view): with lighting maps
    and live specular, Eevee's mean over the floor is within 2 % of Cycles' (128 spp;
    the issue's bound; measured -0.44 %, RMSE 0.56 %); radiance maps miss the
    specular lobe: -6.5 / -9.4 / -14.8 % (R, G, B; white specular on a brown base),
    asserted below -2 %."""
    material = principled_material("Glossy", base=(0.6, 0.45, 0.3))
    scene, floor = floor_scene(material)
    cycles, _ = render_linear(scene, 'CYCLES', SIZE, samples=128, max_bounces=0)
    bake_scene(scene, 'LIGHTING', specular=True)
    live = floor_figures(scene, cycles)
    bpy.ops.shadow_maps.live_lighting()
    bake_scene(scene, 'RADIANCE')
    radiance = floor_figures(scene, cycles)
    print(f"\nspecular floor vs Cycles, mean: live specular {np.round(100 * live[1], 2)} % "
          f"(RMSE {100 * live[0]:.2f} %), radiance {np.round(100 * radiance[1], 2)} %")
    assert np.all(np.abs(live[1]) < 0.02)
    assert np.mean(radiance[1]) < -0.02          # the specular lobe is missing


# ---------------------------------------------------------------- hook-up: exact restore


@pytest.mark.parametrize("specular", [False, True])
def test_lighting_hook_up_restore_reapply_switch_and_clear_are_exact(specular):
    """Lighting display materials on every slot (the user's materials' nodes unchanged,
    the user's view of the slots unchanged); restore, reapply, a switch to radiance and
    back, and clear give back the slots, materials and data exactly."""
    obj = user_scene()
    before_slots, before_data = slot_state(obj), data_state()
    users = [bpy.data.materials[n] for n in ("Textured", "Metal")] + [None]
    image = lighting_image()
    warnings = []
    first = results.hook_up(obj, image, specular=specular, warnings=warnings)
    shown = [s.material for s in obj.material_slots]
    assert all(s.link == 'OBJECT' for s in obj.material_slots)
    assert all(results.is_hook_material(m) for m in shown) and len(set(shown)) == 3
    assert first == shown[0] and shown[0].get(results.DISPLAY_SOURCE_KEY) == users[0]
    assert [m.get(results.DISPLAY_KIND_KEY) for m in shown] == ['COPY', 'COPY', 'MEAN']
    assert all(bool(m[results.DISPLAY_SPECULAR_KEY]) == specular for m in shown)
    from shadow_maps.addon import materials
    assert materials.object_materials(obj) == [users[0], users[1], None]
    assert {k: v for k, v in data_state()["materials"].items()
            if not k.startswith(results.HOOK_PREFIX)} == before_data["materials"]
    assert warnings == []
    # the display keeps the user's texture node and reads the map on ShadowMap UVs
    nodes = shown[0].node_tree.nodes
    assert any(n.type == 'TEX_IMAGE' and n.image.name == "Checker" for n in nodes)
    assert any(n.type == 'UVMAP' and n.uv_map == scene_io.UV_MAP for n in nodes)
    assert any(n.type == 'TEX_IMAGE' and n.image == image for n in nodes)
    lit = [n for n in shown[1].node_tree.nodes if n.type == 'BSDF_PRINCIPLED']
    assert len(lit) == (2 if specular else 1)      # metal part kept live with specular
    assert results.hook_up(obj, image, specular=specular) == first     # idempotent
    image_name = image.name

    assert results.restore(obj)
    assert slot_state(obj) == before_slots
    assert data_state() == dict(before_data, images=sorted(before_data["images"]
                                                           + [image_name]))
    assert results.reapply(obj) and obj.material_slots[1].material.get(
        results.DISPLAY_SOURCE_KEY) == users[1]

    radiance = map_images.new_atlas_image("Bake P radiance", [(2, 2)], [np.ones((2, 2, 4),
                                                                             np.float32)])
    hook = results.hook_up(obj, radiance)          # switch: no display material left
    assert [s.material for s in obj.material_slots] == [hook] * 3
    hook_name = hook.name
    assert not [m for m in bpy.data.materials if m.get(results.DISPLAY_KIND_KEY)]
    assert image_name not in bpy.data.images.keys()          # replaced, unused: gone
    again = lighting_image("Bake P again")
    results.hook_up(obj, again, specular=specular)   # and back: no radiance hook left
    assert hook_name not in bpy.data.materials.keys()
    assert "Bake P radiance" not in bpy.data.images.keys()
    assert results.restore(obj) and slot_state(obj) == before_slots
    assert results.reapply(obj)
    assert results.clear(obj)
    assert slot_state(obj) == before_slots
    assert data_state() == before_data               # both images gone too
    assert results.HOOK_KEY not in obj.keys()


def test_unsupported_set_up_falls_back_to_its_mean_colour_with_a_warning():
    """A Glossy BSDF mixed in (lit by Eevee without live specular): the display is
    the material's mean colour x the map, and the warning names material and node."""
    obj = user_scene()
    material = bpy.data.materials["Textured"]
    tree = material.node_tree
    glossy = tree.nodes.new("ShaderNodeBsdfGlossy")
    glossy.name = "Shine"
    mix = tree.nodes.new("ShaderNodeMixShader")
    out = tree.get_output_node('EEVEE')
    bsdf = next(n for n in tree.nodes if n.type == 'BSDF_PRINCIPLED')
    tree.links.new(bsdf.outputs[0], mix.inputs[1])
    tree.links.new(glossy.outputs[0], mix.inputs[2])
    tree.links.new(mix.outputs[0], out.inputs["Surface"])
    warnings = []
    shown = results.hook_up(obj, lighting_image(), warnings=warnings)
    assert shown.get(results.DISPLAY_KIND_KEY) == 'MEAN'
    assert len(warnings) == 1 and "'Textured'" in warnings[0] and "'Shine'" in warnings[0]
    warnings = []
    results.restore(obj)
    live = results.hook_up(obj, results.baked_image(obj), specular=True, warnings=warnings)
    assert live.get(results.DISPLAY_KIND_KEY) == 'COPY' and warnings == []


def test_bakes_in_both_modes_then_clear_leave_the_scene_as_it_was():
    """Real bakes: lighting with live specular, Live, Baked, a radiance bake (the
    display materials go), a lighting bake (the hook goes), Clear: every slot,
    material and image as before the first bake. The lighting map times the albedo
    is the radiance map (0.5 %: the same direct light, no texture)."""
    material = principled_material("Floor", base=(0.5, 0.4, 0.3))
    scene, floor = floor_scene(material, texel=0.1)
    before = snapshot()
    bake_scene(scene, 'LIGHTING', specular=True)
    light_px = np.array(results.baked_image(floor).pixels[:]).reshape(-1, 4)
    assert floor.material_slots[0].material.get(results.DISPLAY_SPECULAR_KEY) == 1
    assert floor.material_slots[0].material.name == "ShadowMaps ShadowMap floor Floor"
    assert bpy.ops.shadow_maps.live_lighting() == {'FINISHED'}
    assert floor.material_slots[0].material == material
    assert bpy.ops.shadow_maps.baked_lighting() == {'FINISHED'}
    assert floor.material_slots[0].material.get(results.DISPLAY_SOURCE_KEY) == material
    bake_scene(scene, 'RADIANCE')
    rad_px = np.array(results.baked_image(floor).pixels[:]).reshape(-1, 4)
    assert not [m for m in bpy.data.materials if m.get(results.DISPLAY_KIND_KEY)]
    assert results.image_mode(results.baked_image(floor)) == 'RADIANCE'
    on = rad_px[:, 3] > 0
    np.testing.assert_allclose(rad_px[on, :3], light_px[on, :3] * [0.5, 0.4, 0.3],
                               rtol=5e-3, atol=1e-6)
    bake_scene(scene, 'LIGHTING')
    assert not [m for m in bpy.data.materials
                if results.is_hook_material(m) and not m.get(results.DISPLAY_KIND_KEY)]
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    after = snapshot()
    assert after == before


# ---------------------------------------------------------------- command line

@pytest.mark.slow
def test_cli_maps_option_bakes_lighting_maps_and_refuses_bad_values(tmp_path):
    """``--maps lighting --live-specular`` bakes lighting maps shown with live
    specular; the lighting map x 0.8 (the cube has no material: Cycles' grey) is
    the radiance map of ``--maps radiance``; a bad ``--maps`` value or
    ``--live-specular`` with radiance maps is one error line naming the option,
    and nothing is written."""
    blend = build_cube(tmp_path / "scene" / "cube.blend")
    before = tree(blend.parent)
    one_error(run_cli("bake", blend, "--maps", "albedo", "--save"), "--maps")
    one_error(run_cli("bake", blend, "--maps", "radiance", "--live-specular", "--save"),
              "--live-specular")
    assert tree(blend.parent) == before
    ok(run_cli("bake", blend, "--texel-size", TEXEL, "--direct-only", "--maps", "radiance",
               "--out", tmp_path / "radiance"))
    ok(run_cli("bake", blend, "--texel-size", TEXEL, "--direct-only", "--maps", "lighting",
               "--live-specular", "--save"))
    pixels = {}
    for kind, path in (("radiance", tmp_path / "radiance" / "ShadowMap Cube.exr"),
                       ("lighting", blend.parent / "shadow_maps" / "Scene"
                        / "ShadowMap Cube.exr")):
        image = bpy.data.images.load(str(path))
        pixels[kind] = np.array(image.pixels[:]).reshape(-1, 4)
        bpy.data.images.remove(image)
    on = pixels["radiance"][:, 3] > 0
    assert on.sum() > 50
    np.testing.assert_allclose(pixels["radiance"][on, :3], 0.8 * pixels["lighting"][on, :3],
                               rtol=1e-5, atol=1e-7)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    cube = bpy.data.objects["Cube"]
    assert results.image_mode(results.baked_image(cube)) == 'LIGHTING'
    shown = cube.material_slots[0].material
    assert shown.get(results.DISPLAY_KIND_KEY) == 'MEAN' and shown[results.DISPLAY_SPECULAR_KEY]
    assert bpy.context.scene.shadow_maps.map_mode == 'LIGHTING'


@pytest.mark.slow
def test_a_lighting_preview_rolled_back_restores_a_radiance_or_lighting_bake():
    """Esc during the indirect pass (Keep Partial Bake off) of a lighting bake: the
    preview (display materials) is undone exactly over a radiance bake and over a
    lighting bake with live specular; the indirect light adds to the lighting map."""
    material = principled_material("Floor", base=(0.5, 0.4, 0.3))
    scene, floor = floor_scene(material, texel=0.1)
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(1.0, 0.0, 1.0),
                                     rotation=(0.0, 1.5707963, 0.0))
    bpy.context.active_object.name = "wall"
    scene.shadow_maps.indirect = True
    for mode, specular in (('RADIANCE', False), ('LIGHTING', True)):
        bake_scene(scene, mode, specular)
        baked = snapshot()
        pixels = image_bytes(results.baked_image(floor))
        scene.shadow_maps.map_mode = 'LIGHTING'
        scene.shadow_maps.live_specular = False
        session = new_session(bpy.context)
        run_until(session, 'INDIRECT', extra=1)
        pages = session.pages(final=False)
        direct = session.run.result().pages
        assert sum(float(p[..., :3].sum()) for p in pages) > 1.001 * sum(
            float(p[..., :3].sum()) for p in direct)
        session.preview()
        assert floor.material_slots[0].material.get(results.DISPLAY_KIND_KEY) == 'COPY'
        session.rollback()
        assert snapshot() == baked
        assert image_bytes(results.baked_image(floor)) == pixels
        bpy.ops.shadow_maps.live_lighting()


def test_panel_shows_maps_and_live_specular_active_only_for_lighting_maps():
    from shadow_maps.addon import panels
    scene = bpy.context.scene
    for mode, active in (('RADIANCE', False), ('LIGHTING', True)):
        scene.shadow_maps.map_mode = mode
        log = []
        fake = type("Panel", (), {})()
        fake.layout = RecordingLayout(log)
        panels.RENDER_PT_shadow_maps.draw(fake, bpy.context)
        panels.RENDER_PT_shadow_maps_maps.draw(fake, bpy.context)
        shown = dict(log)
        assert shown["map_mode"] is True and shown["live_specular"] is active
