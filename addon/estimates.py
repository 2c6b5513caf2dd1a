"""What a bake will cost before it starts: texels, seconds, memory.

The panel shows it, the Bake operator asks before a bake that would run for
hours or exceed the memory, the command line refuses one without ``--yes``.
Figures are rough by design (a bake's cost depends on the lights and the scene);
where the constants come from: docs/bake.md.
"""
import hashlib
import json
import math
import os

import bpy
import numpy as np
from bpy.props import CollectionProperty, IntProperty

from . import mesh_layout, scene_io, wm_state
from ..core import cluster as core_cluster
from . import world as world_mod

#: Map vertices per texel of surface area: the grid's border row and column and
#: the map vertices just beside a face (measured 1.10-1.20 on the atrium at 3-10 cm).
GRID_OVERHEAD = 1.15
#: Core-seconds per texel: the direct pass (three lights, soft shadows) and the
#: inter-reflection (the atrium on 2 cores at 1.3M and 3.9M texels: direct
#: 113 / 94 us, indirect 239 / 202 us).
DIRECT_SECONDS = 100e-6
INDIRECT_SECONDS = 220e-6
#: Peak memory of a bake: a fixed part (Blender, the scene, the worker processes'
#: code) and bytes per texel (the maps, the samples, the indirect pass's texels).
BASE_BYTES = 600 << 20
BYTES_PER_TEXEL = 1100     # atrium, bake and workers together: 1.1 KB at 1.3M texels, 0.85 KB at 3.9M
#: Core-seconds per texel of the world's sky rays (4 x the lamps' rays, 64 first; the
#: window room of tests/blender/test_world.py, 47.5k texels: about 15 s of its direct
#: pass on 2 cores, 11 s of them sky rays) and wall seconds to render a world that is
#: not one colour into its map (`world.render_world`: about 4 s on 2 cores).
WORLD_SECONDS = 600e-6
WORLD_MAP_SECONDS = 4.0
#: A bake longer than this (seconds) is asked for (UI) or needs --yes (CLI).
LONG_BAKE = 3600.0


#: Laid-out texel counts kept at most (then forgotten all at once).
LAID_OUT_MAX = 4096


class ShadowMapsLaidOutCount(bpy.types.PropertyGroup):
    """One laid-out texel count; ``name`` is the digest of its key (geometry,
    transform and the layout's settings: :func:`laid_out_texels`)."""

    texels: IntProperty(name="Texels", default=0, min=0)


class ShadowMapsLaidOut(bpy.types.PropertyGroup):
    """The texel counts of evaluated meshes laid out for an estimate.

    Kept on the window manager (``window_manager.shadow_maps_laid_out``), which
    lives as long as Blender runs and is never saved, not in a module global:
    a reloaded add-on or a new file starts from what Blender holds. Laying out
    an object is slow (the atrium's 50 objects: about 5 s), so the panel counts
    one object per timer tick and asks here first."""

    counts: CollectionProperty(type=ShadowMapsLaidOutCount)


classes = (ShadowMapsLaidOutCount, ShadowMapsLaidOut)
pointers = ((bpy.types.WindowManager, "shadow_maps_laid_out", ShadowMapsLaidOut),)


def laid_out_texels(obj, settings, depsgraph, compute=True):
    """The exact texel count of an object (its evaluated mesh clustered and laid out
    as the bake will: faces, charts, views, each face's grid with its border row and
    column), or None (not a mesh; with ``compute`` False, not laid out yet).

    Area / texel² misses the grids' borders: +31 % on the Cornell box at 5 cm
    (small faces); a surface of many small polygons (Subdivision + Displace) gets
    many small charts, each at least a few texels plus its border: up to 10 ×
    (docs/bake.md, Before the bake). Remembered per geometry and settings; laying
    out the 50 objects of the atrium (50k polygons) takes about 5 s."""
    evaluated = obj.evaluated_get(depsgraph)
    if evaluated.type != 'MESH':
        return None
    key = (quick_digest(evaluated.data, evaluated.matrix_world),
           mesh_layout.object_texel_size(obj), len(obj.material_slots),
           *(getattr(settings, name) for name in (
               "texel_size", "max_resolution", "cluster_angle", "cluster_epsilon",
               "keep_materials", "chart_angle", "margin", "atlas_size")))
    name = hashlib.sha1(repr(key).encode()).hexdigest()
    counts = wm_state.collection("shadow_maps_laid_out", "counts")
    known = counts.get(name) if counts is not None else None
    if known is not None or not compute:
        return known.texels if known is not None else None
    points, offsets, indices, material = scene_io.mesh_arrays(evaluated.data,
                                                              evaluated.matrix_world)
    if not len(offsets) > 1 or not np.isfinite(points).all():
        return None
    material = np.clip(material, 0, max(len(obj.material_slots), 1) - 1)
    faces = core_cluster.cluster_polygons(
        points, offsets, indices, math.degrees(settings.cluster_angle), settings.cluster_epsilon,
        materials=material, keep_materials=settings.keep_materials).face
    layout, _ = mesh_layout.build_layout([obj], settings,
                                      arrays=[(points, offsets, indices, faces)])
    if counts is not None:
        if len(counts) >= LAID_OUT_MAX:
            counts.clear()
        item = counts.add()
        item.name, item.texels = name, int(layout.n_texels)
    return layout.n_texels


def _attribute(mesh, name, dtype, width=1, prop="value"):
    attribute = mesh.attributes.get(name)
    if attribute is None:
        return None
    out = np.empty(len(attribute.data) * width, dtype)
    attribute.data.foreach_get(prop, out)
    return out


def quick_digest(mesh, matrix):
    """SHA-1 of a mesh's positions, corners, polygon starts, materials and transform,
    read through the attributes' fast paths (about 10 ms for 100k triangles, a
    fifth of :func:`scene_io.mesh_arrays`): the key of :func:`laid_out_texels`."""
    digest = hashlib.sha1()
    corners = _attribute(mesh, ".corner_vert", np.int32)
    if corners is None:
        corners = np.empty(len(mesh.loops), np.int32)
        mesh.loops.foreach_get("vertex_index", corners)
    starts = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    for array in (_attribute(mesh, "position", np.float32, 3, "vector"), corners, starts,
                  _attribute(mesh, "material_index", np.int32),
                  np.array(matrix, np.float64)):
        digest.update(b"-" if array is None else array.tobytes())
    return digest.hexdigest()


def estimate_texels(objects, settings, depsgraph=None, cached=False, exact=False):
    """:func:`estimate_counts`' first figure: the texels of the direct pass."""
    return estimate_counts(objects, settings, depsgraph, cached, exact)[0]


def has_boundary(obj, depsgraph):
    """True when ``obj``'s evaluated mesh has an edge of one polygon only (an open
    surface: a plane, a room of planes; its faces may get back faces)."""
    with scene_io.evaluated_mesh(obj, depsgraph) as (mesh, _):
        if mesh is None or not len(mesh.polygons):
            return False
        edges = _attribute(mesh, ".corner_edge", np.int32)
        if edges is None:
            edges = np.empty(len(mesh.loops), np.int32)
            mesh.loops.foreach_get("edge_index", edges)
        return bool((np.bincount(edges, minlength=len(mesh.edges)) == 1).any())


def estimate_counts(objects, settings, depsgraph=None, cached=False, exact=False,
                    progress=None):
    """(texels, open texels): the map vertices the bake's direct pass computes, and
    those of them on objects with open surfaces. Faces of open surfaces lit and seen
    on both sides get a back face, a second map of as many texels (core/two_sided.py),
    so the maps hold from ``texels`` to ``texels + open`` (the sun room of the
    samples, lit inside and out: 9,990 and 19,314). Each object's count: the
    stored layout when it was made with the current texel size for the geometry as
    it is now; else the evaluated mesh laid out (:func:`laid_out_texels`: with
    ``exact``, else only when done before); else the surface area of the evaluated
    mesh (deforming modifiers applied) over the texel size squared.

    ``depsgraph``: the evaluated view layer (default the context's); ``cached``: the
    staleness test may reuse its answer (the panel, :func:`mesh_layout.is_stale`);
    ``progress(done, total)``: called after each object."""
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    total = open_total = 0
    for k, obj in enumerate(objects):
        texels = _object_texels(obj, settings, depsgraph, cached, exact)
        total += texels
        if texels and has_boundary(obj, depsgraph):
            open_total += texels
        if progress is not None:
            progress(k + 1, len(objects))
    return total, open_total


def _object_texels(obj, settings, depsgraph, cached, exact):
    texel = mesh_layout.object_texel_size(obj)
    if texel is None:
        texel = settings.texel_size
    if not (math.isfinite(texel) and texel > 0):
        return 0            # the bake refuses it, naming the setting
    stored = _stored_texels(mesh_layout.layout_mesh(obj).get(mesh_layout.LAYOUT_KEY),
                            settings.texel_size, texel)
    if stored is not None and not mesh_layout.is_stale(obj, depsgraph, cached):
        return stored
    laid_out = laid_out_texels(obj, settings, depsgraph, compute=exact)
    if laid_out is not None:
        return laid_out
    with scene_io.evaluated_mesh(obj, depsgraph) as (mesh, _):
        if mesh is None:
            return 0
        areas = np.empty(len(mesh.polygons), dtype=np.float32)
        mesh.polygons.foreach_get("area", areas)
    scale = abs(np.linalg.det(np.array(obj.matrix_world)[:3, :3])) ** (2.0 / 3.0)
    texels = GRID_OVERHEAD * float(areas.sum()) * scale / (texel * texel)
    # NaN coordinates: the bake refuses, naming the object
    return int(texels) if math.isfinite(texels) else 0


def _stored_texels(record, texel_size, texel):
    """Texels of a layout record made with ``texel_size``, or None (no record, another
    texel size, or a record that is not one: it is then ignored, never trusted)."""
    if not record or not isinstance(record, str):
        return None
    try:
        rec = json.loads(record)
        stored, texels = float(rec["texel_size"]), int(rec["texels"])
    except (ValueError, TypeError, KeyError, OverflowError):
        return None
    if texels < 0 or not abs(stored - texel_size) <= 1e-9 * texel:
        return None
    return texels


def world_kind(settings):
    """:func:`world.world_kind` of the scene that owns ``settings`` (None with World
    Light off); judged from its nodes, nothing is rendered."""
    scene = getattr(settings, "id_data", None)
    if not getattr(settings, "use_world", True):
        return None
    return world_mod.world_kind(getattr(scene, "world", None))


def estimate_seconds(texels, settings, workers=0):
    """Wall seconds of a bake of ``texels`` with ``workers`` processes (0: all cores)."""
    cores = workers or os.cpu_count() or 1
    quality = max(1.0, settings.shadow_quality)
    per = DIRECT_SECONDS * settings.supersample ** 2 * quality
    if settings.indirect:
        per += INDIRECT_SECONDS
    fixed = 0.0
    kind = world_kind(settings)
    if kind is not None:
        per += WORLD_SECONDS * settings.supersample ** 2 * quality
        fixed = WORLD_MAP_SECONDS if kind == 'MAP' else 0.0
    return fixed + texels * per / cores


def estimate_bytes(texels):
    """Peak resident bytes of a bake of ``texels``."""
    return BASE_BYTES + texels * BYTES_PER_TEXEL


def memory_budget():
    """Bytes a bake may plan to use: 80 % of this machine's physical memory."""
    try:
        return int(0.8 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def human_bytes(n):
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0


def human_seconds(s):
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def summary(objects, settings, workers=0, depsgraph=None, cached=False, exact=False,
            progress=None):
    """(texels, seconds, bytes, one line of text); ``depsgraph``, ``cached``, ``exact``,
    ``progress`` as in :func:`estimate_counts` (the Bake button and the command line:
    exact)."""
    texels, open_texels = estimate_counts(objects, settings, depsgraph, cached, exact,
                                          progress)
    seconds = estimate_seconds(texels, settings, workers)
    nbytes = estimate_bytes(texels)
    back = f" (+ up to {open_texels:,} on back faces)" if open_texels else ""
    return texels, seconds, nbytes, (f"≈ {texels:,} texels{back}, ≈ {human_seconds(seconds)}"
                                     f", ≈ {human_bytes(nbytes)}")


def warning(seconds, nbytes, budget=None):
    """Why a bake deserves a question first (None: it does not)."""
    budget = memory_budget() if budget is None else budget
    if nbytes > budget:
        return (f"needs about {human_bytes(nbytes)}, over the memory budget of "
                f"{human_bytes(budget)}: raise the texel size")
    if seconds > LONG_BAKE:
        return f"would take about {human_seconds(seconds)}"
    return None
