"""The scene's material table (unique materials, each object's slot -> index), for the tests.

The bake reads one object's materials at a time (``bake_session``); these
helpers build one table over several objects, as a bulk reader would, to test
``materials.object_materials`` while the objects show a bake.
"""
import numpy as np

from shadow_maps.addon import materials as materials_mod


def material_table(objects):
    """Unique materials of the objects and each object's slot → material index.

    Returns
    -------
    materials : list of bpy.types.Material or None, in order of first use
    slot_index : list of (S_k,) int64 arrays, one per object (S_k ≥ 1); polygon
        ``p`` of object ``k`` uses ``materials[slot_index[k][clip(material_index[p])]]``.
    """
    materials, index, slot_index = [], {}, []
    for obj in objects:
        slots = materials_mod.object_materials(obj)
        table = np.empty(len(slots), np.int64)
        for s, mat in enumerate(slots):
            key = None if mat is None else mat.as_pointer()
            if key not in index:
                index[key] = len(materials)
                materials.append(mat)
            table[s] = index[key]
        slot_index.append(table)
    return materials, slot_index


def polygon_materials(mesh, slot_index):
    """Material-table index per polygon, bulk. (M,) int64."""
    material = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("material_index", material)
    return slot_index[np.clip(material, 0, len(slot_index) - 1)]
