"""Lighting maps (issue 19): irradiance maps shown with the material's own colour.

A lighting map stores irradiance / pi; the display material (a copy of the user's,
``addon/display.py``) multiplies it with the material's own base colour at full
resolution, optionally with the specular lobes live in Eevee. Radiance maps stay the
default. Renders are small (128 px) to keep each test well under a minute.
"""
import bpy
import numpy as np
import pytest

from shadow_maps.addon import results, scene_io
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


def floor_scene(material, texel=0.05):
    """A 2 m floor under a 0.6 m square area light, seen from straight above by an
    orthographic camera that frames the floor exactly; no world (black)."""
    scene = bpy.context.scene
    scene.world = None
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    floor = bpy.context.active_object
    floor.name = "floor"
    floor.data.materials.append(material)
    light_data = bpy.data.lights.new("light", 'AREA')
    light_data.size = 0.6
    light_data.energy = 150.0
    light = bpy.data.objects.new("light", light_data)
    light.location = (0.3, -0.2, 1.2)
    light.visible_camera = False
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
    settings.indirect = False            # a lone floor: no light comes back to it
    return scene, floor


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
    3 % relative RMSE of Cycles (256 spp) over the floor, the issue's bound; what
    remains is the two renderers' texture and pixel filtering at the squares' edges
    and Cycles' noise. Radiance maps show each 5 cm texel's mean colour: several
    times that (the figure is printed and must stay above 10 %)."""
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
    print(f"\nchecker floor vs Cycles: lighting maps RMSE {100 * lighting[0]:.2f} % "
          f"(mean {np.round(100 * lighting[1], 2)} %), radiance maps RMSE "
          f"{100 * radiance[0]:.2f} % (mean {np.round(100 * radiance[1], 2)} %)")
    assert lighting[0] < 0.03
    assert np.all(np.abs(lighting[1]) < 0.02)
    assert radiance[0] > 0.10


def test_live_specular_brings_the_mean_within_two_percent_of_cycles():
    """A default Principled (Specular IOR Level 0.5, Roughness 0.5) floor: with
    lighting maps and live specular, Eevee's mean over the floor is within 2 % of
    Cycles' (the issue's bound); radiance maps miss the specular lobe (printed)."""
    material = principled_material("Glossy", base=(0.6, 0.45, 0.3))
    scene, floor = floor_scene(material)
    cycles, _ = render_linear(scene, 'CYCLES', SIZE, samples=256, max_bounces=0)
    bake(scene, 'LIGHTING', specular=True)
    live = floor_figures(scene, cycles)
    bpy.ops.shadow_maps.live_lighting()
    bake(scene, 'RADIANCE')
    radiance = floor_figures(scene, cycles)
    print(f"\nspecular floor vs Cycles, mean: live specular {np.round(100 * live[1], 2)} % "
          f"(RMSE {100 * live[0]:.2f} %), radiance {np.round(100 * radiance[1], 2)} %")
    assert np.all(np.abs(live[1]) < 0.02)
    assert np.mean(radiance[1]) < -0.02          # the specular lobe is missing
