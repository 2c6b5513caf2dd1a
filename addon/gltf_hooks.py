"""Hooks into Blender's glTF exporter (``io_scene_gltf2``'s user extensions).

The exporter finds :class:`GltfHooks` as ``glTF2ExportUserExtension`` on the
extension's top-level module (``__init__.py``).  They act only on the temporary
materials and images :mod:`.gltf_export` makes for one export (marked with the
custom properties below) and leave every other export alone:

- a material's glTF name becomes the user's material name (``NAME_KEY``);
- an unlit material gets its base colour factor (``FACTOR_KEY``: lighting maps
  shown with the material's mean colour);
- a lightmap material gets ``MOZ_lightmap`` {index, texCoord 1, intensity}: the
  texture of the Image Texture node linked into the node named by ``SINK_KEY``,
  gathered by the exporter's own texture code;
- every material gets ``extras.shadow_maps`` (``EXTRAS_KEY``, JSON text);
- a map image's sampler loses its mipmaps (``MAP_KEY`` on the image): a mip level
  averages texels of neighbouring charts of the atlas.
"""

import json

NAME_KEY = "shadow_maps_gltf_name"
FACTOR_KEY = "shadow_maps_gltf_factor"
SINK_KEY = "shadow_maps_gltf_sink"
INTENSITY_KEY = "shadow_maps_gltf_intensity"
EXTRAS_KEY = "shadow_maps_gltf_extras"
MAP_KEY = "shadow_maps_gltf_map"
LIGHTMAP_EXTENSION = "MOZ_lightmap"
LIGHTMAP_TEXCOORD = 1
LINEAR = 9729       # glTF sampler filter LINEAR (no mipmaps)


def _exporter_parts():
    """(gather_texture_info, NodeSocket, Extension) from the exporter's modules
    (module names of Blender 4.3+, else those of 4.2)."""
    try:
        from io_scene_gltf2.blender.exp.material.texture_info import gather_texture_info  # lazy
        from io_scene_gltf2.blender.exp.material.search_node_tree import NodeSocket  # lazy
    except ImportError:      # Blender 4.2
        from io_scene_gltf2.blender.exp.material.gltf2_blender_gather_texture_info import (  # lazy
            gather_texture_info)
        from io_scene_gltf2.blender.exp.material.gltf2_blender_search_node_tree import (  # lazy
            NodeSocket)
    from io_scene_gltf2.io.com.gltf2_io_extensions import Extension  # lazy
    return gather_texture_info, NodeSocket, Extension


class GltfHooks:
    """The exporter's user extension (one instance per export)."""

    def gather_material_unlit_hook(self, gltf2_material, blender_material, export_settings):
        factor = blender_material.get(FACTOR_KEY)
        if factor is not None and gltf2_material.pbr_metallic_roughness is not None:
            gltf2_material.pbr_metallic_roughness.base_color_factor = [
                float(c) for c in factor] + [1.0]

    def gather_material_hook(self, gltf2_material, blender_material, export_settings):
        name = blender_material.get(NAME_KEY)
        if name is None:
            return
        gltf2_material.name = str(name)
        sink = blender_material.get(SINK_KEY)
        if sink:
            gather_texture_info, NodeSocket, Extension = _exporter_parts()
            tree = blender_material.node_tree
            socket = NodeSocket(tree.nodes[sink].inputs[0], [tree])
            info = gather_texture_info(socket, (socket,), export_settings)[0]
            if info is None:
                raise RuntimeError(f"material '{name}': the exporter found no lightmap image")
            if gltf2_material.extensions is None:
                gltf2_material.extensions = {}
            gltf2_material.extensions[LIGHTMAP_EXTENSION] = Extension(
                LIGHTMAP_EXTENSION, {"index": info.index, "texCoord": LIGHTMAP_TEXCOORD,
                                     "intensity": float(blender_material[INTENSITY_KEY])},
                required=False)
        extras = json.loads(blender_material.get(EXTRAS_KEY, "{}"))
        if extras:
            merged = dict(gltf2_material.extras or {})
            merged["shadow_maps"] = extras
            gltf2_material.extras = merged

    def gather_sampler_hook(self, gltf2_sampler, blender_shader_node, export_settings):
        image = getattr(blender_shader_node, "image", None)
        if image is not None and image.get(MAP_KEY):
            gltf2_sampler.min_filter = LINEAR
            gltf2_sampler.mag_filter = LINEAR


def _importer_image():
    try:
        from io_scene_gltf2.blender.imp.image import BlenderImage  # lazy
    except ImportError:      # Blender 4.2
        from io_scene_gltf2.blender.imp.gltf2_blender_image import BlenderImage  # lazy
    return BlenderImage


class GltfImportHooks:
    """The importer's user extension: a material's ``MOZ_lightmap`` comes back as an
    Image Texture node (label ``MOZ_lightmap``) on the UV map of its ``texCoord``, not
    linked (Blender's materials have no lightmap input), its intensity in the
    material's custom property ``MOZ_lightmap_intensity``."""

    def gather_import_material_after_hook(self, gltf_material, vertex_color,
                                          blender_material, gltf):
        ext = (gltf_material.extensions or {}).get(LIGHTMAP_EXTENSION)
        if not ext or blender_material is None or blender_material.node_tree is None:
            return
        texture = gltf.data.textures[int(ext["index"])]
        if texture.source is None:
            return
        _importer_image().create(gltf, texture.source)
        name = gltf.data.images[texture.source].blender_image_name
        if name is None:
            return
        tree = blender_material.node_tree
        k = int(ext.get("texCoord", 0))
        uv = tree.nodes.new("ShaderNodeUVMap")
        uv.uv_map = "UVMap" if k == 0 else f"UVMap.{k:03d}"      # the importer's names
        uv.location = (-900, -700)
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.image = bpy_image(name)
        tex.label = LIGHTMAP_EXTENSION
        tex.location = (-650, -700)
        tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
        blender_material["MOZ_lightmap_intensity"] = float(ext.get("intensity", 1.0))


def bpy_image(name):
    import bpy                          # lazy: the hooks load without Blender's data
    return bpy.data.images[name]
