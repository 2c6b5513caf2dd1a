"""The bridge between Blender meshes and the core's numpy arrays.

Mesh arrays and attributes (faces, radiosity colours, UV maps, the layout
record kept on each mesh), the objects a bake works on and the bake's scene
collection (:func:`collect_scene`). Every transfer is a bulk ``foreach_get`` /
``foreach_set``; nothing here loops over vertices or polygons in Python. Core
code never sees a Blender object. HTF/HPF files: :mod:`.htf_io`.
"""

import hashlib
import json
import math

import numpy as np

from .images import image_pixels
from ..core import instances as core_instances
from ..core import layout as layout_mod

FACE_ATTRIBUTE = "shadow_map_face"
RADIOSITY_ATTRIBUTE = "radiosity"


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


# ---------------------------------------------------------------- shadow-map layout

CLUSTER_COLOR_ATTRIBUTE = "shadow_map_cluster"
UV_MAP = "ShadowMap"
#: The UVs of the other side's map (faces baked on both sides: `core/two_sided.py`);
#: the display reads it where Eevee's *Backfacing* is 1.
BACK_UV_MAP = "ShadowMapBack"
LAYOUT_KEY = "shadow_maps_layout"


#: object types that get maps: meshes, and curves and texts (their rendered mesh,
#: shown through a display helper: addon/display_mesh.py). Surfaces and metaballs
#: take no modifier in Blender, so they cannot show maps: they only occlude and emit.
BAKEABLE = ('MESH', 'CURVE', 'FONT')


def target_objects(context, scope, bakeable=False):
    """Objects the operators work on: ``'SELECTED'`` or ``'ALL'`` visible ones; mesh
    objects, or with ``bakeable`` every type that gets maps (:data:`BAKEABLE`)."""
    candidates = scope_candidates(context, scope)
    kinds = BAKEABLE if bakeable else ('MESH',)
    return [o for o in candidates if o.type in kinds]


def scope_candidates(context, scope):
    """The ``'SELECTED'`` or ``'ALL'`` visible objects, of every type."""
    if scope == 'SELECTED':
        return list(context.selected_objects)
    return [o for o in context.scene.objects if o.visible_get()]


def needs_helper(original, mesh):
    """True when ``original``'s maps go on a display helper (addon/display_mesh.py):
    its modifiers change the topology, it is a curve or text (no mesh of its own),
    or its mesh is shared with other objects (linked duplicates: each object its own
    UVs and light)."""
    if original.type != 'MESH':
        return True
    data = original.data
    return data.users - int(data.use_fake_user) > 1 or not same_topology(data, mesh)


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


def geometry_digest(points, offsets, indices):
    """SHA-256 (hex) of world-space polygons as :func:`mesh_arrays` gives them: what
    a bake's maps were made for (the evaluated mesh: modifiers, transform)."""
    digest = hashlib.sha256()
    for array in (points, offsets, indices):
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def layout_mesh(obj):
    """The mesh that holds ``obj``'s ``ShadowMap`` UVs, faces and layout record: its
    display helper's when its modifiers change the topology (addon/display_mesh.py),
    else its own."""
    from . import display_mesh          # lazy: it needs bpy, this module loads without
    helper = display_mesh.helper_of(obj)
    return helper.data if helper is not None else obj.data


def layout_of(obj):
    """The layout record (dict) of ``obj``'s last layout, or None (none, or not one)."""
    text = layout_mesh(obj).get(LAYOUT_KEY)
    if not text or not isinstance(text, str):
        return None
    try:
        record = json.loads(text)
    except ValueError:
        return None
    return record if isinstance(record, dict) else None


def evaluated_digest(obj, depsgraph):
    """:func:`geometry_digest` of ``obj`` as the depsgraph evaluates it now (None: it
    has no evaluated mesh)."""
    with evaluated_mesh(obj, depsgraph) as (mesh, matrix):
        if mesh is None:
            return None
        return geometry_digest(*mesh_arrays(mesh, matrix)[:3])


class evaluated_mesh:
    """``with evaluated_mesh(obj, depsgraph) as (mesh, matrix)``: the mesh Cycles
    renders for ``obj`` (a mesh object's evaluated mesh; a curve's or text's
    ``to_mesh()``, freed on exit), or (None, None)."""

    def __init__(self, obj, depsgraph):
        self.evaluated = obj.evaluated_get(depsgraph)
        self.temporary = False

    def __enter__(self):
        ev = self.evaluated
        if ev.type == 'MESH':
            return ev.data, ev.matrix_world
        if ev.type not in MESH_LIKE:
            return None, None
        self.temporary = True
        mesh = ev.to_mesh()
        return (mesh if mesh is not None and len(mesh.polygons) else None), ev.matrix_world

    def __exit__(self, *exc):
        if self.temporary:
            self.evaluated.to_mesh_clear()
        return False


#: object name -> (record digest, stale): cleared on every geometry or transform update
_STALE = {}


def forget_stale(scene=None, depsgraph=None):
    """Drop the cached staleness (a ``depsgraph_update_post`` handler)."""
    if depsgraph is None or any(u.is_updated_geometry or u.is_updated_transform
                                for u in depsgraph.updates):
        _STALE.clear()


def is_stale(obj, depsgraph, cached=False):
    """True when ``obj``'s evaluated mesh (mesh, modifiers, transform) is not the one
    its stored layout was made for: its maps no longer fit it. False without a record
    or with one of an earlier version (no geometry digest). ``cached``: reuse the
    answer until the next geometry or transform update (the panel; needs the
    :func:`forget_stale` handler registered)."""
    record = layout_of(obj)
    stored = record.get("geometry") if record else None
    if not isinstance(stored, str):
        return False
    hit = _STALE.get(obj.name) if cached else None
    if hit is not None and hit[0] == stored:
        return hit[1]
    stale = evaluated_digest(obj, depsgraph) != stored
    _STALE[obj.name] = (stored, stale)
    return stale


def remove_layout_data(mesh):
    """Remove what a layout wrote on a mesh (``ShadowMap`` UVs, faces, cluster colours,
    the layout record). Returns True if anything was there."""
    changed = False
    for name in (UV_MAP, BACK_UV_MAP):
        layer = mesh.uv_layers.get(name)
        if layer is not None:
            mesh.uv_layers.remove(layer)
            changed = True
    attribute = mesh.attributes.get(FACE_ATTRIBUTE)
    if attribute is not None:
        mesh.attributes.remove(attribute)
        changed = True
    colors = mesh.color_attributes.get(CLUSTER_COLOR_ATTRIBUTE)
    if colors is not None:
        mesh.color_attributes.remove(colors)
        changed = True
    if LAYOUT_KEY in mesh.keys():
        del mesh[LAYOUT_KEY]
        changed = True
    if changed:
        mesh.update()
    return changed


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
    per object into the merged loops, ``digests`` per object (of its polygons and
    faces), ``geometries`` per object (:func:`geometry_digest`).
    """
    points, sizes, indices, faces, face_object, face_texel_size = [], [], [], [], [], []
    loop_ranges, digests, geometries, poly_start = [], [], [], [0]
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
        geometries.append(geometry_digest(p, o, i))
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
                digests=digests, geometries=geometries, n_faces=n_faces)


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


def _raw_arrays(mesh):
    """(co (P*3,) float32 local, corner_vert (L,) int32, loop_start (M,) int32) of a mesh."""
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    corner_vert = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    loop_start = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", loop_start)
    return co, corner_vert, loop_start


def same_topology(original, evaluated):
    """True when an evaluated mesh has the original's polygons and loops (deform only)."""
    return (len(original.polygons) == len(evaluated.polygons)
            and len(original.loops) == len(evaluated.loops))


#: ``persistent_id[1]`` of an object's own geometry emitted as an instance of itself
_OWN_GEOMETRY = 0x7fffffff


def _own_mesh(instance):
    """True for the rendered mesh of a curve, text, surface or metaball, which the
    depsgraph gives as a mesh instance of the object itself."""
    if not instance.is_instance or instance.parent is None or instance.object.type != 'MESH':
        return False
    original = instance.object.original
    return (original.type != 'MESH' and instance.parent.original == original
            and instance.persistent_id[1] == _OWN_GEOMETRY)


def target_instancers(context, scope):
    """Empties whose collection instances get maps: the ``'SELECTED'`` or ``'ALL'``
    visible objects that instance a collection (core/instances.py)."""
    return [o for o in scope_candidates(context, scope) if o.type == 'EMPTY' and o.instance_type == 'COLLECTION'
            and o.instance_collection is not None and not o.hide_render]


def instanced_prototypes(objects):
    """The objects whose instances the empties among ``objects`` had baked (their
    ``INSTANCER_KEY`` collection's objects), without repeats."""
    out = {}
    for empty in objects:
        collection = empty.get(INSTANCER_KEY) if empty.type == 'EMPTY' else None
        if collection is None or not isinstance(collection, bpy_collection()):
            continue
        for obj in collection.all_objects:
            if obj.type in BAKEABLE:
                out[obj.name] = obj
    return list(out.values())


def bpy_collection():
    import bpy
    return bpy.types.Collection


#: on an instancing empty: the collection its instances were baked for
INSTANCER_KEY = "shadow_maps_instancer"


def _instance_blocks(entries, warnings):
    """Group the baked instances' entries into blocks, one per instanced collection:
    a list of dicts ``collection``, ``empties`` (N), ``objects`` (Pb, the prototypes),
    ``entry`` (N, Pb) int index into ``entries``, ``matrices`` (N, 4, 4) each
    instance's transform relative to the first. An empty whose instances cannot be
    a moved copy of the first (nested instances, shear, non-uniform scale or mirror
    against the first) is left out, warned."""
    by_collection = {}
    for j, e in enumerate(entries):
        c = e["empty"].instance_collection
        by_collection.setdefault(c.name, (c, {}))[1].setdefault(
            e["empty"].name, []).append(j)
    blocks = []
    for name in sorted(by_collection):
        collection, per_empty = by_collection[name]
        names = sorted(per_empty)
        objects = sorted({entries[j]["object"].name for js in per_empty.values() for j in js})
        rows, empties, matrices, left = [], [], [], []
        for en in names:
            js = per_empty[en]
            got = {entries[j]["object"].name: j for j in js}
            if len(got) != len(js) or sorted(got) != objects:
                left.append(en)
                continue
            row = [got[o] for o in objects]
            m = entries[row[0]]["matrix"]
            if rows:
                ref = entries[rows[0][0]]["matrix"]
                rel = m @ np.linalg.inv(ref)
                ok = core_instances.similarity(rel) is not None and all(
                    np.allclose(entries[j]["matrix"] @ np.linalg.inv(entries[r]["matrix"]),
                                rel, atol=1e-6)
                    for j, r in zip(row, rows[0]))
                if not ok:
                    left.append(en)
                    continue
            else:
                rel = np.eye(4)
            rows.append(row)
            empties.append(entries[row[0]]["empty"])
            matrices.append(rel)
        if left:
            warnings.append(f"collection '{name}': the instances made by "
                            f"{', '.join(repr(n) for n in left)} are not baked (nested "
                            "instances, or a shear, non-uniform scale or mirror against "
                            f"'{names[0] if not rows else empties[0].name}'); they cast shadows")
        if rows:
            blocks.append(dict(collection=collection, empties=empties,
                               objects=[entries[j]["object"] for j in rows[0]],
                               entry=np.array(rows, np.int64),
                               matrices=np.array(matrices, np.float64)))
    return blocks


def collect_scene(depsgraph, receivers, material_reader, instancers=()):
    """All renderable geometry of the evaluated scene, as arrays for a bake.

    Parameters
    ----------
    depsgraph : bpy.types.Depsgraph
        Evaluated view layer: modifiers, instances, hidden and excluded objects respected
        (objects disabled for rendering are left out).
    receivers : list of bpy.types.Object
        Original objects that get maps (:data:`BAKEABLE`); their instances
        (collection, Geometry Nodes) occlude and emit, with a warning.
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
        None, ``material`` slot index per polygon, ``evaluated`` None when the
        modifiers keep the original's polygons and corners, else the evaluated mesh's
        :func:`_raw_arrays` for its display helper), ``warnings`` list of str;
        ``tri_instance`` (T,) int64 index into ``instances`` (-1: none),
        ``tri_lightgroup`` (T,) object array of str, its object's light group,
        ``instances`` list of dicts (``empty``, ``object`` the prototype, ``matrix``
        (4, 4), ``points``, ``offsets``, ``indices``, ``faces``, ``material``,
        ``evaluated``: as a receiver's) of the collection instances of ``instancers``
        (empties) that get maps, ``blocks`` (:func:`_instance_blocks`).

    Raises
    ------
    ValueError
        A receiver is missing from the evaluated scene.
    """
    receiver_index = {obj.name: k for k, obj in enumerate(receivers)}
    receiver_mesh = [None] * len(receivers)
    parts = []
    textures, texture_index = [], {}
    warnings = []
    # Curves, texts, surfaces and metaballs come twice: their own entry, and their
    # rendered mesh as an instance of themselves (Blender 4.x): the mesh is used.
    shown_by_mesh = set()
    for instance in depsgraph.object_instances:
        if _own_mesh(instance):
            shown_by_mesh.add(instance.object.original.name)
    unbaked, occluding = {}, set()
    instancer_names = {e.name for e in instancers}
    entries, shown_itself = [], set()
    for instance in depsgraph.object_instances:
        ob = instance.object
        if ob.type not in MESH_LIKE or ob.original.hide_render:
            continue
        original = ob.original
        if ob.type != 'MESH' and original.name in shown_by_mesh:
            continue
        own = not instance.is_instance or _own_mesh(instance)
        is_receiver = own and original.name in receiver_index
        if own:
            shown_itself.add(original.name)
        entry = None
        if not own:
            parent = instance.parent.original if instance.parent is not None else None
            what = (f"collection instance '{parent.name}'" if parent is not None
                    and parent.instance_type == 'COLLECTION' else
                    f"instances made by '{parent.name}'" if parent is not None else "instances")
            if (parent is not None and parent.name in instancer_names and ob.type == 'MESH'
                    and original.type == 'MESH'
                    and original.name not in receiver_index
                    and original.name in parent.instance_collection.all_objects):
                entry = dict(empty=parent, object=original, what=what)
            elif original.name in receiver_index:
                unbaked.setdefault(original.name, set()).add(what)
            else:
                occluding.add(what)       # "collection instance 'E'" / "instances made by 'E'"
        if ob.type == 'MESH':
            mesh = ob.data
        else:
            mesh = ob.to_mesh()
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
                    texture_index[image.name] = len(textures)
                    textures.append(image_pixels(image))
                sel = tri_slot == k
                tex[sel] = texture_index[image.name]
                albedo[sel] = s.get("albedo_factor", 1.0)
                tri_uv[sel] = uv[loops[sel]]
            for s in surfaces:
                if s.get("warning"):
                    warnings.append(s["warning"])
            k = receiver_index[original.name] if is_receiver else -1
            if entry is not None:
                entry.update(matrix=matrix, points=points, offsets=offsets, indices=indices,
                             faces=face_attribute(mesh), material=slot,
                             evaluated=_raw_arrays(mesh), part=len(parts))
                entries.append(entry)
            if is_receiver:
                entry = dict(points=points, offsets=offsets, indices=indices,
                             faces=face_attribute(mesh), material=slot, evaluated=None)
                if needs_helper(original, mesh):
                    # the maps follow the evaluated mesh (a display helper holds its
                    # UVs, addon/display_mesh.py); faces propagated from the original
                    # (Array copies, Mirror halves) are not faces of it: cluster anew
                    # (a shared mesh's faces are kept: its polygons are the same)
                    if original.type != 'MESH' or not same_topology(original.data, mesh):
                        entry["faces"] = None
                    entry["evaluated"] = _raw_arrays(mesh)
                receiver_mesh[k] = entry
            parts.append(dict(triangles=tris, albedo=albedo, emission=emission, texture=tex,
                              uv=tri_uv, receiver=np.full(len(tris), k, np.int64),
                              polygon=poly, normals=tri_normals,
                              instance=np.full(len(tris), -1, np.int64),
                              lightgroup=np.full(len(tris), getattr(original, "lightgroup",
                                                                    ""), object)))
        finally:
            if ob.type != 'MESH':
                ob.to_mesh_clear()
    # an object also shown in the scene itself keeps its own display: not a prototype
    itself = sorted({e["object"].name for e in entries if e["object"].name in shown_itself})
    if itself:
        warnings.append(f"{', '.join(repr(n) for n in itself)}: shown in the scene itself "
                        "and in collection instances; the instances are not baked (they "
                        "would change its own display): they cast shadows")
        entries = [e for e in entries if e["object"].name not in shown_itself]
    blocks = _instance_blocks(entries, warnings)
    kept = np.zeros(len(entries), bool)
    for block in blocks:
        kept[block["entry"].ravel()] = True
    for j, e in enumerate(entries):
        if kept[j]:
            parts[e["part"]]["instance"][:] = j
        else:
            occluding.add(e["what"])
    for name, whats in unbaked.items():
        warnings.append(f"'{name}': its {', '.join(sorted(whats))} are not baked (they "
                        "share its mesh and material slots): they cast shadows, but show the "
                        "light baked for it, not their own")
    if occluding:
        warnings.append("not baked (instances get no maps yet; they cast shadows and show "
                        "live lighting): " + ", ".join(sorted(occluding)))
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
                tri_instance=cat("instance", (0,), np.int64), instances=entries,
                tri_lightgroup=cat("lightgroup", (0,), object),
                blocks=blocks,
                warnings=list(dict.fromkeys(warnings)))


def object_texel_size(obj):
    """The object's texel-size override in metres, or None.

    Reads ``obj.shadow_maps`` only when the object has it: accessing the pointer
    property creates the settings on the object, and a bake must not leave that.
    """
    if "shadow_maps" not in obj.keys():
        return None
    return obj.shadow_maps.texel_size or None


def targets_problem(context, bakeable=False):
    """Why the object operators have nothing to work on now (a poll message), or None.
    ``bakeable``: curves and texts count (bake, clear)."""
    scope = context.scene.shadow_maps.objects
    if not target_objects(context, scope, bakeable):
        what = "mesh, curve or text object" if bakeable else "mesh object"
        return (f"Select a {what}" if scope == 'SELECTED'
                else f"The scene has no visible {what}")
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
        "geometry": inputs["geometries"][k],
    }


def build_layout(objects, settings, arrays=None):
    """Views, atlas and UVs of the objects' maps with the scene settings; writes nothing.

    ``arrays`` as in :func:`layout_inputs`. Small faces join their neighbours' charts
    (``settings.chart_angle``, 0: off); the inputs dict then holds the faces used
    (``face``, ``face_object``, ``face_texel_size``, ``n_faces``, and per object
    ``object_faces``). Returns (core ``Layout``, the inputs dict).
    """
    inputs = layout_inputs(objects, object_texel_size, arrays=arrays)
    group = inputs["face_object"] if settings.atlas_scope == 'OBJECT' else None
    result = layout_mod.build_layout(
        inputs["points"], inputs["offsets"], inputs["indices"], inputs["face"],
        settings.texel_size, max_resolution=settings.max_resolution, margin=settings.margin,
        atlas_size=settings.atlas_size, face_texel_size=inputs["face_texel_size"],
        face_group=group, n_faces=inputs["n_faces"], chart_angle=math.degrees(settings.chart_angle),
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
