"""glTF export of baked scenes (issue 34, part 1): the baked Cornell box (unlit form)
and a textured, normal-mapped floor (lightmap form) as .glb through Blender's own
exporter; the Khronos validator's verdict; Blender's importer reading them back.
"""
import json
import math
import struct
import urllib.parse

import bpy
import numpy as np
import pytest

import web_tools
from shadow_maps.addon import cli, gltf_export, results
from shadow_maps.core import map_encoding


def glb_json(path):
    data = open(path, "rb").read()
    assert data[:4] == b"glTF"
    (length,) = struct.unpack("<I", data[12:16])
    return json.loads(data[20:20 + length])


def bake_selected_all(scene, mode):
    scene.shadow_maps.map_mode = mode
    for o in scene.objects:
        o.select_set(o.type == 'MESH')
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}


def cornell_scene():
    import build_samples
    scene = build_samples.build_cornell_box()
    s = scene.shadow_maps
    s.objects, s.texel_size, s.atlas_scope, s.indirect = 'ALL', 0.06, 'SCENE', False
    bake_selected_all(scene, 'RADIANCE')
    return scene


def textured_scene():
    """A 2 m floor: a 64² checker of 8-pixel squares on its UVs, a normal map of
    gentle bumps, under a square area light; lighting maps at 10 cm texels."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.world = None
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    floor = bpy.context.active_object
    floor.name = "floor"
    n = 64
    y, x = np.mgrid[0:n, 0:n]
    px = np.ones((n, n, 4), np.float32)
    odd = ((x // 8 + y // 8) % 2 == 1)[..., None]
    px[..., :3] = np.where(odd, np.float32((0.8, 0.6, 0.4)), np.float32((0.2, 0.25, 0.3)))
    checker = bpy.data.images.new("Checker", n, n, alpha=False)
    checker.pixels.foreach_set(px.ravel())
    checker.pack()
    bumps = np.ones((n, n, 4), np.float32)
    tilt = 0.2 * np.sin(2 * math.pi * x / 16.0)
    bumps[..., 0], bumps[..., 1], bumps[..., 2] = 0.5 + 0.5 * tilt, 0.5, 0.5 + 0.5 * np.sqrt(
        1 - tilt ** 2)
    normal = bpy.data.images.new("Bumps", n, n, alpha=False)
    normal.colorspace_settings.name = 'Non-Color'
    normal.pixels.foreach_set(bumps.ravel())
    normal.pack()
    material = bpy.data.materials.new("Tiles")
    material.use_nodes = True
    tree = material.node_tree
    bsdf = next(nd for nd in tree.nodes if nd.type == 'BSDF_PRINCIPLED')
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = checker
    tex.interpolation = 'Closest'
    tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    ntex = tree.nodes.new("ShaderNodeTexImage")
    ntex.image = normal
    nmap = tree.nodes.new("ShaderNodeNormalMap")
    tree.links.new(ntex.outputs["Color"], nmap.inputs["Color"])
    tree.links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])
    floor.data.materials.append(material)
    light = bpy.data.lights.new("light", 'AREA')
    light.size, light.energy = 0.6, 15.0      # lighting map below 1: no 8-bit clipping
    lamp = bpy.data.objects.new("light", light)
    lamp.location = (0.3, -0.2, 1.2)
    scene.collection.objects.link(lamp)
    cam = bpy.data.cameras.new("camera")
    cam.type, cam.ortho_scale = 'ORTHO', 2.0
    camera = bpy.data.objects.new("camera", cam)
    camera.location = (0.0, 0.0, 3.0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.resolution_x = scene.render.resolution_y = 128   # the camera's aspect
    s = scene.shadow_maps
    s.objects, s.texel_size, s.atlas_scope, s.indirect = 'ALL', 0.1, 'SCENE', False
    bake_selected_all(scene, 'LIGHTING')
    return scene


def snapshot():
    """What an export must leave as it was: data-blocks, UV maps, slots."""
    return dict(
        meshes=sorted(m.name for m in bpy.data.meshes),
        materials=sorted(m.name for m in bpy.data.materials),
        images=sorted(i.name for i in bpy.data.images),
        uvs={o.name: [l.name for l in o.data.uv_layers] for o in bpy.data.objects
             if o.type == 'MESH'},
        slots={o.name: [(s.link, s.material.name if s.material else None)
                        for s in o.material_slots] for o in bpy.data.objects},
        addons=sorted(bpy.context.preferences.addons.keys()))


def position_uv_pairs(obj, uv_name, to_world=True):
    """{(x, y, z, u, v) rounded to 1e-4} of an object's corners."""
    mesh = obj.data
    n = len(mesh.loops)
    verts = np.empty(len(mesh.vertices) * 3, np.float64)
    mesh.vertices.foreach_get("co", verts)
    verts = verts.reshape(-1, 3)
    if to_world:
        m = np.array(obj.matrix_world, np.float64)
        verts = verts @ m[:3, :3].T + m[:3, 3]
    corner = np.empty(n, np.int64)
    mesh.loops.foreach_get("vertex_index", corner)
    uv = np.empty(2 * n, np.float64)
    mesh.uv_layers[uv_name].data.foreach_get("uv", uv)
    rows = np.hstack([verts[corner], uv.reshape(-1, 2)])
    return {tuple(r) for r in np.round(rows, 4)}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Both scenes baked and exported; with what the tests compare them to."""
    out = tmp_path_factory.mktemp("gltf")
    files = {}
    scene = cornell_scene()
    before = snapshot()
    image = results.baked_image(bpy.data.objects["floor"])
    codes = map_encoding.encode(gltf_export.map_pixels(image)[..., :3])
    pairs = {o.name: position_uv_pairs(o, "ShadowMap") for o in scene.objects
             if o.type == 'MESH'}
    report = gltf_export.export_gltf(bpy.context, str(out / "cornell_box.glb"))
    files["cornell"] = dict(path=out / "cornell_box.glb", before=before, after=snapshot(),
                            codes=codes, pairs=pairs, report=report)
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "cornell_box.blend"))
    files["cornell_blend"] = out / "cornell_box.blend"
    textured_scene()
    before = snapshot()
    report = gltf_export.export_gltf(bpy.context, str(out / "tiles.glb"), form='LIGHTMAP',
                                     hdr=True)
    files["tiles"] = dict(path=out / "tiles.glb", before=before, after=snapshot(),
                          report=report)
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "tiles.blend"))
    files["tiles_blend"] = out / "tiles.blend"
    return files


def test_cornell_box_unlit_glb_has_maps_on_texcoord_1_in_one_atlas(exported):
    data = glb_json(exported["cornell"]["path"])
    assert len(data["images"]) == 1           # Atlas: Whole Scene, one page
    assert {m["name"] for m in data["meshes"]} >= {"floor", "tall_block", "light"}
    for mesh in data["meshes"]:
        for prim in mesh["primitives"]:
            assert {"TEXCOORD_0", "TEXCOORD_1"} <= set(prim["attributes"])
    for material in data["materials"]:
        assert "KHR_materials_unlit" in material["extensions"]
        assert material["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] == 1
        assert material["extras"]["shadow_maps"]["quantity"] == "radiance"
    for sampler in data["samplers"]:
        assert sampler["minFilter"] == sampler["magFilter"] == 9729   # no mipmaps
    assert not data.get("extensionsRequired")


def test_export_leaves_the_scene_as_it_was(exported):
    for key in ("cornell", "tiles"):
        assert exported[key]["after"] == exported[key]["before"]


def test_textured_floor_lightmap_glb_keeps_its_textures_and_adds_moz_lightmap(exported):
    data = glb_json(exported["tiles"]["path"])
    (material,) = data["materials"]
    assert material["name"] == "Tiles"
    pbr = material["pbrMetallicRoughness"]
    assert pbr["baseColorTexture"].get("texCoord", 0) == 0         # the user's UVs
    assert material["normalTexture"].get("texCoord", 0) == 0
    light = material["extensions"]["MOZ_lightmap"]
    assert light["texCoord"] == 1
    assert light["intensity"] == pytest.approx(math.pi)
    sources = {data["textures"][t["index"]]["source"] for t in
               (pbr["baseColorTexture"], material["normalTexture"], light)}
    assert len(sources) == 3 == len(data["images"])
    assert material["extras"]["shadow_maps"]["quantity"] == "irradiance / pi"
    hdr = exported["tiles"]["report"]["hdr"]
    assert len(hdr) == 1 and open(hdr[0], "rb").read(4) == b"\x76\x2f\x31\x01"   # EXR
    assert material["extras"]["shadow_maps"]["hdr"] == hdr[0].split("/")[-1]


@pytest.mark.parametrize("key", ["cornell", "tiles"])
def test_khronos_validator_reports_no_errors(exported, key):
    report = web_tools.validate(exported[key]["path"])
    assert report["issues"]["numErrors"] == 0, web_tools.errors(report)
    codes = {m["code"] for m in report["issues"]["messages"]}
    # what it does say: TEXCOORD_0 unused by the unlit materials, non-power-of-two
    # atlas pages, MOZ_lightmap unknown to it (all infos or warnings, not errors)
    print(f"\n{key}: {report['issues']['numWarnings']} warnings, "
          f"{report['issues']['numInfos']} infos: {sorted(codes)}")


def test_blender_importer_reads_back_both_uv_sets_and_every_image(exported):
    for key in ("cornell", "tiles"):
        data = glb_json(exported[key]["path"])
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        with gltf_export.hooks_enabled():       # the import hook: MOZ_lightmap's image
            assert bpy.ops.import_scene.gltf(
                filepath=str(exported[key]["path"])) == {'FINISHED'}
        meshes = [o for o in bpy.data.objects if o.type == 'MESH']
        assert len(meshes) == len(data["meshes"])
        for obj in meshes:
            assert [l.name for l in obj.data.uv_layers] == ["UVMap", "UVMap.001"]
        assert len(bpy.data.images) == len(data["images"])
        if key == "cornell":
            # the map's pixels: the encoding of the baked map, to the 8-bit step
            (image,) = bpy.data.images
            got = gltf_export.map_pixels(image)[..., :3]
            want = exported["cornell"]["codes"]
            assert got.shape == want.shape
            assert np.abs(got - want).max() <= 0.5 / 255 + 1e-6
            # the second UV set is the ShadowMap UVs, corner by corner
            for obj in meshes:
                got_pairs = position_uv_pairs(obj, "UVMap.001")
                assert got_pairs <= exported["cornell"]["pairs"][obj.name], obj.name
        else:
            (material,) = [m for m in bpy.data.materials if m.name == "Tiles"]
            labels = {n.label for n in material.node_tree.nodes if n.type == 'TEX_IMAGE'}
            assert "MOZ_lightmap" in labels
            assert material["MOZ_lightmap_intensity"] == pytest.approx(math.pi)


def test_cli_export_gltf_writes_the_glb_and_refuses_what_it_cannot(exported, tmp_path,
                                                                   capsys):
    out = tmp_path / "box.glb"
    assert cli.main(["export-gltf", str(exported["cornell_blend"]), str(out)]) == 0
    assert glb_json(out)["materials"]
    assert cli.main(["export-gltf", str(exported["cornell_blend"]), str(out),
                     "--form", "lightmap"]) == 1
    assert "needs lighting maps" in capsys.readouterr().err
    assert cli.main(["export-gltf", str(exported["cornell_blend"]),
                     str(tmp_path / "box.obj")]) == 1
    assert "expected a .glb or .gltf" in capsys.readouterr().err
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.mesh.primitive_cube_add()
    unbaked = tmp_path / "unbaked.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(unbaked))
    assert cli.main(["export-gltf", str(unbaked), str(out)]) == 1
    assert "no baked object" in capsys.readouterr().err


def test_file_export_operator_writes_the_exposure_and_polls_for_a_bake(exported, tmp_path):
    bpy.ops.wm.open_mainfile(filepath=str(exported["cornell_blend"]))
    out = tmp_path / "box.gltf"           # JSON with the .bin and the PNG beside it
    assert bpy.ops.export_scene.shadow_maps_gltf(filepath=str(out), exposure=-1.0) == {
        'FINISHED'}
    data = json.loads(out.read_text())
    extras = data["materials"][0]["extras"]["shadow_maps"]
    assert extras["exposure"] == -1.0 and extras["scale"] == 2.0
    (image,) = data["images"]
    assert (tmp_path / urllib.parse.unquote(image["uri"])).is_file()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.mesh.primitive_cube_add()
    assert not bpy.ops.export_scene.shadow_maps_gltf.poll()


THREE_SIZE = 128


def three_vs_eevee(glb, blend, tmp_path, lightmap=False, emitters=None):
    """(RMSE, mean, pixels, three.js report): three.js's render of ``glb`` against
    Eevee's of the baked ``blend``, both as displayed (clipped at 1), over pixels that
    show one flat, lit surface other than the ``emitters`` (``render_compare``'s
    perspective rays); ``emitters`` None: an orthographic view filled by one
    plane, every pixel but the border row."""
    from render_compare import comparison_mask, eevee_engine, relative_rmse, render_linear
    shot = tmp_path / "three.png"
    info = web_tools.render_three(glb, shot, THREE_SIZE, lightmap=lightmap)
    assert info["toneMapping"] == 0 and info["outputColorSpace"] == "srgb"
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    if emitters is None:
        mask = np.zeros((THREE_SIZE, THREE_SIZE), bool)
        mask[1:-1, 1:-1] = True
    else:
        mask = comparison_mask(scene, THREE_SIZE, set(emitters))
    eevee, _ = render_linear(scene, eevee_engine(), THREE_SIZE, samples=16,
                             filter_size=0.5)
    image = bpy.data.images.load(str(shot))
    px = gltf_export.map_pixels(image)[..., :3]       # sRGB codes, row 0 at the bottom
    three = map_encoding.linear_from_srgb(px)
    rmse, mean, count = relative_rmse(three, np.clip(eevee, 0.0, 1.0), mask)
    print(f"\nthree.js r{info['revision']} vs Eevee over {count} flat lit pixels: "
          f"RMSE {100 * rmse:.2f} %, mean {np.round(100 * mean, 2)} %")
    return rmse, mean, count, info


@pytest.mark.slow
def test_threejs_shows_the_unlit_glb_within_five_percent_of_eevee(exported, tmp_path):
    """three.js's GLTFLoader, no code of ours in the page, renders the baked Cornell
    box from its camera, like Eevee's render of the baked .blend."""
    rmse, mean, count, _ = three_vs_eevee(exported["cornell"]["path"],
                                          exported["cornell_blend"], tmp_path,
                                          emitters=("light",))
    assert count > 0.2 * THREE_SIZE ** 2
    assert rmse < 0.05


@pytest.mark.slow
def test_threejs_lightmap_route_shows_the_textured_floor_like_eevee(exported, tmp_path):
    """The lightmap form with MOZ_lightmap put on three.js's lightMap (intensity pi):
    the checker texture (nearest, as in Blender) times the lighting map, against the
    Eevee display of the lighting bake (the same product)."""
    rmse, mean, count, _ = three_vs_eevee(exported["tiles"]["path"],
                                          exported["tiles_blend"], tmp_path,
                                          lightmap=True)
    assert count > 0.5 * THREE_SIZE ** 2
    assert rmse < 0.05 and np.all(np.abs(mean) < 0.02)


def test_objects_without_a_mesh_map_export_with_their_own_materials_and_a_warning(
        tmp_path):
    """A text object and a plane with a Subdivision modifier (their UVs on display
    helpers) are exported with the user's materials, warned; the plain plane with
    its map; the scene is left as it was."""
    scene = bpy.context.scene
    scene.world = None
    user = bpy.data.materials.new("Paint")
    for k, x in enumerate((-1.5, 1.5)):
        bpy.ops.mesh.primitive_plane_add(size=2.0, location=(x, 0.0, 0.0))
        plane = bpy.context.active_object
        plane.name = f"plane{k}"
        plane.data.materials.append(user)
    bpy.data.objects["plane1"].modifiers.new("subdivide", 'SUBSURF').levels = 1
    bpy.ops.object.text_add(location=(0.0, 1.5, 0.0))
    text = bpy.context.active_object
    text.data.materials.append(user)
    light = bpy.data.lights.new("light", 'POINT')
    light.energy = 200.0
    lamp = bpy.data.objects.new("light", light)
    lamp.location = (0.0, 0.0, 2.0)
    scene.collection.objects.link(lamp)
    s = scene.shadow_maps
    s.objects, s.texel_size, s.atlas_scope, s.indirect = 'ALL', 0.25, 'SCENE', False
    for o in scene.objects:
        o.select_set(o.type in ('MESH', 'FONT'))
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    before = snapshot()
    report = gltf_export.export_gltf(bpy.context, str(tmp_path / "mixed.glb"))
    assert snapshot() == before
    warned = " ".join(report["warnings"])
    assert "'plane1'" in warned and f"'{text.name}'" in warned and "'plane0'" not in warned
    data = glb_json(tmp_path / "mixed.glb")
    by_node = {n["name"]: data["meshes"][n["mesh"]] for n in data["nodes"] if "mesh" in n}
    assert set(by_node) == {"plane0", "plane1", text.name}
    for name, mesh in by_node.items():
        for prim in mesh["primitives"]:
            material = data["materials"][prim["material"]]
            assert material["name"] == "Paint"
            unlit = "KHR_materials_unlit" in material.get("extensions", {})
            assert unlit == (name == "plane0"), name
