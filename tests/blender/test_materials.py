"""Reading materials as Cycles' diffuse surfaces (addon/materials.py), on real Blender."""
import bpy
import numpy as np
import pytest

from shadow_maps.addon import images, map_images, materials, results

import material_table  # noqa: E402  (tests/blender helper)


def node_material(name="M"):
    material = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    return material


def output_of(material):
    return material.node_tree.get_output_node('CYCLES')


def use_shader(material, node):
    tree = material.node_tree
    tree.links.new(node.outputs[0], output_of(material).inputs["Surface"])


def srgb_png(tmp_path, byte_rgb, size=(4, 2)):
    """An 8-bit sRGB PNG of one colour, saved and loaded again as Blender would."""
    w, h = size
    image = bpy.data.images.new("write", w, h, alpha=True)
    px = np.ones((h, w, 4), np.float32)
    px[..., :3] = np.asarray(byte_rgb, np.float32) / 255.0
    image.pixels.foreach_set(px.ravel())
    path = str(tmp_path / "colour.png")
    image.filepath_raw = path
    image.file_format = 'PNG'
    image.save()
    bpy.data.images.remove(image)
    return bpy.data.images.load(path)


def test_principled_constant_and_emission():
    material = node_material()
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.5, 0.25, 0.125, 1.0)
    surface = materials.surface_of(material)
    np.testing.assert_allclose(surface["albedo"], [0.5, 0.25, 0.125], rtol=1e-6)
    np.testing.assert_array_equal(surface["emission"], 0.0)
    assert surface["albedo_image"] is None and surface["warning"] == ''

    bsdf.inputs["Emission Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    bsdf.inputs["Emission Strength"].default_value = 4.0
    bsdf.inputs["Metallic"].default_value = 0.75       # only a quarter is diffuse
    surface = materials.surface_of(material)
    np.testing.assert_allclose(surface["emission"], [4.0, 2.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(surface["albedo"], [0.125, 0.0625, 0.03125], rtol=1e-6)


def test_diffuse_emission_mix_and_add():
    material = node_material()
    tree = material.node_tree
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1.0)
    use_shader(material, diffuse)
    np.testing.assert_allclose(materials.surface_of(material)["albedo"], [0.2, 0.4, 0.6],
                               rtol=1e-6)

    emission = tree.nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (1.0, 0.5, 0.0, 1.0)
    emission.inputs["Strength"].default_value = 10.0
    use_shader(material, emission)
    surface = materials.surface_of(material)
    np.testing.assert_array_equal(surface["albedo"], 0.0)      # pure emitter reflects nothing
    np.testing.assert_allclose(surface["emission"], [10.0, 5.0, 0.0], rtol=1e-6)

    mix = tree.nodes.new("ShaderNodeMixShader")
    mix.inputs[0].default_value = 0.25
    tree.links.new(diffuse.outputs[0], mix.inputs[1])
    tree.links.new(emission.outputs[0], mix.inputs[2])
    use_shader(material, mix)
    surface = materials.surface_of(material)
    np.testing.assert_allclose(surface["albedo"], [0.15, 0.3, 0.45], rtol=1e-6)
    np.testing.assert_allclose(surface["emission"], [2.5, 1.25, 0.0], rtol=1e-6)

    add = tree.nodes.new("ShaderNodeAddShader")
    tree.links.new(diffuse.outputs[0], add.inputs[0])
    tree.links.new(emission.outputs[0], add.inputs[1])
    use_shader(material, add)
    surface = materials.surface_of(material)
    np.testing.assert_allclose(surface["albedo"], [0.2, 0.4, 0.6], rtol=1e-6)
    np.testing.assert_allclose(surface["emission"], [10.0, 5.0, 0.0], rtol=1e-6)
    assert surface["warning"] == ''


def test_no_material_no_nodes_and_unsupported_nodes():
    surface = materials.surface_of(None)
    np.testing.assert_allclose(surface["albedo"], 0.8)
    np.testing.assert_array_equal(surface["emission"], 0.0)

    plain = bpy.data.materials.new("Plain")
    plain.diffuse_color = (0.3, 0.6, 0.9, 1.0)
    if bpy.app.version < (5, 0, 0):     # a material without a node tree
        np.testing.assert_allclose(materials.surface_of(plain)["albedo"], [0.3, 0.6, 0.9],
                                   rtol=1e-6)

    material = node_material("Noisy")
    noise = material.node_tree.nodes.new("ShaderNodeTexNoise")
    noise.name = "My Noise"
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.1, 0.2, 0.3, 1.0)
    material.node_tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    surface = materials.surface_of(material)
    np.testing.assert_allclose(surface["albedo"], [0.1, 0.2, 0.3], rtol=1e-6)
    assert "'Noisy'" in surface["warning"] and "'My Noise'" in surface["warning"]

    glossy = material.node_tree.nodes.new("ShaderNodeBsdfGlossy")
    glossy.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    use_shader(material, glossy)
    surface = materials.surface_of(material)
    np.testing.assert_allclose(surface["albedo"], 0.5, rtol=1e-6)
    assert "Glossy" in surface["warning"]


def test_srgb_png_reads_back_linear(tmp_path):
    byte_rgb = (188, 128, 20)
    image = srgb_png(tmp_path, byte_rgb)
    assert image.colorspace_settings.name == 'sRGB' and not image.is_float
    pixels = images.image_pixels(image)
    assert pixels.shape == (2, 4, 3) and pixels.dtype == np.float32
    c = np.asarray(byte_rgb) / 255.0
    expected = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(pixels, np.broadcast_to(expected, (2, 4, 3)), atol=1e-5)
    assert abs(pixels[0, 0, 0] - 0.5029) < 1e-3         # sRGB 188 is linear ~0.503

    image.colorspace_settings.name = 'Non-Color'        # data: returned as stored
    np.testing.assert_allclose(images.image_pixels(image)[0, 0], c, atol=1e-6)

    linear = bpy.data.images.new("float", 3, 2, float_buffer=True)
    values = np.full((2, 3, 4), 0.25, np.float32)
    linear.pixels.foreach_set(values.ravel())
    np.testing.assert_array_equal(images.image_pixels(linear), 0.25)


def test_principled_with_image_texture_and_uv_map(tmp_path):
    image = srgb_png(tmp_path, (255, 128, 0))
    material = node_material("Textured")
    tree = material.node_tree
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    bsdf = tree.nodes["Principled BSDF"]
    reroute = tree.nodes.new("NodeReroute")
    tree.links.new(texture.outputs["Color"], reroute.inputs[0])
    tree.links.new(reroute.outputs[0], bsdf.inputs["Base Color"])
    surface = materials.surface_of(material)
    assert surface["albedo_image"] == image and surface["uv_map"] == ''
    assert surface["albedo_factor"] == 1.0 and surface["warning"] == ''
    np.testing.assert_allclose(surface["albedo"], images.image_mean(image), rtol=1e-6)

    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = "Second"
    tree.links.new(uv.outputs["UV"], texture.inputs["Vector"])
    assert materials.surface_of(material)["uv_map"] == "Second"

    mapping = tree.nodes.new("ShaderNodeMapping")
    tree.links.new(mapping.outputs[0], texture.inputs["Vector"])
    surface = materials.surface_of(material)
    assert surface["albedo_image"] is None and "Vector" in surface["warning"]

    # textured diffuse mixed with an emitter keeps the texture, scaled
    tree.links.remove(texture.inputs["Vector"].links[0])
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    tree.links.new(texture.outputs["Color"], diffuse.inputs["Color"])
    emission = tree.nodes.new("ShaderNodeEmission")
    mix = tree.nodes.new("ShaderNodeMixShader")
    mix.inputs[0].default_value = 0.4
    tree.links.new(diffuse.outputs[0], mix.inputs[1])
    tree.links.new(emission.outputs[0], mix.inputs[2])
    use_shader(material, mix)
    surface = materials.surface_of(material)
    assert surface["albedo_image"] == image
    assert surface["albedo_factor"] == pytest.approx(0.6)


def test_material_table_reads_users_materials_while_baked():
    bpy.ops.mesh.primitive_plane_add()
    a = bpy.context.active_object
    bpy.ops.mesh.primitive_plane_add(location=(3, 0, 0))
    b = bpy.context.active_object
    red, blue = node_material("Red"), node_material("Blue")
    a.data.materials.append(red)
    a.data.materials.append(blue)
    b.data.materials.append(blue)
    image = map_images.new_atlas_image("bake", [(2, 2)], [np.ones((2, 2, 4), np.float32)])
    results.hook_up(a, image)
    table, slots = material_table.material_table([a, b])
    assert table == [red, blue]
    assert [s.tolist() for s in slots] == [[0, 1], [1]]
    bpy.ops.mesh.primitive_plane_add(location=(6, 0, 0))
    table, slots = material_table.material_table([bpy.context.active_object])
    assert table == [None] and slots[0].tolist() == [0]
    index = material_table.polygon_materials(a.data, material_table.material_table([a])[1][0])
    assert index.tolist() == [0]


def cycles_diffuse_ratio(colour, sun):
    """Cycles DIFFUSE bake (direct + colour) of the plane / (colour × E / π)."""
    image = bpy.data.images["bake"]
    bpy.ops.object.bake(type='DIFFUSE', pass_filter={'DIRECT', 'COLOR'}, margin=0)
    px = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(px)
    rgb = px.reshape(-1, 4)[:, :3]
    return rgb.mean(axis=0) / (np.asarray(colour) * sun / np.pi), rgb.std(axis=0)


def test_cycles_diffuse_bake_of_principled_is_base_colour_times_irradiance():
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 16
    scene.cycles.device = 'CPU'
    bpy.ops.mesh.primitive_plane_add(size=2)
    plane = bpy.context.active_object
    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy, sun.angle = 3.0, 0.0                   # straight down, E = 3 W/m²
    scene.collection.objects.link(bpy.data.objects.new("Sun", sun))
    material = node_material("P")
    plane.data.materials.append(material)
    colour = (0.5, 0.3, 0.2)
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    target = material.node_tree.nodes.new("ShaderNodeTexImage")
    target.image = bpy.data.images.new("bake", 8, 8, float_buffer=True)
    material.node_tree.nodes.active = target
    np.testing.assert_allclose(materials.surface_of(material)["albedo"], colour, rtol=1e-6)

    ratio, spread = cycles_diffuse_ratio(colour, 3.0)       # default specular 0.5
    assert np.all(spread < 1e-4)                                  # sun: noise-free
    assert np.all((ratio > 0.95) & (ratio < 0.975)), ratio        # measured 0.963
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    bsdf.inputs["Roughness"].default_value = 1.0
    ratio, _ = cycles_diffuse_ratio(colour, 3.0)
    np.testing.assert_allclose(ratio, 1.0, atol=1e-3)             # Lambertian: exact
