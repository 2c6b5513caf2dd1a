"""The bridge between Blender meshes and the core's numpy arrays.

Mesh arrays and attributes (faces, radiosity colours, UV maps), an object's
evaluated mesh, and the objects the operators work on. Every transfer is a
bulk ``foreach_get`` / ``foreach_set``; nothing here loops over vertices or
polygons in Python. Core code never sees a Blender object. Beside it: the
layout kept on each mesh (:mod:`.mesh_layout`), the scene a bake reads
(:mod:`.bake_scene`), HTF/HPF files (:mod:`.htf_io`).
"""

import hashlib

import numpy as np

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


# ---------------------------------------------------------------- attributes, targets

CLUSTER_COLOR_ATTRIBUTE = "shadow_map_cluster"
UV_MAP = "ShadowMap"
#: The UVs of the other side's map (faces baked on both sides: `core/two_sided.py`);
#: the display reads it where Eevee's *Backfacing* is 1.
BACK_UV_MAP = "ShadowMapBack"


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


MESH_LIKE = {'MESH', 'CURVE', 'SURFACE', 'FONT', 'META'}


def same_topology(original, evaluated):
    """True when an evaluated mesh has the original's polygons and loops (deform only)."""
    return (len(original.polygons) == len(evaluated.polygons)
            and len(original.loops) == len(evaluated.loops))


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

