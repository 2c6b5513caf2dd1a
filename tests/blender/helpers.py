"""Helpers the Blender tests share: scenes, state snapshots, the CLI as a user runs it.

Each was written beside the first test that needed it; here once, for all of them.
"""
import hashlib
import math
import os
import pathlib
import subprocess
import sys

import bpy
import numpy as np

from shadow_maps.addon import bake_session, map_images, results, scene_io

import build_samples as bs
import scenes

ROOT = pathlib.Path(__file__).resolve().parents[2]


def snapshot():
    """Everything a bake may touch, as comparable plain data."""
    state = {"images": sorted(i.name for i in bpy.data.images),
             "materials": sorted(m.name for m in bpy.data.materials), "objects": {}}
    for obj in bpy.data.objects:
        entry = {"props": sorted(obj.keys()),
                 "slots": [(s.link, s.material.name if s.material else None)
                           for s in obj.material_slots]}
        if obj.type == 'MESH':
            mesh = obj.data
            entry.update(uv=sorted(mesh.uv_layers.keys()),
                         attributes=sorted(a.name for a in mesh.attributes),
                         mesh_props=sorted(mesh.keys()))
        state["objects"][obj.name] = entry
    for mat in bpy.data.materials:
        if mat.node_tree is not None:
            state[f"nodes {mat.name}"] = sorted(
                (n.bl_idname, n.name) for n in mat.node_tree.nodes) + sorted(
                (l.from_node.name, l.from_socket.identifier, l.to_node.name,
                 l.to_socket.identifier) for l in mat.node_tree.links)
    for light in bpy.data.lights:
        state[f"light {light.name}"] = (light.type, light.energy, tuple(light.color))
    return state


def image_bytes(image):
    return [bytes(p.packed_file.data) for p in image.packed_files]


TEXEL = "0.5"


def run_cli(*args):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "shadow_maps_cli.py"),
                           *map(str, args)], capture_output=True, text=True, timeout=300)


def one_error(result, *words):
    """The single error line of a failed command (exit 1, no traceback)."""
    output = result.stdout + result.stderr
    assert result.returncode == 1, output[-3000:]
    assert "Traceback" not in output, output[-3000:]
    errors = [l for l in result.stderr.splitlines() if l.startswith("shadow_maps: error:")]
    assert len(errors) == 1, output[-3000:]
    for word in words:
        assert word in errors[0], errors[0]
    return errors[0]


def ok(result):
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-3000:]
    assert "Traceback" not in output, output[-3000:]
    return result


def tree(folder):
    """{relative path: sha256 of the bytes, or '-> target' for a link} under ``folder``."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            path = os.path.join(dirpath, name)
            rel = os.path.relpath(path, folder)
            if os.path.islink(path):
                out[rel] = "-> " + os.readlink(path)
            elif os.path.isfile(path):
                out[rel] = hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()
            else:
                out[rel] = "dir"
    return out


def build_cube(path, names=("Cube",), nan_vertex=False):
    """Save a .blend of cubes (named ``names``) lit by a point light; returns its path."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    for k, name in enumerate(names):
        bpy.ops.mesh.primitive_cube_add(location=(3.0 * k, 0.0, 0.0))
        bpy.context.object.name = name
    if nan_vertex:
        bpy.data.objects[names[0]].data.vertices[0].co = (math.nan, 0.0, 0.0)
    light = bpy.data.lights.new("Lamp", 'POINT')
    light.energy = 500.0
    lamp = bpy.data.objects.new("Lamp", light)
    lamp.location = (2.0, -3.0, 4.0)
    scene.collection.objects.link(lamp)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = float(TEXEL)
    scene.shadow_maps.indirect = False
    path.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    return path


def new_session(context, executor=None):
    return bake_session.BakeSession(context, scene_io.target_objects(context, 'ALL'),
                                    executor=executor)


def run_until(session, phase, extra=0):
    it = session.steps()
    for _ in it:
        if session.phase == phase:
            break
    for _ in range(extra):
        next(it)
    return it


SIZE = 128


#: Eevee's film filter (px) in these comparisons: at 1.0 (Blackman-Harris) it spreads
#: a pixel over its neighbours more than Cycles' 1 px box, which alone gives 5.9 % on
#: the checker's 4-pixel squares; at 0.5 it is 0.2 %.
EEVEE_FILTER = 0.5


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


def bake_scene(scene, mode, specular=False):
    scene.shadow_maps.map_mode = mode
    scene.shadow_maps.live_specular = specular
    for o in scene.objects:
        o.select_set(o.type == 'MESH')
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}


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


def set_world(scene, colour=None, strength=1.0):
    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    if colour is not None:
        bg.inputs["Color"].default_value = (*colour, 1.0)
    bg.inputs["Strength"].default_value = strength
    scene.world = world
    return world


def hdri_image(name="Sky", H=64, W=128, sky=(0.15, 0.22, 0.35), sun=(4000.0, 3600.0, 3000.0),
               rows=(17, 19), cols=(62, 64)):
    """An equirectangular image: a dim sky and a 2 x 2-pixel sun at about 39 degrees
    elevation towards +X (Blender's layout: the centre column looks along +X)."""
    px = np.zeros((H, W, 4), np.float32)
    px[..., :3] = sky
    px[..., 3] = 1.0
    px[rows[0]:rows[1], cols[0]:cols[1], :3] = sun
    image = bpy.data.images.new(name, W, H, float_buffer=True, alpha=False)
    image.colorspace_settings.name = 'Linear Rec.709' if 'Linear Rec.709' in [
        c.identifier for c in image.colorspace_settings.bl_rna.properties["name"].enum_items] \
        else 'Linear'
    image.pixels.foreach_set(px[::-1].ravel())          # Blender's rows grow upwards
    image.pack()
    return image


def diffuse(name, colour):
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    bsdf = tree.nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (*colour, 1.0)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return material


def mesh_state(mesh):
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    return dict(co=co.tobytes(), polygons=len(mesh.polygons), loops=len(mesh.loops),
                uv_layers=list(mesh.uv_layers.keys()),
                attributes=sorted(a.name for a in mesh.attributes),
                props=sorted(mesh.keys()), name=mesh.name)


def stack_state(obj):
    return [(m.name, m.type, rna_state(m)) for m in obj.modifiers]


def rna_state(block):
    """Every RNA property of a modifier as plain values (IDs by name), but its
    ``execution_time`` (a timing Blender measures, not a setting)."""
    out = {}
    for prop in block.bl_rna.properties:
        key = prop.identifier
        if key in {"rna_type", "execution_time"} or prop.type == 'COLLECTION':
            continue
        value = getattr(block, key)
        if prop.type == 'POINTER':
            value = getattr(value, "name", None) if isinstance(value, bpy.types.ID) else None
        elif getattr(prop, "is_array", False):
            value = tuple(np.asarray(value).ravel().tolist())
        out[key] = value
    return out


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


class RecordingLayout:
    """Records what a panel draws (every call returns a sub-layout)."""

    def __init__(self, log, parent=None):
        self.log, self.parent = log, parent
        self.active = True

    def __getattr__(self, name):
        def call(*args, **kwargs):
            if name == "prop":
                self.log.append((args[1], self.active and (self.parent is None
                                                           or self.parent.active)))
            return RecordingLayout(self.log, self)
        return call


def slab(name, lo, hi, mat, scene):
    """A box object from corner ``lo`` to ``hi`` (metres) with material ``mat``."""
    return bs.mesh_object(name, scenes.box(lo, hi), mat, scene.collection)


def window_room_shell(scene):
    """The window room's shell: a 3 x 3 x 2.4 m room of 0.1 m white (0.75) slabs with
    a 1 x 1 m window in its +x wall (y in [-0.9, 0.1], z in [0.9, 1.9])."""
    white = bs.diffuse_material("White", (0.75, 0.75, 0.75))
    t = 0.1
    slab("Floor", (-1.5 - t, -1.5 - t, -t), (1.5 + t, 1.5 + t, 0.0), white, scene)
    slab("Ceiling", (-1.5 - t, -1.5 - t, 2.4), (1.5 + t, 1.5 + t, 2.4 + t), white, scene)
    slab("Wall -x", (-1.5 - t, -1.5 - t, 0.0), (-1.5, 1.5 + t, 2.4), white, scene)
    slab("Wall -y", (-1.5, -1.5 - t, 0.0), (1.5, -1.5, 2.4), white, scene)
    slab("Wall +y", (-1.5, 1.5, 0.0), (1.5, 1.5 + t, 2.4), white, scene)
    # +x wall with a window y in [-0.9, 0.1], z in [0.9, 1.9]
    x0, x1 = 1.5, 1.5 + t
    slab("Wall +x a", (x0, -1.5 - t, 0.0), (x1, -0.9, 2.4), white, scene)
    slab("Wall +x b", (x0, 0.1, 0.0), (x1, 1.5 + t, 2.4), white, scene)
    slab("Wall +x c", (x0, -0.9, 0.0), (x1, 0.1, 0.9), white, scene)
    slab("Wall +x d", (x0, -0.9, 1.9), (x1, 0.1, 2.4), white, scene)
    return white
