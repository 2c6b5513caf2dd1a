"""The shadow-map layout kept on each mesh, and making it.

A bake lays its objects out (:func:`build_layout`: faces, views, atlas, UVs with
the scene's settings and each object's texel size, :func:`object_texel_size`)
and stores a record on the mesh that holds the maps' UVs (:func:`layout_mesh`,
:data:`LAYOUT_KEY`, :func:`layout_record`); the panel and the estimate read it
back (:func:`layout_of`) and compare its geometry digest with the mesh as it is
now (:func:`is_stale`). :func:`remove_layout_data` takes it all away.
"""

import hashlib
import json
import math

import bpy
import numpy as np
from bpy.props import BoolProperty, CollectionProperty, StringProperty

from . import display_mesh, limits, wm_state
from ..core import layout as layout_mod
from .scene_io import (BACK_UV_MAP, CLUSTER_COLOR_ATTRIBUTE, FACE_ATTRIBUTE, UV_MAP,
                       evaluated_mesh, face_attribute, geometry_digest, mesh_arrays)

LAYOUT_KEY = "shadow_maps_layout"


def layout_mesh(obj):
    """The mesh that holds ``obj``'s ``ShadowMap`` UVs, faces and layout record: its
    display helper's when its modifiers change the topology (addon/display_mesh.py),
    else its own."""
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


class ShadowMapsStaleness(bpy.types.PropertyGroup):
    """One object's cached staleness; ``name`` is the object's name, ``digest`` the
    geometry digest of its layout record when the answer was found (never shown)."""

    digest: StringProperty()
    stale: BoolProperty(default=False)


class ShadowMapsStale(bpy.types.PropertyGroup):
    """The panel's cached answers of :func:`is_stale`, by object name.

    Kept on the window manager (``window_manager.shadow_maps_stale``: lives as
    long as Blender runs, never saved), not in a module global; cleared on every
    geometry or transform update (:func:`forget_stale`)."""

    objects: CollectionProperty(type=ShadowMapsStaleness)


classes = (ShadowMapsStaleness, ShadowMapsStale)
pointers = ((bpy.types.WindowManager, "shadow_maps_stale", ShadowMapsStale),)


def forget_stale(scene=None, depsgraph=None):
    """Drop the cached staleness (a ``depsgraph_update_post`` handler)."""
    if depsgraph is None or any(u.is_updated_geometry or u.is_updated_transform
                                for u in depsgraph.updates):
        cache = wm_state.collection("shadow_maps_stale", "objects")
        if cache is not None and len(cache):
            cache.clear()


def is_stale(obj, depsgraph, cached=False):
    """True when ``obj``'s evaluated mesh (mesh, modifiers, transform) is not the one
    its stored layout was made for: its maps no longer fit it. False without a record
    or with one of an earlier version (no geometry digest). ``cached``: reuse the
    answer until the next geometry or transform update (the panel; needs the
    :func:`forget_stale` handler registered). Without the add-on registered
    nothing is kept."""
    record = layout_of(obj)
    stored = record.get("geometry") if record else None
    if not isinstance(stored, str):
        return False
    cache = wm_state.collection("shadow_maps_stale", "objects")
    hit = cache.get(obj.name) if cached and cache is not None else None
    if hit is not None and hit.digest == stored:
        return hit.stale
    stale = evaluated_digest(obj, depsgraph) != stored
    if cache is not None:
        entry = cache.get(obj.name)
        if entry is None:
            entry = cache.add()
            entry.name = obj.name
        entry.digest, entry.stale = stored, stale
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


def layout_inputs(objects, texel_size, face_texel=None, arrays=None):
    """Merge objects' polygons (world space) with their faces for one layout.

    Parameters
    ----------
    objects : list of bpy.types.Object
        Mesh objects that carry ``shadow_map_face``.
    texel_size : float
        The scene's texel size: every face's without an override.
    face_texel : callable(obj) -> float or None
        Per-object texel size override (None: the scene's;
        :func:`object_texel_size`).
    arrays : list of (points, offsets, indices, faces), optional
        The objects' polygons and faces when already at hand (e.g. evaluated
        meshes); default read from each object's mesh.

    Returns
    -------
    dict with ``points`` (P,3), ``offsets`` (M+1,), ``indices`` (L,), ``face`` (M,)
    global face ids, ``face_object`` (F,) object index per face,
    ``face_texel_size`` (F,) (the override, else ``texel_size``), ``poly_start`` (K+1,) first merged polygon of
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
        face_texel_size.append(np.full(count, texel_size if override is None else override))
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


def object_texel_size(obj):
    """The object's texel-size override in metres, or None (none: the scene's).

    The one place the stored property's :data:`.limits.NO_OVERRIDE` (0) becomes
    None; every Python API spells "no override" None. Reads ``obj.shadow_maps``
    only when the object has it: accessing the pointer property creates the
    settings on the object, and a bake must not leave that.
    """
    if "shadow_maps" not in obj.keys():
        return None
    value = obj.shadow_maps.texel_size
    return None if value == limits.NO_OVERRIDE else value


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
    inputs = layout_inputs(objects, settings.texel_size, object_texel_size, arrays=arrays)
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
    face_texel = np.full(F, settings.texel_size)
    face_texel[face] = inputs["face_texel_size"][inputs["face"]]
    start = inputs["poly_start"]
    first = np.searchsorted(face_object, np.arange(len(objects)))
    inputs.update(face=face, face_object=face_object, face_texel_size=face_texel, n_faces=F,
                  object_faces=[face[start[k]:start[k + 1]] - first[k]
                                for k in range(len(objects))])
    return result, inputs
