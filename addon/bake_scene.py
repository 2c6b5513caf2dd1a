"""The scene a bake reads: :func:`collect_scene`.

Every object that occludes, emits or gets maps, through the depsgraph's
instances (linked duplicates, collection instances, curves' and texts' meshes):
their loop triangles, shading normals, materials' surfaces and UVs, lights and
emitters, as plain arrays for the core. Which empties' collection instances get
maps (:func:`target_instancers`) and their blocks (core/instances.py). The
bake's emitters and their light groups (:func:`bake_emitters`), the core's
input made of it all (:func:`receiver_faces`, :func:`bake_input`).
"""

import time

import numpy as np

from . import light_groups, scene_lights, world
from .images import image_pixels
from ..core import bake as core_bake
from ..core import instances as core_instances
from .scene_io import (BAKEABLE, MESH_LIKE, face_attribute, mesh_arrays, needs_helper,
                       same_topology, scope_candidates)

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


#: ``persistent_id[1]`` of an object's own geometry emitted as an instance of itself
_OWN_GEOMETRY = 0x7fffffff


def own_mesh(instance):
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
        if own_mesh(instance):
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
        own = not instance.is_instance or own_mesh(instance)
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


def bake_emitters(depsgraph, scene, data, use_world, warnings):
    """The bake's emitters and their light groups: the lamps, the emissive meshes of
    ``data`` (``collect_scene``'s; one emitter per light group) and, with
    ``use_world``, the world last (lamps keep their salts). Returns ``(emitters,
    groups (one per emitter), tri_group (T,) the triangles' groups, world_seconds)``;
    the world's warnings go to ``warnings``."""
    emitters = scene_lights.scene_emitters(depsgraph)
    groups = [light_groups.light_group(depsgraph, e.name) for e in emitters]
    emissive = np.any(data["tri_emission"] > 0.0, axis=1)
    tri_group = light_groups.split_labels(data["tri_lightgroup"], data["tri_emission"])
    if emissive.any():
        ems, gs = light_groups.mesh_emitters_by_group(
            scene_lights.mesh_emitters, data["triangles"][emissive],
            data["tri_emission"][emissive], tri_group[emissive])
        emitters += ems
        groups += gs
    world_seconds = 0.0
    if use_world:                # last: lamps keep their salts
        t_world = time.perf_counter()
        environment = world.world_environment(scene, warnings)
        world_seconds = time.perf_counter() - t_world
        if environment is not None:
            emitters.append(environment)
            groups.append(light_groups.world_group(scene))
    return emitters, groups, tri_group, world_seconds


def receiver_faces(data, inputs, n_objects):
    """(T,) the (global) face of each triangle of the ``n_objects`` receivers (the
    layout's ``inputs``), -1 for the rest: they only occlude and emit."""
    tri_face = np.full(len(data["triangles"]), -1, np.int64)
    for k in range(n_objects):
        sel = data["tri_receiver"] == k
        tri_face[sel] = inputs["face"][inputs["poly_start"][k] + data["tri_polygon"][sel]]
    return tri_face


def bake_input(data, tri_face, layout, emitters, settings, face_group):
    """The core's :class:`~core.bake.BakeInput` of the scene ``data`` on ``layout``."""
    textured = data["tri_texture"] >= 0
    return core_bake.BakeInput(
        triangles=data["triangles"], tri_face=tri_face, tri_albedo=data["tri_albedo"],
        tri_emission=data["tri_emission"], views=layout.views,
        atlas=layout.atlas, emitters=emitters,
        tri_texture=data["tri_texture"] if textured.any() else None,
        tri_uv=data["tri_uv"] if textured.any() else None, textures=data["textures"],
        tri_normals=data["tri_normals"], supersample=settings.supersample,
        edge_samples=settings.edge_samples, face_group=face_group)
