"""A baked scene as glTF 2.0, through Blender's own glTF exporter.

For one export, every baked object gets temporarily (all undone afterwards,
whatever happens):

- a copy of its mesh whose ``ShadowMap`` UVs are the second UV map (glTF
  ``TEXCOORD_1``; the exporter writes the UV maps in their order), the back-side
  UVs of two-sided faces left out;
- per (user material, map) an export material: *Unlit* — an Image Texture of the
  map on ``ShadowMap`` UVs straight into the output, which the exporter writes as
  ``KHR_materials_unlit`` with the map as base colour texture (lighting maps: times
  the material's mean colour); *Lightmap* — a copy of the user's material (base
  colour, textures, normal maps as the exporter writes them) with the map on a
  dangling node that the hooks (:mod:`.gltf_hooks`) turn into ``MOZ_lightmap``.

The maps go out as 8-bit sRGB PNG with an exposure (:mod:`..core.map_encoding`),
optionally their float EXR beside the file.  Formats, encoding, limits:
``docs/gltf.md``.
"""

import contextlib
import json
import math
import os

import bpy
import numpy as np

from ..core import map_encoding, map_files
from . import display_mesh, gltf_hooks, map_images, materials, results, scene_io

FORMS = ('UNLIT', 'LIGHTMAP')
SINK_NODE = "ShadowMaps lightmap"
TEMP_PREFIX = "shadow_maps gltf "


class ExportError(Exception):
    """An export the scene cannot make; the message names object, image or option."""


# ---------------------------------------------------------------- maps as 8-bit images

def map_pixels(image):
    """(H, W, 4) float32 linear pixels of a one-page baked image (row 0 at the bottom)."""
    width, height = (int(v) for v in image.size)
    px = np.empty(width * height * 4, np.float32)
    image.pixels.foreach_get(px)
    return px.reshape(height, width, 4)


def encoded_image(image, exposure):
    """A new 8-bit sRGB image of ``image``'s map: ``map_encoding.encode`` (alpha 1).

    Returns (image, fraction of baked texels that clip at 1 after the exposure)."""
    px = map_pixels(image)
    height, width = px.shape[:2]
    out = np.ones((height, width, 4), np.float32)
    out[..., :3] = map_encoding.encode(px[..., :3], exposure)
    clipped = map_encoding.clipped_fraction(px[..., :3], exposure, mask=px[..., 3] > 0)
    encoded = bpy.data.images.new(f"{image.name} sRGB", width, height, alpha=False,
                                  float_buffer=False)
    encoded.colorspace_settings.name = 'sRGB'
    encoded.pixels.foreach_set(out.ravel())
    encoded.update()
    encoded[gltf_hooks.MAP_KEY] = 1
    return encoded, clipped


# ---------------------------------------------------------------- meshes and materials

def _uvs(layer, n):
    a = np.empty(2 * n, np.float32)
    layer.data.foreach_get("uv", a)
    return a


def export_mesh(mesh):
    """A copy of ``mesh`` whose UV maps are (the user's first, ``ShadowMap``, the
    user's others): ``ShadowMap`` is glTF ``TEXCOORD_1``; a mesh with no UV map of its
    own gets a copy of ``ShadowMap`` first.  The active render UV map stays the same."""
    copy = mesh.copy()
    layers = copy.uv_layers
    back = layers.get(scene_io.BACK_UV_MAP)
    if back is not None:
        layers.remove(back)
    names = [layer.name for layer in layers]
    n = len(copy.loops)
    data = {name: _uvs(layers[name], n) for name in names}
    active = next((layer.name for layer in layers if layer.active_render), names[0])
    others = [name for name in names if name != scene_io.UV_MAP]
    order = [others[0] if others else "UVMap", scene_io.UV_MAP] + others[1:]
    while len(layers) < len(order):
        layers.new(name=f"{TEMP_PREFIX}{len(layers)}", do_init=False)
    for k, layer in enumerate(layers):
        layer.name = f"{TEMP_PREFIX}{k}"
    for name, layer in zip(order, layers):
        layer.name = name
        layer.data.foreach_set("uv", data.get(name, data[scene_io.UV_MAP]))
    layers[active if active in order else order[0]].active_render = True
    return copy


def _new_material(name):
    material = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    return material


def _map_texture(tree, image, location):
    """UV Map (``ShadowMap``) -> Image Texture of the map (Linear, Extend); returns the node."""
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = scene_io.UV_MAP
    uv.location = (location[0] - 250, location[1])
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = 'Linear'
    tex.extension = 'EXTEND'
    tex.location = location
    tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    return tex


def unlit_material(user, encoded, factor, extras):
    """The *Unlit* export material: the map's texture into the Material Output."""
    material = _new_material(TEMP_PREFIX + "unlit")
    tree = material.node_tree
    tree.nodes.clear()
    tex = _map_texture(tree, encoded, (-200, 0))
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(tex.outputs["Color"], output.inputs["Surface"])
    material[gltf_hooks.NAME_KEY] = user.name if user is not None else "ShadowMaps"
    if factor is not None:
        material[gltf_hooks.FACTOR_KEY] = [float(c) for c in factor]
    material[gltf_hooks.EXTRAS_KEY] = json.dumps(extras)
    return material


def lightmap_material(user, encoded, intensity, extras):
    """The *Lightmap* export material: the user's material with the map on a dangling
    node for the hooks' ``MOZ_lightmap``."""
    if materials.uses_nodes(user):
        material = user.copy()
        material.use_fake_user = False
    else:
        material = _new_material(TEMP_PREFIX + "lightmap")
        colour = materials.surface_of(user)["albedo"]
        bsdf = next(n for n in material.node_tree.nodes if n.type == 'BSDF_PRINCIPLED')
        bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    tree = material.node_tree
    tex = _map_texture(tree, encoded, (-600, -600))
    sink = tree.nodes.new("ShaderNodeGamma")
    sink.name = SINK_NODE
    sink.location = (-300, -600)
    tree.links.new(tex.outputs["Color"], sink.inputs["Color"])
    material[gltf_hooks.NAME_KEY] = user.name if user is not None else "ShadowMaps"
    material[gltf_hooks.SINK_KEY] = SINK_NODE
    material[gltf_hooks.INTENSITY_KEY] = float(intensity)
    material[gltf_hooks.EXTRAS_KEY] = json.dumps(extras)
    return material


# ---------------------------------------------------------------- what is exported

def baked_objects(scene):
    """The scene's objects with a bake of their own (shown or not), by name."""
    return sorted((o for o in scene.objects
                   if o.type in scene_io.BAKEABLE and results.has_bake(o)),
                  key=lambda o: o.name)


def check(scene, form, exposure):
    """Refuse (ExportError) an export that cannot be made; returns {object: image}."""
    if form not in FORMS:
        raise ExportError(f"form must be one of {', '.join(FORMS)}, not {form!r}")
    if not math.isfinite(exposure) or abs(exposure) > 16:
        raise ExportError(f"exposure must be finite, from -16 to 16 stops, got {exposure!r}")
    objects = baked_objects(scene)
    if not objects:
        raise ExportError(f"scene '{scene.name}' has no baked object: bake first")
    chosen = {}
    for obj in objects:
        image = results.baked_image(obj)
        if image.source == 'TILED':
            raise ExportError(f"'{obj.name}': its map '{image.name}' has several pages "
                              "(UDIM tiles), which glTF cannot hold: raise Atlas Size or "
                              "the texel size and bake again")
        if form == 'LIGHTMAP' and results.image_mode(image) != 'LIGHTING':
            raise ExportError(f"'{obj.name}': the lightmap form needs lighting maps "
                              f"('{image.name}' holds radiance): bake with Maps = Lighting")
        chosen[obj] = image
    return chosen


@contextlib.contextmanager
def hooks_enabled():
    """Blender's glTF exporter and importer take user extensions from enabled add-ons
    only: where this package is not one (Blender as a Python module, the tests), it is listed for the
    export and unlisted after."""
    root = __package__.rpartition(".")[0]
    addons = bpy.context.preferences.addons
    entry = None
    if addons.get(root) is None:
        entry = addons.new()
        entry.module = root
    try:
        yield
    finally:
        if entry is not None:
            addons.remove(entry)


class _Changes:
    """Everything one export changes, undone in reverse order by :meth:`undo`."""

    def __init__(self):
        self.undo_steps = []

    def add(self, step):
        self.undo_steps.append(step)

    def undo(self):
        while self.undo_steps:
            self.undo_steps.pop()()


def _swap_mesh(obj, copy, changes):
    original = obj.data
    name = original.name
    links = [slot.link for slot in obj.material_slots]

    def back():
        obj.data = original
        for slot, link in zip(obj.material_slots, links):
            slot.link = link
        bpy.data.meshes.remove(copy)
        original.name = name
    original.name = name + " (shadow_maps export)"
    copy.name = name
    obj.data = copy
    changes.add(back)


def _show_user_materials(obj, changes):
    """Put the user's materials on ``obj``'s slots for the export (not the hook's)."""
    users = results.user_slot_materials(obj)
    before = [(slot.link, _object_material(slot)) for slot in obj.material_slots]

    def back():
        for slot, (link, material) in zip(obj.material_slots, before):
            slot.link = 'OBJECT'
            slot.material = material
            slot.link = link
    changes.add(back)
    for slot, user in zip(obj.material_slots, users):
        slot.link = 'OBJECT'
        slot.material = user


def _object_material(slot):
    link = slot.link
    slot.link = 'OBJECT'
    material = slot.material
    slot.link = link
    return material


def _prepare(scene, chosen, form, exposure, hdr_uris, changes, warnings):
    """Give every chosen object its export mesh and materials; returns the clipped
    fraction per image."""
    encoded, clipped, made = {}, {}, {}
    intensity = math.pi * 2.0 ** -exposure
    for obj, image in chosen.items():
        if obj.type != 'MESH' or display_mesh.helper_of(obj) is not None:
            why = ("a curve or text" if obj.type != 'MESH'
                   else "its modifiers change the topology")
            warnings.append(f"'{obj.name}': {why}; exported with its own materials, "
                            "without its map")
            _show_user_materials(obj, changes)
            continue
        if image not in encoded:
            encoded[image], clipped[image.name] = encoded_image(image, exposure)
            changes.add(lambda i=encoded[image]: bpy.data.images.remove(i))
        mode = results.image_mode(image)
        extras = {"form": form, "map": image.name, "mode": mode,
                  "quantity": "radiance" if mode == 'RADIANCE' else "irradiance / pi",
                  "encoding": "sRGB 8-bit", "exposure": float(exposure),
                  "scale": 2.0 ** -exposure, "texCoord": 1}
        if image.name in hdr_uris:
            extras["hdr"] = hdr_uris[image.name]
        users = results.user_slot_materials(obj) or [None]
        shown = []
        for user in users:
            key = (image, user.name_full if user is not None else None)
            if key not in made:
                if form == 'UNLIT':
                    factor = (materials.surface_of(user)["albedo"]
                              if mode == 'LIGHTING' else None)
                    made[key] = unlit_material(user, encoded[image], factor, extras)
                else:
                    made[key] = lightmap_material(user, encoded[image], intensity, extras)
                changes.add(lambda m=made[key]: bpy.data.materials.remove(m))
            shown.append(made[key])
        copy = export_mesh(obj.data)
        copy.materials.clear()
        for material in shown:
            copy.materials.append(material)
        _swap_mesh(obj, copy, changes)
        for slot in obj.material_slots:
            slot.link = 'DATA'
    return clipped


def _write_hdr(chosen, filepath):
    """The float maps as OpenEXR files beside ``filepath``; returns {image name: uri}."""
    folder = os.path.dirname(os.path.abspath(filepath))
    stem = os.path.splitext(os.path.basename(filepath))[0]
    uris = {}
    for image in dict.fromkeys(chosen.values()):
        name = f"{stem}_{map_files.safe_filename(image.name)}.exr"
        ((_, data),) = map_images.image_files(image, name[:-4])
        with open(os.path.join(folder, name), "wb") as handle:
            handle.write(data)
        uris[image.name] = name
    return uris


def export_gltf(context, filepath, form='UNLIT', exposure=0.0, hdr=False):
    """Export the scene with its maps to ``filepath`` (``.glb``: binary; ``.gltf``:
    JSON with the images and buffers beside it).

    Returns dict(objects, images, clipped {image name: fraction}, hdr [paths],
    warnings [str]).  Raises ExportError before writing anything when the export
    cannot be made."""
    scene = context.scene
    chosen = check(scene, form, exposure)
    if not hasattr(bpy.ops.export_scene, "gltf"):
        raise ExportError("Blender's glTF add-on (io_scene_gltf2) is not enabled")
    binary = filepath.lower().endswith(".glb")
    hdr_uris = _write_hdr(chosen, filepath) if hdr else {}
    warnings = []
    changes = _Changes()
    try:
        clipped = _prepare(scene, chosen, form, exposure, hdr_uris, changes, warnings)
        with hooks_enabled():
            result = bpy.ops.export_scene.gltf(
                filepath=os.path.abspath(filepath),
                export_format='GLB' if binary else 'GLTF_SEPARATE',
                use_selection=False, use_visible=True, export_apply=True,
                export_texcoords=True, export_normals=True, export_materials='EXPORT',
                export_cameras=True, export_lights=False, export_extras=False,
                export_image_format='AUTO', export_yup=True, will_save_settings=False)
    finally:
        changes.undo()
    if 'FINISHED' not in result:
        raise ExportError(f"{filepath}: Blender's glTF exporter did not finish")
    folder = os.path.dirname(os.path.abspath(filepath))
    return dict(objects=len(chosen), images=len(clipped), clipped=clipped,
                hdr=[os.path.join(folder, u) for u in hdr_uris.values()],
                warnings=warnings)
