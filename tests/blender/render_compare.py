"""Render the scene camera with Eevee (baked maps) and Cycles (path traced) and compare.

Used by tests and by ``bench/bench_bake_vs_cycles.py``. The comparison mask keeps
the lit surfaces of the image and leaves out emitters (and the pixels next to
them) and pixels that straddle a geometric edge: there the two renderers' pixel
filters, not the maps, decide the value. Edges are found by casting rays through
each pixel's centre and corners with the core's tracer: a pixel whose five rays
do not all hit the same face (cluster) of the same object is an edge pixel.
"""
import os
import shutil
import tempfile
import time

import bpy
import numpy as np

from shadow_maps.addon import bake_scene, scene_io
from shadow_maps.core import visibility


def eevee_engine():
    items = {i.identifier for i in bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items}
    return 'BLENDER_EEVEE_NEXT' if 'BLENDER_EEVEE_NEXT' in items else 'BLENDER_EEVEE'


def _setup(scene, size):
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.view_settings.view_transform = 'Standard'
    scene.view_settings.look = 'None'
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.image_settings.file_format = 'OPEN_EXR'
    scene.render.image_settings.color_depth = '32'


def render_linear(scene, engine, size, samples=None, max_bounces=None, seed=0,
                  filter_size=1.0):
    """Render to a float EXR and return (H, W, 3) linear RGB (row 0 at the bottom).

    ``filter_size``: Eevee's film filter (pixels; Cycles always uses a 1 px box)."""
    _setup(scene, size)
    scene.render.engine = engine
    if engine == 'CYCLES':
        scene.cycles.device = 'CPU'
        scene.cycles.samples = samples or 256
        scene.cycles.use_denoising = False
        scene.cycles.use_adaptive_sampling = False
        scene.cycles.seed = seed
        scene.cycles.pixel_filter_type = 'BOX'
        scene.cycles.filter_width = 1.0
        scene.cycles.sample_clamp_direct = 0.0     # clamping biases the reference
        scene.cycles.sample_clamp_indirect = 0.0
        if max_bounces is not None:
            scene.cycles.max_bounces = max_bounces
            scene.cycles.diffuse_bounces = max_bounces
    else:
        scene.eevee.taa_render_samples = samples or 16
        scene.render.filter_size = filter_size
    folder = tempfile.mkdtemp(prefix="sm_render_")
    path = os.path.join(folder, "render.exr")
    scene.render.filepath = path
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    seconds = time.perf_counter() - t0
    image = bpy.data.images.load(path, check_existing=False)
    try:
        pixels = np.empty(size * size * 4, np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
        shutil.rmtree(folder, ignore_errors=True)
    return pixels.reshape(size, size, 4)[..., :3].astype(np.float64), seconds


def pixel_rays(scene, size, offsets):
    """Camera rays through pixel positions (x + dx, y + dy); returns origins, dirs (K, N, 3)."""
    cam = scene.camera
    frame = [np.array(v) for v in cam.data.view_frame(scene=scene)]   # tr, br, bl, tl (camera space)
    tr, br, bl, tl = frame
    m = np.array(cam.matrix_world)
    ys, xs = np.mgrid[0:size, 0:size]
    origins, dirs = [], []
    for dx, dy in offsets:
        u = ((xs + dx) / size).ravel()[:, None]
        v = ((ys + dy) / size).ravel()[:, None]
        p = bl + u * (br - bl) + v * (tl - bl)        # camera-space point on the frame
        d = p @ m[:3, :3].T
        dirs.append(d / np.linalg.norm(d, axis=1, keepdims=True))
        origins.append(np.broadcast_to(m[:3, 3], d.shape))
    return np.array(origins), np.array(dirs)


#: A face (cluster) is flat when every triangle's normal is within this of its mean (degrees).
FLAT_DEGREES = 1.0


def _flat_keys(tris, keys):
    """(T,) bool: triangles ``tris`` (T, 3, 3) whose face ``keys`` (T,) is flat."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])      # area-weighted
    uniq, inv = np.unique(keys, return_inverse=True)
    mean = np.stack([np.bincount(inv, n[:, c], minlength=len(uniq)) for c in range(3)], 1)
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-300)
    unit = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    cos = np.einsum("ij,ij->i", unit, mean[inv])
    worst = np.ones(len(uniq))
    np.minimum.at(worst, inv, cos)
    return (worst >= np.cos(np.radians(FLAT_DEGREES)))[inv]


def _corner_hits(scene, size, tracer, ids):
    """(5, size, size) ids of what each pixel's centre and four corners see (-2:
    nothing) and (size, size) bool: all five see one id, not an emitter's."""
    offsets = [(0.5, 0.5), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
    origins, dirs = pixel_rays(scene, size, offsets)
    hits = []
    for o, d in zip(origins, dirs):
        _, tri, _, _ = tracer.intersect(np.ascontiguousarray(o), np.ascontiguousarray(d))
        hits.append(np.where(tri >= 0, ids[np.maximum(tri, 0)], -2))
    hits = np.array(hits).reshape(len(offsets), size, size)
    return hits, np.all(hits == hits[0], axis=0) & (hits[0] >= 0)


def comparison_mask(scene, size, emitter_names, dilate=1, flat=True):
    """(H, W) bool: pixels whose centre and corners hit one face of one non-emitter
    object (``flat``: a flat face; on a curved one, a column, the display's
    interpolation between texels, not the bake, sets much of the value).

    The scene's resolution is set to ``size`` x ``size`` first: the camera's frame
    (``view_frame``) follows the aspect ratio, and a 16:9 frame's rays do not go
    through the square render's pixels."""
    _setup(scene, size)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    tris, ids = [], []
    objects = [o for o in scene.objects if o.type == 'MESH']
    for k, obj in enumerate(objects):
        points, offsets, indices, _ = scene_io.mesh_arrays(obj.evaluated_get(depsgraph).data,
                                                           obj.matrix_world)
        faces = scene_io.face_attribute(obj.data)
        if faces is None:
            faces = np.arange(len(offsets) - 1)
        sizes = np.diff(offsets)
        first = np.repeat(offsets[:-1], sizes - 2)
        step = np.concatenate([np.arange(1, s - 1) for s in sizes])
        tri = np.stack([first, first + step, first + step + 1], axis=1)
        tris.append(points[indices[tri]])
        face_of_tri = np.repeat(faces, sizes - 2)
        key = (k + 1) * 1_000_000 + face_of_tri
        if obj.name in emitter_names:
            key = -np.ones_like(key)
        ids.append(key)
    tris = np.concatenate(tris)
    tracer = visibility.build(tris)
    ids = np.concatenate(ids)
    if flat:
        ids = np.where(_flat_keys(tris, ids) | (ids < 0), ids, -3)
    hit_ids, same = _corner_hits(scene, size, tracer, ids)
    emitter = np.any(hit_ids == -1, axis=0)
    for _ in range(dilate):   # drop the pixels next to emitters too
        grown = emitter.copy()
        grown[1:] |= emitter[:-1]
        grown[:-1] |= emitter[1:]
        grown[:, 1:] |= emitter[:, :-1]
        grown[:, :-1] |= emitter[:, 1:]
        emitter = grown
    return same & ~emitter


def relative_rmse(ours, reference, mask, lit_fraction=0.02):
    """Relative RMSE over masked, lit pixels (reference luminance above a fraction of its max),
    and the relative mean difference per channel."""
    luma = reference @ np.array([0.2126, 0.7152, 0.0722])
    lit = mask & (luma > lit_fraction * luma[mask].max())
    diff = ours[lit] - reference[lit]
    rmse = np.sqrt(np.mean(np.sum(diff ** 2, axis=1))) / np.sqrt(np.mean(np.sum(reference[lit] ** 2, axis=1)))
    mean = ours[lit].mean(axis=0) / reference[lit].mean(axis=0) - 1.0
    return float(rmse), mean, int(lit.sum())


def baked_vs_cycles(scene, size=96, samples=256, max_bounces=0, emitters=("light",)):
    """Eevee render of the baked maps vs a Cycles render of the live scene.

    Renders Eevee first, switches the scene back to live lighting, renders Cycles
    (``samples``, ``max_bounces`` diffuse bounces, no clamping) and returns
    ``(rmse, mean, count)`` of :func:`relative_rmse` over :func:`comparison_mask`.
    """
    mask = comparison_mask(scene, size, set(emitters))
    eevee, _ = render_linear(scene, eevee_engine(), size, samples=16)
    bpy.ops.shadow_maps.live_lighting()
    cycles, _ = render_linear(scene, 'CYCLES', size, samples=samples, max_bounces=max_bounces)
    return relative_rmse(eevee, cycles, mask)


def instance_labels(scene, size, emitter_names=()):
    """(H, W) int labels and their names: which rendered instance each pixel shows,
    -1 where its centre and corners do not all hit one flat surface of one instance
    (or hit an emitter, or nothing); triangles of one instance in one plane (normals
    and offsets within 0.005) count as one surface.

    Every object instance of the evaluated scene counts on its own (linked
    duplicates, each instance of an instanced collection, curves and texts as the
    mesh Cycles renders); a name is ``"<object>"`` or ``"<object>@<instancer>#<k>"``."""
    _setup(scene, size)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    tris, ids, names = [], [], []
    for instance in depsgraph.object_instances:
        ob = instance.object
        if ob.type != 'MESH' or ob.original.hide_render:
            continue
        name = ob.original.name
        if instance.is_instance and not bake_scene.own_mesh(instance):
            name = f"{name}@{instance.parent.original.name}#{instance.persistent_id[0]}"
        points, offsets, indices, _ = scene_io.mesh_arrays(ob.data, instance.matrix_world)
        if len(offsets) < 2:
            continue
        sizes = np.diff(offsets)
        first = np.repeat(offsets[:-1], sizes - 2)
        step = np.concatenate([np.arange(1, s - 1) for s in sizes])
        tri = np.stack([first, first + step, first + step + 1], axis=1)
        t = points[indices[tri]]
        tris.append(t)
        # one key per plane (triangles of a text's letter face are many polygons)
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        plane = np.round(np.c_[n * 200.0, np.einsum("ij,ij->i", n, t[:, 0]) * 200.0])
        _, plane = np.unique(plane, axis=0, return_inverse=True)
        key = (len(names) + 1) * 10_000_000 + plane.ravel()
        if ob.original.name in emitter_names:
            key = -np.ones_like(key)
        ids.append(key)
        names.append(name)
    tris = np.concatenate(tris)
    ids = np.concatenate(ids)
    tracer = visibility.build(tris)
    hits, same = _corner_hits(scene, size, tracer, ids)
    return np.where(same, hits[0] // 10_000_000 - 1, -1), names


def per_instance_rmse(eevee, cycles, labels, names, lit_fraction=0.02, min_pixels=20,
                      erode=0):
    """{name: (rmse, mean, count)} of :func:`relative_rmse` per labelled instance
    with at least ``min_pixels`` lit pixels (lit: over ``lit_fraction`` of the
    image's brightest masked pixel). ``erode``: pixels whose 4-neighbours within
    that many pixels show another surface are left out too (thin strokes: Eevee's
    film filter, not the maps, sets them)."""
    luma = cycles @ np.array([0.2126, 0.7152, 0.0722])
    floor = lit_fraction * luma[labels >= 0].max()
    inner = np.ones(labels.shape, bool)
    for r in range(1, erode + 1):
        pad = np.pad(labels, r, constant_values=-1)
        h, w = labels.shape
        for dy, dx in ((-r, 0), (r, 0), (0, -r), (0, r)):
            inner &= pad[r + dy:r + dy + h, r + dx:r + dx + w] == labels
    out = {}
    for k, name in enumerate(names):
        mask = (labels == k) & (luma > floor) & inner
        if mask.sum() >= min_pixels:
            out[name] = relative_rmse(eevee, cycles, mask, lit_fraction=0.0)
    return out
