"""The bridge between Blender data and the core's numpy arrays.

Every transfer is a bulk ``foreach_get`` / ``foreach_set``; nothing here loops
over vertices or polygons in Python. Core code never sees a Blender object.
"""

import contextlib

import bpy
import numpy as np

from ..core import htf

FACE_ATTRIBUTE = "shadow_map_face"
RADIOSITY_ATTRIBUTE = "radiosity"
MATERIAL_INDEX_KEY = "htf_material_index"


# ---------------------------------------------------------------- Blender -> arrays

def mesh_arrays(mesh, matrix=None):
    """Vertices and polygons of a mesh datablock.

    Parameters
    ----------
    mesh : bpy.types.Mesh
    matrix : mathutils.Matrix or None
        4×4 transform applied to the points (world space); polygons whose
        winding a negative-determinant matrix would flip are reversed.

    Returns
    -------
    points : (P, 3) float64
    poly_offsets : (M+1,) int64
        Polygon ``m`` uses ``poly_indices[poly_offsets[m]:poly_offsets[m+1]]``.
    poly_indices : (L,) int64
    poly_material : (M,) int64
        Material slot index per polygon.
    """
    n_points, n_loops, n_polys = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
    points = np.empty(n_points * 3, dtype=np.float64)
    mesh.vertices.foreach_get("co", points)
    points = points.reshape(-1, 3)
    loops = np.empty(n_loops, dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    starts = np.empty(n_polys, dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    totals = np.empty(n_polys, dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", totals)
    material = np.empty(n_polys, dtype=np.int32)
    mesh.polygons.foreach_get("material_index", material)

    # Polygons are stored in loop order in every Blender 4.x / 5.x mesh.
    order = np.argsort(starts, kind="stable")
    if not np.array_equal(order, np.arange(n_polys)):
        raise ValueError(f"mesh '{mesh.name}': polygons are not in loop order")
    offsets = np.zeros(n_polys + 1, dtype=np.int64)
    np.cumsum(totals, out=offsets[1:])
    indices = loops.astype(np.int64)

    if matrix is not None:
        m = np.array(matrix, dtype=np.float64)
        points = points @ m[:3, :3].T + m[:3, 3]
        if np.linalg.det(m[:3, :3]) < 0.0:
            indices = reverse_polygons(offsets, indices)
    return points, offsets, indices, material.astype(np.int64)


def reverse_polygons(offsets, indices):
    """Reverse the vertex order of every polygon of a CSR polygon list.

    Parameters
    ----------
    offsets : (M+1,) int64
    indices : (L,) int64

    Returns
    -------
    (L,) int64
    """
    sizes = np.diff(offsets)
    poly = np.repeat(np.arange(len(sizes)), sizes)
    position = np.arange(len(indices)) - offsets[poly]
    return indices[offsets[poly] + sizes[poly] - 1 - position]


def face_attribute(mesh):
    """The ``shadow_map_face`` index per polygon, or None. (M,) int64."""
    attribute = mesh.attributes.get(FACE_ATTRIBUTE)
    if attribute is None or attribute.domain != 'FACE' or attribute.data_type != 'INT':
        return None
    values = np.empty(len(mesh.polygons), dtype=np.int32)
    attribute.data.foreach_get("value", values)
    return values.astype(np.int64)


def point_colors(mesh, name=RADIOSITY_ATTRIBUTE):
    """RGB of a point-domain colour attribute, or None. (P, 3) float64."""
    attribute = mesh.color_attributes.get(name)
    if attribute is None:
        return None
    n = len(attribute.data)
    rgba = np.empty(n * 4, dtype=np.float32)
    attribute.data.foreach_get("color", rgba)
    rgba = rgba.reshape(-1, 4)[:, :3].astype(np.float64)
    if attribute.domain == 'POINT':
        return rgba
    # Corner domain: one value per loop; take each vertex's last corner.
    loops = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    out = np.zeros((len(mesh.vertices), 3))
    out[loops] = rgba
    return out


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
                    number = mat.get(MATERIAL_INDEX_KEY) if mat is not None else None
                    material_numbers.append(int(number) if number is not None
                                            else len(materials))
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

# Limits of what a Blender mesh holds (checked before anything is created).
MAX_MATERIALS = 32767            # material slots of one mesh (Blender's MAXMAT, a short)
MAX_MATERIAL_INDEX = 2 ** 31 - 1  # an int custom property is a C int
MAX_COUNT = 2 ** 31 - 1          # vertices, corners, polygons: int32 indices
FLOAT32_MAX = float(np.finfo(np.float32).max)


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


# ---------------------------------------------------------------- shadow-map layout

CLUSTER_COLOR_ATTRIBUTE = "shadow_map_cluster"
UV_MAP = "ShadowMap"
LAYOUT_KEY = "shadow_maps_layout"


def target_objects(context, scope):
    """Mesh objects the operators work on: ``'SELECTED'`` or ``'ALL'`` visible ones."""
    if scope == 'SELECTED':
        candidates = context.selected_objects
    else:
        candidates = [o for o in context.scene.objects if o.visible_get()]
    return [o for o in candidates if o.type == 'MESH']


def write_face_attribute(mesh, face, name=FACE_ATTRIBUTE):
    """Store an integer per polygon as a FACE attribute. face: (M,) int."""
    attribute = mesh.attributes.get(name)
    if attribute is not None and (attribute.domain != 'FACE' or attribute.data_type != 'INT'):
        mesh.attributes.remove(attribute)
        attribute = None
    if attribute is None:
        attribute = mesh.attributes.new(name, 'INT', 'FACE')
    attribute.data.foreach_set("value", np.asarray(face, np.int32))


def write_cluster_colors(mesh, face, seed=0):
    """Paint each face a random colour (corner-domain colour attribute), made active.

    face : (M,) int, face index per polygon.
    """
    face = np.asarray(face, np.int64)
    rng = np.random.default_rng(seed)
    palette = rng.uniform(0.15, 1.0, size=(int(face.max(initial=-1)) + 1, 4)).astype(np.float32)
    palette[:, 3] = 1.0
    totals = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", totals)
    colors = palette[np.repeat(face, totals)] if len(face) else np.zeros((0, 4), np.float32)
    attribute = mesh.color_attributes.get(CLUSTER_COLOR_ATTRIBUTE)
    if attribute is not None:
        mesh.color_attributes.remove(attribute)
    attribute = mesh.color_attributes.new(CLUSTER_COLOR_ATTRIBUTE, 'BYTE_COLOR', 'CORNER')
    attribute.data.foreach_set("color", colors.ravel())
    mesh.color_attributes.active_color = attribute


def write_uv_map(mesh, loop_uv, name=UV_MAP):
    """Create or overwrite a UV map. loop_uv: (L, 2) float."""
    layer = mesh.uv_layers.get(name) or mesh.uv_layers.new(name=name, do_init=False)
    if layer is None:
        raise ValueError(f"mesh '{mesh.name}': no room for another UV map")
    layer.data.foreach_set("uv", np.asarray(loop_uv, np.float32).ravel())
    return layer


def layout_inputs(objects, face_texel=None, arrays=None):
    """Merge objects' polygons (world space) with their faces for one layout.

    Parameters
    ----------
    objects : list of bpy.types.Object
        Mesh objects that carry ``shadow_map_face``.
    face_texel : callable(obj) -> float or None
        Per-object texel size override (None or 0: the scene's).
    arrays : list of (points, offsets, indices, faces), optional
        The objects' polygons and faces when already at hand (e.g. evaluated
        meshes); default read from each object's mesh.

    Returns
    -------
    dict with ``points`` (P,3), ``offsets`` (M+1,), ``indices`` (L,), ``face`` (M,)
    global face ids, ``face_object`` (F,) object index per face,
    ``face_texel_size`` (F,) (nan = default), ``poly_start`` (K+1,) first merged polygon of
    each object, ``loop_ranges`` list of (start, stop)
    per object into the merged loops, ``digests`` per object.
    """
    import hashlib
    points, sizes, indices, faces, face_object, face_texel_size = [], [], [], [], [], []
    loop_ranges, digests, poly_start = [], [], [0]
    n_points = n_faces = n_loops = 0
    for k, obj in enumerate(objects):
        if arrays is not None:
            p, o, i, f = arrays[k]
        else:
            p, o, i, _ = mesh_arrays(obj.data, obj.matrix_world)
            f = face_attribute(obj.data)
        if f is None:
            raise ValueError(f"'{obj.name}' has no '{FACE_ATTRIBUTE}' attribute: cluster it first")
        _, f = np.unique(f, return_inverse=True)     # compact face ids 0..F_k-1
        count = int(f.max()) + 1 if len(f) else 0
        points.append(p)
        sizes.append(np.diff(o))
        indices.append(i + n_points)
        faces.append(f + n_faces)
        face_object.append(np.full(count, k, np.int64))
        override = face_texel(obj) if face_texel else None
        face_texel_size.append(np.full(count, override if override else np.nan))
        loop_ranges.append((n_loops, n_loops + len(i)))
        poly_start.append(poly_start[-1] + len(o) - 1)
        digest = hashlib.sha256()
        for array in (p, o, i, f):
            digest.update(np.ascontiguousarray(array).tobytes())
        digests.append(digest.hexdigest())
        n_points += len(p)
        n_faces += count
        n_loops += len(i)
    sizes = np.concatenate(sizes) if sizes else np.zeros(0, np.int64)
    offsets = np.zeros(len(sizes) + 1, np.int64)
    np.cumsum(sizes, out=offsets[1:])
    cat = (lambda a, shape: np.concatenate(a) if a else np.zeros(shape))
    return dict(points=cat(points, (0, 3)), offsets=offsets,
                indices=cat(indices, 0).astype(np.int64), face=cat(faces, 0).astype(np.int64),
                face_object=cat(face_object, 0).astype(np.int64),
                face_texel_size=cat(face_texel_size, 0), loop_ranges=loop_ranges,
                poly_start=np.array(poly_start, np.int64),
                digests=digests, n_faces=n_faces)


# ---------------------------------------------------------------- the scene for a bake

MESH_LIKE = {'MESH', 'CURVE', 'SURFACE', 'FONT', 'META'}


def _loop_triangles(mesh):
    """Loop triangles of a mesh: (T,3) loop indices, (T,3) vertices, (T,) polygon."""
    n = len(mesh.loop_triangles)
    loops = np.empty(n * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", loops)
    verts = np.empty(n * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", verts)
    poly = np.empty(n, np.int32)
    mesh.loop_triangles.foreach_get("polygon_index", poly)
    return loops.reshape(-1, 3), verts.reshape(-1, 3), poly.astype(np.int64)


def _uv_layer(mesh, name):
    """(L, 2) float64 UVs of the named layer ('' = active render layer), or None."""
    layer = mesh.uv_layers.get(name) if name else None
    if layer is None and not name:
        layer = next((u for u in mesh.uv_layers if u.active_render), None)
    if layer is None:
        return None
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    layer.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2).astype(np.float64)


def _corner_normals(mesh, matrix):
    """(L, 3) world-space unit shading normals of a mesh's corners (smooth shading,
    sharp edges and custom normals as Blender renders them), or None when every
    polygon is flat (the triangles' own normals are those)."""
    n = len(mesh.polygons)
    smooth = np.empty(n, bool)
    mesh.polygons.foreach_get("use_smooth", smooth)
    if not smooth.any() and not mesh.has_custom_normals:
        return None
    corner = getattr(mesh, "corner_normals", None)
    if corner is None or len(corner) != len(mesh.loops):
        return None
    out = np.empty(len(mesh.loops) * 3, np.float32)
    corner.foreach_get("vector", out)
    out = out.reshape(-1, 3).astype(np.float64)
    out = out @ np.linalg.inv(matrix[:3, :3])          # rows: n' = M^-T n
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)


def same_topology(original, evaluated):
    """True when an evaluated mesh has the original's polygons and loops (deform only)."""
    return (len(original.polygons) == len(evaluated.polygons)
            and len(original.loops) == len(evaluated.loops))


def collect_scene(depsgraph, receivers, material_reader):
    """All renderable geometry of the evaluated scene, as arrays for a bake.

    Parameters
    ----------
    depsgraph : bpy.types.Depsgraph
        Evaluated view layer: modifiers, instances, hidden and excluded objects respected
        (objects disabled for rendering are left out).
    receivers : list of bpy.types.Object
        Original mesh objects that get maps. Each must not be instanced.
    material_reader : callable(obj) -> list of surface dicts per material slot
        (``materials.surface_of`` of the user's material of every slot).

    Returns
    -------
    dict with
        ``triangles`` (T,3,3) float64 world, ``tri_albedo`` (T,3), ``tri_emission`` (T,3),
        ``tri_normals`` (T,3,3) world shading normals per corner (None when every
        object is flat shaded),
        ``tri_texture`` (T,) int64 (-1 none), ``tri_uv`` (T,3,2), ``textures`` list of
        (h,w,3) float32, ``tri_receiver`` (T,) int64 index into ``receivers`` (-1 for
        other geometry), ``tri_polygon`` (T,) int64 polygon of its mesh,
        ``receiver_mesh`` list of dicts (``points``, ``offsets``, ``indices`` world-space
        polygons of the receiver's evaluated mesh, ``faces`` its ``shadow_map_face`` or
        None, ``material`` slot index per polygon), ``warnings`` list of str.

    Raises
    ------
    ValueError
        A receiver is missing from the evaluated scene, or its modifiers change its
        topology (its maps' UVs live on the original mesh's corners).
    """
    receiver_index = {obj.name: k for k, obj in enumerate(receivers)}
    receiver_mesh = [None] * len(receivers)
    parts = []
    textures, texture_index = [], {}
    warnings, topology = [], []
    for instance in depsgraph.object_instances:
        ob = instance.object
        if ob.type not in MESH_LIKE or ob.original.hide_render:
            continue
        original = ob.original
        is_receiver = (not instance.is_instance) and original.name in receiver_index
        mesh = ob.data if ob.type == 'MESH' else ob.to_mesh()
        try:
            if mesh is None or not len(mesh.polygons):
                continue
            matrix = np.array(instance.matrix_world, np.float64)
            points, offsets, indices, slot = mesh_arrays(mesh, instance.matrix_world)
            loops, verts, poly = _loop_triangles(mesh)
            if np.linalg.det(matrix[:3, :3]) < 0.0:
                loops, verts = loops[:, ::-1], verts[:, ::-1]
            tris = points[verts]
            normals = _corner_normals(mesh, matrix)
            tri_normals = None if normals is None else normals[loops]
            surfaces = material_reader(original)
            slot = np.clip(slot, 0, len(surfaces) - 1)
            tri_slot = slot[poly]
            albedo = np.array([s["albedo"] for s in surfaces], np.float64)[tri_slot]
            emission = np.array([s["emission"] for s in surfaces], np.float64)[tri_slot]
            tex = np.full(len(tris), -1, np.int64)
            tri_uv = np.zeros((len(tris), 3, 2))
            for k, s in enumerate(surfaces):
                image = s.get("albedo_image")
                if image is None or not np.any(tri_slot == k):
                    continue
                uv = _uv_layer(mesh, s.get("uv_map", ""))
                if uv is None:
                    warnings.append(f"'{original.name}': no UV map for the image texture of "
                                    f"slot {k}; its mean colour is used")
                    continue
                if image.name not in texture_index:
                    from . import materials as materials_mod
                    texture_index[image.name] = len(textures)
                    textures.append(materials_mod.image_pixels(image))
                sel = tri_slot == k
                tex[sel] = texture_index[image.name]
                albedo[sel] = s.get("albedo_factor", 1.0)
                tri_uv[sel] = uv[loops[sel]]
            for s in surfaces:
                if s.get("warning"):
                    warnings.append(s["warning"])
            k = receiver_index[original.name] if is_receiver else -1
            if is_receiver:
                if not same_topology(original.data, mesh):
                    topology.append(original.name)
                receiver_mesh[k] = dict(points=points, offsets=offsets, indices=indices,
                                        faces=face_attribute(mesh), material=slot)
            parts.append(dict(triangles=tris, albedo=albedo, emission=emission, texture=tex,
                              uv=tri_uv, receiver=np.full(len(tris), k, np.int64),
                              polygon=poly, normals=tri_normals))
        finally:
            if ob.type != 'MESH':
                ob.to_mesh_clear()
    if topology:
        raise ValueError(f"modifiers change the topology of {', '.join(topology)} (e.g. "
                         "Subdivision): apply them, or disable them for the bake")
    missing = [obj.name for obj, m in zip(receivers, receiver_mesh) if m is None]
    if missing:
        raise ValueError("not in the evaluated scene (hidden, disabled for rendering or "
                         f"empty): {', '.join(missing)}")

    def cat(key, shape, dtype=np.float64):
        arrays = [p[key] for p in parts]
        return np.concatenate(arrays) if arrays else np.zeros(shape, dtype)
    smooth = any(p["normals"] is not None for p in parts)
    for p in parts:        # flat (or unreadable) ones: the triangles' own normals
        if p["normals"] is None and smooth:
            t = p["triangles"]
            g = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
            g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
            p["normals"] = np.repeat(g[:, None], 3, axis=1)
    return dict(triangles=cat("triangles", (0, 3, 3)), tri_albedo=cat("albedo", (0, 3)),
                tri_normals=cat("normals", (0, 3, 3)) if smooth else None,
                tri_emission=cat("emission", (0, 3)),
                tri_texture=cat("texture", (0,), np.int64), tri_uv=cat("uv", (0, 3, 2)),
                textures=textures, tri_receiver=cat("receiver", (0,), np.int64),
                tri_polygon=cat("polygon", (0,), np.int64), receiver_mesh=receiver_mesh,
                warnings=list(dict.fromkeys(warnings)))


def object_texel_size(obj):
    """The object's texel-size override in metres, or None.

    Reads ``obj.shadow_maps`` only when the object has it: accessing the pointer
    property creates the settings on the object, and a bake must not leave that.
    """
    if "shadow_maps" not in obj.keys():
        return None
    return obj.shadow_maps.texel_size or None


def targets_problem(context):
    """Why the object operators have nothing to work on now (a poll message), or None."""
    scope = context.scene.shadow_maps.objects
    if not target_objects(context, scope):
        return ("Select a mesh object" if scope == 'SELECTED'
                else "The scene has no visible mesh object")
    if context.mode != 'OBJECT':
        return "Switch to Object Mode"
    return None


def layout_record(result, inputs, k, settings):
    """JSON-able summary stored on object ``k`` (pages, texels, digest of its input)."""
    faces = np.flatnonzero(inputs["face_object"] == k)
    pages = np.unique(result.atlas.page[faces])
    return {
        "texel_size": settings.texel_size, "margin": settings.margin,
        "max_resolution": settings.max_resolution, "atlas_size": settings.atlas_size,
        "atlas_scope": settings.atlas_scope, "faces": int(len(faces)),
        "texels": int(np.prod(result.views.resolution[faces], axis=1).sum()),
        "pages": [[int(p), *map(int, result.atlas.page_sizes[p])] for p in pages],
        "digest": inputs["digests"][k],
    }


def build_layout(objects, settings, arrays=None):
    """Views, atlas and UVs of the objects' maps with the scene settings; writes nothing.

    ``arrays`` as in :func:`layout_inputs`. Small faces join their neighbours' charts
    (``settings.chart_angle``, 0: off); the inputs dict then holds the faces used
    (``face``, ``face_object``, ``face_texel_size``, ``n_faces``, and per object
    ``object_faces``). Returns (core ``Layout``, the inputs dict).
    """
    from ..core import layout as layout_mod
    inputs = layout_inputs(objects, object_texel_size, arrays=arrays)
    group = inputs["face_object"] if settings.atlas_scope == 'OBJECT' else None
    result = layout_mod.build_layout(
        inputs["points"], inputs["offsets"], inputs["indices"], inputs["face"],
        settings.texel_size, max_resolution=settings.max_resolution, margin=settings.margin,
        atlas_size=settings.atlas_size, face_texel_size=inputs["face_texel_size"],
        face_group=group, n_faces=inputs["n_faces"], chart_angle=settings.chart_angle,
        epsilon=settings.cluster_epsilon, face_object=inputs["face_object"])
    face = result.face
    poly_object = inputs["face_object"][inputs["face"]]
    F = int(face.max()) + 1 if len(face) else 0
    face_object = np.zeros(F, np.int64)
    face_object[face] = poly_object
    face_texel = np.full(F, np.nan)
    face_texel[face] = inputs["face_texel_size"][inputs["face"]]
    start = inputs["poly_start"]
    first = np.searchsorted(face_object, np.arange(len(objects)))
    inputs.update(face=face, face_object=face_object, face_texel_size=face_texel, n_faces=F,
                  object_faces=[face[start[k]:start[k + 1]] - first[k]
                                for k in range(len(objects))])
    return result, inputs
