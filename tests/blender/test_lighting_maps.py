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

SIZE = 128
#: Eevee's film filter (px) in these comparisons: at 1.0 (Blackman-Harris) it spreads
#: a pixel over its neighbours more than Cycles' 1 px box, which alone gives 5.9 % on
#: the checker's 4-pixel squares; at 0.5 it is 0.2 %.
EEVEE_FILTER = 0.5


def checker_image(n=1024, square=32, dark=(0.08, 0.1, 0.12), light=(0.85, 0.7, 0.5)):
    """A float n x n checker of ``square``-pixel squares (linear colours)."""
    y, x = np.mgrid[0:n, 0:n]
    odd = ((x // square) + (y // square)) % 2 == 1
    px = np.ones((n, n, 4), np.float32)
    px[..., :3] = np.where(odd[..., None], np.float32(light), np.float32(dark))
    image = bpy.data.images.new("Checker", n, n, float_buffer=True, alpha=False)
    image.pixels.foreach_set(px.ravel())
    image.update()
    return image


def principled_material(name, base=(0.8, 0.8, 0.8), image=None, specular=0.5,
                        roughness=0.5, interpolation='Closest'):
    material = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == 'BSDF_PRINCIPLED')
    bsdf.inputs["Base Color"].default_value = (*base, 1.0)
    bsdf.inputs["Specular IOR Level"].default_value = specular
    bsdf.inputs["Roughness"].default_value = roughness
    if image is not None:
        uv = tree.nodes.new("ShaderNodeUVMap")
        uv.uv_map = "UVMap"
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.image = image
        tex.interpolation = interpolation
        tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
        tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    return material


def lit_plane(material, name, light, texel):
    """A 2 m plane (z = 0) named ``name`` with ``material``, lit by ``light`` (a light
    object, linked here), seen from straight above by an orthographic camera that
    frames it exactly; no world (black), direct light only (a lone plane: no light
    comes back to it)."""
    scene = bpy.context.scene
    scene.world = None
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    plane = bpy.context.active_object
    plane.name = name
    plane.data.materials.append(material)
    scene.collection.objects.link(light)
    cam_data = bpy.data.cameras.new("camera")
    cam_data.type = 'ORTHO'
    cam_data.ortho_scale = 2.0
    camera = bpy.data.objects.new("camera", cam_data)
    camera.location = (0.0, 0.0, 3.0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    settings = scene.shadow_maps
    settings.objects = 'ALL'
    settings.texel_size = texel
    settings.indirect = False
    return scene, plane


def floor_scene(material, texel=0.05):
    """A 2 m floor under a 0.6 m square area light (:func:`lit_plane`)."""
    light_data = bpy.data.lights.new("light", 'AREA')
    light_data.size = 0.6
    light_data.energy = 150.0
    light = bpy.data.objects.new("light", light_data)
    light.location = (0.3, -0.2, 1.2)
    light.visible_camera = False
    return lit_plane(material, "floor", light, texel)


def bake(scene, mode, specular=False):
    scene.shadow_maps.map_mode = mode
    scene.shadow_maps.live_specular = specular
    for o in scene.objects:
        o.select_set(o.type == 'MESH')
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}


def floor_figures(scene, reference, eevee_samples=16):
    """(relative RMSE, mean per channel) of Eevee's render against ``reference``."""
    ours, _ = render_linear(scene, eevee_engine(), SIZE, samples=eevee_samples,
                            filter_size=EEVEE_FILTER)
    mask = np.ones((SIZE, SIZE), bool)
    mask[:1], mask[-1:], mask[:, :1], mask[:, -1:] = False, False, False, False
    rmse, mean, _ = relative_rmse(ours, reference, mask)
    return rmse, mean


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
    bake(scene, 'LIGHTING')
    lighting = floor_figures(scene, cycles)
    assert results.image_mode(results.baked_image(floor)) == 'LIGHTING'
    shown = floor.material_slots[0].material
    assert results.is_hook_material(shown) and shown != material
    assert any(n.type == 'TEX_IMAGE' and n.image == image for n in shown.node_tree.nodes)
    bpy.ops.shadow_maps.live_lighting()
    bake(scene, 'RADIANCE')
    radiance = floor_figures(scene, cycles)
    bpy.ops.shadow_maps.live_lighting()
    default = scene.shadow_maps.bl_rna.properties["map_mode"].default
    bake(scene, default)                          # the default: Automatic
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
    bake(scene, 'LIGHTING', specular=True)
    live = floor_figures(scene, cycles)
    bpy.ops.shadow_maps.live_lighting()
    bake(scene, 'RADIANCE')
    radiance = floor_figures(scene, cycles)
    print(f"\nspecular floor vs Cycles, mean: live specular {np.round(100 * live[1], 2)} % "
          f"(RMSE {100 * live[0]:.2f} %), radiance {np.round(100 * radiance[1], 2)} %")
    assert np.all(np.abs(live[1]) < 0.02)
    assert np.mean(radiance[1]) < -0.02          # the specular lobe is missing


# ---------------------------------------------------------------- hook-up: exact restore

def node_state(material):
    """A material's nodes, their inputs' values and its links, as plain data."""
    if material.node_tree is None:
        return None
    nodes = []
    for n in material.node_tree.nodes:
        values = []
        for i in n.inputs:
            v = getattr(i, "default_value", None)
            values.append((i.identifier, tuple(v) if hasattr(v, "__len__") else v))
        nodes.append((n.bl_idname, n.name, tuple(values),
                      getattr(getattr(n, "image", None), "name", None)))
    links = sorted((l.from_node.name, l.from_socket.identifier, l.to_node.name,
                    l.to_socket.identifier) for l in material.node_tree.links)
    return sorted(nodes), links


def slot_state(obj):
    out = []
    for s in obj.material_slots:
        link = s.link
        s.link = 'OBJECT'
        own = s.material
        s.link = link
        out.append((s.link, s.material and s.material.name, own and own.name))
    return out


def user_scene():
    """A plane with three slots: a DATA slot hiding an object-level material, an
    object-level one, an empty object-level one; node materials with a texture,
    metallic, emission and a material without nodes."""
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    obj.name = "P"
    scene_io.write_uv_map(obj.data, np.zeros((4, 2)))
    image = checker_image(16, 4)
    textured = principled_material("Textured", image=image)
    metal = principled_material("Metal", base=(0.9, 0.6, 0.2))
    bsdf = next(n for n in metal.node_tree.nodes if n.type == 'BSDF_PRINCIPLED')
    bsdf.inputs["Metallic"].default_value = 0.7
    bsdf.inputs["Emission Strength"].default_value = 2.0
    bsdf.inputs["Emission Color"].default_value = (0.1, 0.2, 0.3, 1.0)
    plain = bpy.data.materials.new("Plain")
    hidden = principled_material("Hidden")
    for m in (textured, plain, bpy.data.materials.new("MeshC")):
        obj.data.materials.append(m)
    obj.material_slots[0].link = 'OBJECT'
    obj.material_slots[0].material = hidden
    obj.material_slots[0].link = 'DATA'
    obj.material_slots[1].link = 'OBJECT'
    obj.material_slots[1].material = metal
    obj.material_slots[2].link = 'OBJECT'
    return obj


def lighting_image(name="Bake P"):
    px = np.ones((2, 2, 4), np.float32)
    image = map_images.new_atlas_image(name, [(2, 2)], [px])
    image[results.IMAGE_MODE_KEY] = 'LIGHTING'
    return image


def data_state():
    return {"materials": {m.name: node_state(m) for m in bpy.data.materials},
            "images": sorted(bpy.data.images.keys())}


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
    from test_bake_operator import snapshot
    material = principled_material("Floor", base=(0.5, 0.4, 0.3))
    scene, floor = floor_scene(material, texel=0.1)
    before = snapshot()
    bake(scene, 'LIGHTING', specular=True)
    light_px = np.array(results.baked_image(floor).pixels[:]).reshape(-1, 4)
    assert floor.material_slots[0].material.get(results.DISPLAY_SPECULAR_KEY) == 1
    assert floor.material_slots[0].material.name == "ShadowMaps ShadowMap floor Floor"
    assert bpy.ops.shadow_maps.live_lighting() == {'FINISHED'}
    assert floor.material_slots[0].material == material
    assert bpy.ops.shadow_maps.baked_lighting() == {'FINISHED'}
    assert floor.material_slots[0].material.get(results.DISPLAY_SOURCE_KEY) == material
    bake(scene, 'RADIANCE')
    rad_px = np.array(results.baked_image(floor).pixels[:]).reshape(-1, 4)
    assert not [m for m in bpy.data.materials if m.get(results.DISPLAY_KIND_KEY)]
    assert results.image_mode(results.baked_image(floor)) == 'RADIANCE'
    on = rad_px[:, 3] > 0
    np.testing.assert_allclose(rad_px[on, :3], light_px[on, :3] * [0.5, 0.4, 0.3],
                               rtol=5e-3, atol=1e-6)
    bake(scene, 'LIGHTING')
    assert not [m for m in bpy.data.materials
                if results.is_hook_material(m) and not m.get(results.DISPLAY_KIND_KEY)]
    assert bpy.ops.shadow_maps.clear() == {'FINISHED'}
    after = snapshot()
    assert after == before


# ---------------------------------------------------------------- command line

def test_cli_maps_option_bakes_lighting_maps_and_refuses_bad_values(tmp_path):
    """``--maps lighting --live-specular`` bakes lighting maps shown with live
    specular; the lighting map x 0.8 (the cube has no material: Cycles' grey) is
    the radiance map of ``--maps radiance``; a bad ``--maps`` value or
    ``--live-specular`` with radiance maps is one error line naming the option,
    and nothing is written."""
    from test_cli import TEXEL, build_cube, ok, one_error, run_cli, tree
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


def test_a_lighting_preview_rolled_back_restores_a_radiance_or_lighting_bake():
    """Esc during the indirect pass (Keep Partial Bake off) of a lighting bake: the
    preview (display materials) is undone exactly over a radiance bake and over a
    lighting bake with live specular; the indirect light adds to the lighting map."""
    from test_bake_operator import image_bytes, snapshot
    from test_indirect_bake import _run_until, _session
    material = principled_material("Floor", base=(0.5, 0.4, 0.3))
    scene, floor = floor_scene(material, texel=0.1)
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(1.0, 0.0, 1.0),
                                     rotation=(0.0, 1.5707963, 0.0))
    bpy.context.active_object.name = "wall"
    scene.shadow_maps.indirect = True
    for mode, specular in (('RADIANCE', False), ('LIGHTING', True)):
        bake(scene, mode, specular)
        baked = snapshot()
        pixels = image_bytes(results.baked_image(floor))
        scene.shadow_maps.map_mode = 'LIGHTING'
        scene.shadow_maps.live_specular = False
        session = _session(bpy.context)
        _run_until(session, 'INDIRECT', extra=1)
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


class _Layout:
    """Records what a panel draws (every call returns a sub-layout)."""

    def __init__(self, log, parent=None):
        self.log, self.parent = log, parent
        self.active = True

    def __getattr__(self, name):
        def call(*args, **kwargs):
            if name == "prop":
                self.log.append((args[1], self.active and (self.parent is None
                                                           or self.parent.active)))
            return _Layout(self.log, self)
        return call


def test_panel_shows_maps_and_live_specular_active_only_for_lighting_maps():
    from shadow_maps.addon import panels
    scene = bpy.context.scene
    for mode, active in (('RADIANCE', False), ('LIGHTING', True)):
        scene.shadow_maps.map_mode = mode
        log = []
        fake = type("Panel", (), {})()
        fake.layout = _Layout(log)
        panels.RENDER_PT_shadow_maps.draw(fake, bpy.context)
        panels.RENDER_PT_shadow_maps_maps.draw(fake, bpy.context)
        shown = dict(log)
        assert shown["map_mode"] is True and shown["live_specular"] is active
