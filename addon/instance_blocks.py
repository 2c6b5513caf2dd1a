"""Collection instances baked as blocks: their layout and their display.

Each instanced collection's objects are laid out once, on a page of their own
(:func:`block_layouts`), one copy of it per instancing empty (core/instances.py);
after the bake each prototype object shows the block's map through a display
helper and each empty its copy's UV shift (:func:`write_blocks`).
:func:`mesh_faces` gives a collected mesh its faces (the objects' too).
"""

import json
import math

import numpy as np

from . import bake_scene, display_mesh, map_sampler, mesh_layout, results, scene_io
from .bake_checks import BakeError
from ..core import cluster as core_cluster
from ..core import instances as core_instances
from ..core import layout as core_layout

__all__ = ["BlockSettings", "mesh_faces", "block_layouts", "write_blocks"]


class BlockSettings:
    """The scene settings as a block's layout reads them: one page (Whole Scene)."""

    def __init__(self, settings):
        for key in ("texel_size", "max_resolution", "margin", "atlas_size",
                    "chart_angle", "cluster_epsilon"):
            setattr(self, key, getattr(settings, key))
        self.atlas_scope = 'SCENE'


def mesh_faces(mesh, settings):
    """(P,) face of each polygon of a collected receiver mesh (``collect_scene``'s
    ``receiver_mesh`` entry): its own clustering when it has one for these
    polygons, else clustered now (in memory) with the scene settings."""
    faces = mesh["faces"]
    if faces is None or len(faces) != len(mesh["offsets"]) - 1:
        faces = core_cluster.cluster_polygons(
            mesh["points"], mesh["offsets"], mesh["indices"], math.degrees(settings.cluster_angle),
            settings.cluster_epsilon, materials=mesh["material"],
            keep_materials=settings.keep_materials).face
    return faces


def block_layouts(blocks, layout, inputs, settings, n_objects, data, tri_face):
    """Collection instances: each collection's objects laid out once as a block
    (its own page, the first instance's placement), one copy per instance appended
    to the layout's views and atlas (core/instances.py); their triangles get the
    faces of their instance's copy.

    ``blocks``: ``collect_scene``'s (each updated with its layout, inputs, UVs and
    pages); ``layout``, ``inputs``: the objects' (``inputs["face_object"]`` gets the
    blocks' faces); ``n_objects``: the objects baked; ``data``: ``collect_scene``'s
    result; ``tri_face`` (T,): the triangles' faces, the instances' set here.
    Returns the layout with the blocks' copies."""
    entries = data["instances"]
    block_settings = BlockSettings(settings)
    views, atlas = layout.views, layout.atlas
    face_object = [inputs["face_object"]]
    E = len(entries)
    face_base = np.zeros(E, np.int64)
    poly_base = np.zeros(E, np.int64)
    poly_faces, n_polys = [], 0
    K = n_objects
    for b, block in enumerate(blocks):
        arrays = []
        for j in block["entry"][0]:
            e = entries[j]
            arrays.append((e["points"], e["offsets"], e["indices"], mesh_faces(e, settings)))
        lay, inp = mesh_layout.build_layout(block["objects"], block_settings, arrays=arrays)
        if lay.atlas.n_pages != 1:
            raise BakeError(f"collection '{block['collection'].name}': its objects' "
                            "maps do not fit one atlas page: raise the Atlas Size or "
                            "the Texel Size")
        group = 0 if settings.atlas_scope == 'SCENE' else K + b
        views, atlas, info = core_instances.append_blocks(
            views, atlas, lay.views, lay.atlas, block["matrices"], settings.atlas_size,
            group)
        fb = len(lay.atlas.sizes)
        n = len(block["empties"])
        face_object.append(np.full(n * fb, K + b, np.int64))
        for i in range(n):
            for p, j in enumerate(block["entry"][i]):
                face_base[j] = info["first_face"] + i * fb
                poly_base[j] = n_polys + inp["poly_start"][p]
        poly_faces.append(inp["face"])
        n_polys += len(inp["face"])
        block.update(layout=lay, inputs=inp, info=info)
    inst = data["tri_instance"]
    sel = inst >= 0
    if sel.any():
        all_faces = np.concatenate(poly_faces)
        e = inst[sel]
        tri_face[sel] = face_base[e] + all_faces[poly_base[e] + data["tri_polygon"][sel]]
    tile = core_layout.page_tiles(atlas)
    for block in blocks:
        lay, info = block["layout"], block["info"]
        uv, shifts = core_instances.block_uv(lay.loop_uv, lay.atlas.page_sizes[0], info,
                                             tile)
        block.update(uv=uv, shifts=shifts, pages=sorted(set(info["page"].tolist())))
    inputs["face_object"] = np.concatenate(face_object)
    return core_layout.Layout(views=views, atlas=atlas, loop_uv=layout.loop_uv,
                              poly_page=layout.poly_page, face=layout.face)


def write_blocks(blocks, block_names, images, settings, entries, helpers, mode, specular,
                 warnings, index=None):
    """Collection instances: every prototype object gets a display helper with the
    first instance's UVs (its evaluated mesh, as for modifiers) and the hook-up;
    every instancing empty the shift of its block (map_sampler.UV_SHIFT) and
    :data:`bake_scene.INSTANCER_KEY`.

    ``entries``: ``collect_scene``'s instance entries; ``helpers``: the session's
    display helpers by key (made here when missing); ``mode``, ``specular``: the
    hook-up's (``results.hook_up``)."""
    for b, (block, name) in enumerate(zip(blocks, block_names)):
        lay, inp = block["layout"], block["inputs"]
        image = images[name]
        for p, obj in enumerate(block["objects"]):
            entry = entries[block["entry"][0][p]]
            helper = helpers.get(("block", b, p))
            if helper is None:
                helper = display_mesh.make_helper(obj, *entry["evaluated"])
                helpers[("block", b, p)] = helper
            obj[display_mesh.DISPLAY_KEY] = helper
            mesh = helper.data
            start, stop = inp["loop_ranges"][p]
            scene_io.write_face_attribute(mesh, inp["object_faces"][p])
            scene_io.write_uv_map(mesh, block["uv"][start:stop])
            record = mesh_layout.layout_record(lay, inp, p, settings)
            record.pop("geometry", None)     # (the prototype's own place: not baked)
            record.update(instanced=block["collection"].name,
                          instances=len(block["empties"]),
                          texels=record["texels"] * len(block["empties"]))
            mesh[mesh_layout.LAYOUT_KEY] = json.dumps(record)
            results.hook_up(obj, image, mode=mode, specular=specular,
                            warnings=warnings, index=index)
            mesh.update()
        for empty, shift in zip(block["empties"], block["shifts"]):
            empty[map_sampler.UV_SHIFT] = [float(shift[0]), float(shift[1]), 0.0]
            empty[bake_scene.INSTANCER_KEY] = block["collection"]
            empty.update_tag()
