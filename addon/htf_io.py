"""HTF/HPF soups to and from Blender objects (the bridge behind ``operators/htf_io.py``).

Export: :func:`objects_to_soup` merges evaluated mesh objects into one soup.
Import: :func:`check_importable` refuses, naming the file and line, whatever
a Blender mesh cannot hold (:func:`soup_problems`), before anything is
created; :func:`soup_to_object` builds the object; :func:`removing_new_data`
deletes every datablock a failed import created.
"""

import contextlib
import math

import bpy
import numpy as np

from ..core import htf
from .scene_io import FACE_ATTRIBUTE, RADIOSITY_ATTRIBUTE, face_attribute, mesh_arrays, point_colors

MATERIAL_INDEX_KEY = "htf_material_index"

# Limits of what a Blender mesh holds (checked before anything is created).
MAX_MATERIALS = 32767            # material slots of one mesh (Blender's MAXMAT, a short)
MAX_MATERIAL_INDEX = 2 ** 31 - 1  # an int custom property is a C int
MAX_COUNT = 2 ** 31 - 1          # vertices, corners, polygons: int32 indices
FLOAT32_MAX = float(np.finfo(np.float32).max)


# ---------------------------------------------------------------- Blender -> soup

def material_number(mat, default):
    """HTF material number of material ``mat`` (None: no material): its
    ``htf_material_index`` custom property, else ``default``.

    Raises ValueError naming the material when the property is not a whole
    number from 0 to :data:`MAX_MATERIAL_INDEX` (a user may have edited it)."""
    if mat is not None:
        mat = getattr(mat, "original", mat)       # the user's, not the depsgraph's copy
    value = mat.get(MATERIAL_INDEX_KEY) if mat is not None else None
    if value is None:
        return int(default)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if ok and (not math.isfinite(value) or value != int(value)
               or not 0 <= int(value) <= MAX_MATERIAL_INDEX):
        ok = False
    if not ok:
        raise ValueError(f"material '{mat.name}': its '{MATERIAL_INDEX_KEY}' property is "
                         f"{value!r}, not a whole number from 0 to {MAX_MATERIAL_INDEX}: "
                         "fix or delete the property")
    return int(value)


def objects_to_soup(objects, depsgraph, triangulate=False):
    """Merge mesh objects, evaluated and in world space, into one polygon soup.

    Faces come from ``shadow_map_face`` when present (else one face per
    polygon). An HTF face has a single material, so a face whose polygons use
    several materials is written as one HTF face per material.

    Parameters
    ----------
    objects : iterable of bpy.types.Object (meshes)
    depsgraph : bpy.types.Depsgraph
    triangulate : bool
        Split every polygon into Blender's loop triangles.

    Returns
    -------
    htf.PolygonSoup
    """
    all_points, all_colors, all_offsets, all_indices, all_keys = [], [], [], [], []
    materials = []          # unique bpy materials (or None) in order of first use
    material_numbers = []   # their HTF material index
    n_points = 0
    face_base = 0
    for obj in objects:
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            points, offsets, indices, slot = mesh_arrays(mesh, evaluated.matrix_world)
            colors = point_colors(mesh)
            faces = face_attribute(mesh)
            if faces is None:
                faces = np.arange(len(slot), dtype=np.int64)
            if triangulate and len(slot):
                mesh.calc_loop_triangles()
                tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
                mesh.loop_triangles.foreach_get("vertices", tris)
                tri_poly = np.empty(len(mesh.loop_triangles), dtype=np.int32)
                mesh.loop_triangles.foreach_get("polygon_index", tri_poly)
                tris = tris.reshape(-1, 3).astype(np.int64)
                if np.linalg.det(np.array(evaluated.matrix_world)[:3, :3]) < 0.0:
                    tris = tris[:, ::-1]
                indices = tris.ravel()
                offsets = np.arange(len(tris) + 1, dtype=np.int64) * 3
                slot, faces = slot[tri_poly], faces[tri_poly]
            # Map slots to HTF material numbers shared across objects.
            slot_numbers = np.zeros(max(len(evaluated.material_slots), 1), dtype=np.int64)
            for k, mslot in enumerate(evaluated.material_slots):
                mat = mslot.material
                if mat not in materials:
                    materials.append(mat)
                    material_numbers.append(material_number(mat, len(materials)))
                slot_numbers[k] = material_numbers[materials.index(mat)]
            if not evaluated.material_slots:
                if None not in materials:
                    materials.append(None)
                    material_numbers.append(0)
                slot_numbers[0] = material_numbers[materials.index(None)]
            slot = np.clip(slot, 0, len(slot_numbers) - 1)
            all_points.append(points)
            all_colors.append(colors if colors is not None else np.zeros_like(points))
            all_offsets.append(np.diff(offsets))
            all_indices.append(indices + n_points)
            all_keys.append(np.stack([faces + face_base, slot_numbers[slot]], axis=1))
            n_points += len(points)
            face_base += int(faces.max()) + 1 if len(faces) else 0
        finally:
            evaluated.to_mesh_clear()

    points = np.concatenate(all_points) if all_points else np.zeros((0, 3))
    colors = np.concatenate(all_colors) if all_colors else np.zeros((0, 3))
    sizes = np.concatenate(all_offsets) if all_offsets else np.zeros(0, dtype=np.int64)
    indices = np.concatenate(all_indices) if all_indices else np.zeros(0, dtype=np.int64)
    keys = np.concatenate(all_keys) if all_keys else np.zeros((0, 2), dtype=np.int64)

    offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    return htf.PolygonSoup.grouped(points, offsets, indices, keys[:, 0], keys[:, 1],
                                   radiosity=colors)


# ---------------------------------------------------------------- arrays -> Blender


# ---------------------------------------------------------------- soup -> Blender



def soup_problems(soup):
    """What of a soup a Blender mesh cannot hold: the first problem of each kind.

    Returns
    -------
    list of (kind, index, message)
        ``kind`` is ``"header"`` (a count; index 0), ``"point"``, ``"radiosity"``
        (point index), ``"face"`` (face index: its material) or ``"polygon"``
        (polygon index: a duplicate, which Blender's mesh would drop). Empty
        when Blender can hold it all.
    """
    out = []
    counts = (("points", soup.n_points), ("polygon corners", soup.poly_indices.size),
              ("polygons", soup.n_polygons))
    for what, n in counts:
        if n > MAX_COUNT:
            out.append(("header", 0, f"{n} {what}: a Blender mesh holds at most {MAX_COUNT}"))
            return out
    for kind, values in (("point", soup.points), ("radiosity", soup.radiosity)):
        with np.errstate(over="ignore"):
            bad = ~np.isfinite(values.astype(np.float32)).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            what = "coordinates" if kind == "point" else "radiosity"
            shown = ", ".join(map(repr, values[k].tolist()))
            out.append((kind, k, f"{what} of point {k} ({shown}) do not fit Blender's "
                                 f"32-bit floats (|value| <= {FLOAT32_MAX:.7g})"))
    material = soup.face_material
    bad_face = np.flatnonzero(material > MAX_MATERIAL_INDEX)
    first = bad_face[0] if bad_face.size else None
    numbers, first_use = np.unique(material, return_index=True)
    if numbers.size > MAX_MATERIALS:
        f = np.sort(first_use)[MAX_MATERIALS]           # the face that brings one too many
        if first is None or f < first:
            out.append(("face", int(f), f"face {int(f)} brings material index "
                                        f"{int(material[f])}, the {MAX_MATERIALS + 1}th distinct "
                                        f"one: a Blender mesh holds at most {MAX_MATERIALS} "
                                        f"materials"))
            first = None
    if first is not None:
        out.append(("face", int(first), f"material index {int(material[first])} of face "
                                        f"{int(first)} is larger than Blender can store "
                                        f"({MAX_MATERIAL_INDEX})"))
    dup = duplicate_polygons(soup.poly_offsets, soup.poly_indices)
    if dup is not None:
        later, earlier = dup
        out.append(("polygon", later, f"polygon {later} has the same vertices as polygon "
                                       f"{earlier}: a Blender mesh cannot hold both"))
    return out


def duplicate_polygons(offsets, indices):
    """First polygon with the vertex set of an earlier one (Blender drops it), or None.

    Parameters
    ----------
    offsets : (M+1,) int64
    indices : (L,) int64, no vertex repeated within a polygon

    Returns
    -------
    (later, earlier) polygon indices, or None
    """
    sizes = np.diff(offsets)
    m = sizes.size
    if m < 2:
        return None
    best = None
    for size in np.unique(sizes).tolist():
        polys = np.flatnonzero(sizes == size)
        if polys.size < 2:
            continue
        rows = indices[offsets[polys][:, None] + np.arange(size)]
        rows.sort(axis=1)
        order = np.lexsort((polys, *rows.T[::-1]))     # by vertex set, then polygon
        rows, polys = rows[order], polys[order]
        same = np.all(rows[1:] == rows[:-1], axis=1)
        second = same & np.concatenate(([True], ~same[:-1]))   # 2nd polygon of a run
        if not second.any():
            continue
        k = int(np.argmin(np.where(second, polys[1:], m)))
        if best is None or polys[1:][k] < best[0]:
            best = (int(polys[1:][k]), int(polys[:-1][k]))
    return best


def check_importable(soup, filename, data=None):
    """Raise HTFError naming the file and line of the first thing Blender cannot hold.

    Parameters
    ----------
    soup : htf.PolygonSoup
    filename : str
        Used in the message; read again (only when there is a problem) to find
        the line, unless `data` is given.
    data : bytes, optional
        The file's content.
    """
    problems = soup_problems(soup)
    if not problems:
        return
    try:
        if data is None:
            with open(filename, "rb") as fh:
                data = fh.read()
        lines = htf.source_lines(data)
        found = [(int(lines[kind] if kind == "header" else lines[kind][index]), message)
                 for kind, index, message in problems]
    except (OSError, ValueError, IndexError):    # the file changed or is gone: no line
        raise htf.HTFError(filename, None, problems[0][2]) from None
    line, message = min(found)
    raise htf.HTFError(filename, line, message)


ID_COLLECTIONS = ("objects", "meshes", "materials", "images", "textures", "node_groups",
                  "collections", "worlds", "lights", "cameras")


@contextlib.contextmanager
def removing_new_data(kinds=ID_COLLECTIONS):
    """Remove every datablock of `kinds` created inside the block if it raises.

    Whatever the exception (it is re-raised): objects, meshes, materials,
    images ... that did not exist on entry are deleted, so a failed import
    leaves ``bpy.data`` as it found it.
    """
    before = {k: {d.session_uid for d in getattr(bpy.data, k)} for k in kinds}
    try:
        yield
    except BaseException:
        new = [d for k in kinds for d in getattr(bpy.data, k)
               if d.session_uid not in before[k]]
        if new:
            bpy.data.batch_remove(new)
        raise


def soup_to_object(soup, name, collection, filename=None, check=True):
    """Create one mesh object from a polygon soup; nothing is left behind on failure.

    The face grouping becomes the integer face attribute ``shadow_map_face``, each
    material index a material slot (one material per index, named after it, with
    the index kept as the custom property ``htf_material_index``), the vertex
    radiosities the colour attribute ``radiosity``.

    Parameters
    ----------
    soup : htf.PolygonSoup
    name : str
    collection : bpy.types.Collection
    filename : str, optional
        The soup's file, named in errors (default: `name`).
    check : bool
        Run :func:`check_importable` first (False: the caller has).

    Returns
    -------
    bpy.types.Object

    Raises
    ------
    htf.HTFError
        Something Blender cannot hold (:func:`check_importable`), or a mesh that
        Blender's validation changes.
    """
    filename = filename or name
    if check:
        check_importable(soup, filename)
    with removing_new_data():
        mesh = bpy.data.meshes.new(name)
        points = np.asarray(soup.points, dtype=np.float64)
        offsets = np.asarray(soup.poly_offsets, dtype=np.int64)
        indices = np.asarray(soup.poly_indices, dtype=np.int64)
        n_polys = len(offsets) - 1
        mesh.vertices.add(len(points))
        mesh.vertices.foreach_set("co", points.astype(np.float32).ravel())
        mesh.loops.add(len(indices))
        mesh.loops.foreach_set("vertex_index", indices.astype(np.int32))
        mesh.polygons.add(n_polys)
        mesh.polygons.foreach_set("loop_start", offsets[:-1].astype(np.int32))
        mesh.polygons.foreach_set("loop_total", np.diff(offsets).astype(np.int32))

        face_material = np.asarray(soup.face_material, dtype=np.int64)
        poly_face = np.asarray(soup.poly_face, dtype=np.int64)
        numbers, slot_of_face = np.unique(face_material, return_inverse=True)
        for number in numbers.tolist():
            mat = bpy.data.materials.new(f"HTF material {number}")
            mat[MATERIAL_INDEX_KEY] = number
            mesh.materials.append(mat)
        mesh.polygons.foreach_set("material_index", slot_of_face[poly_face].astype(np.int32))

        faces = mesh.attributes.new(FACE_ATTRIBUTE, 'INT', 'FACE')
        faces.data.foreach_set("value", poly_face.astype(np.int32))
        colors = mesh.color_attributes.new(RADIOSITY_ATTRIBUTE, 'FLOAT_COLOR', 'POINT')
        rgba = np.ones((len(points), 4), dtype=np.float32)
        rgba[:, :3] = soup.radiosity
        colors.data.foreach_set("color", rgba.ravel())
        mesh.update(calc_edges=True)
        if mesh.validate(verbose=False):
            raise htf.HTFError(filename, None, "the polygons do not form a valid Blender "
                                               "mesh (Blender's validation changed it)")

        obj = bpy.data.objects.new(name, mesh)
        collection.objects.link(obj)
        return obj
