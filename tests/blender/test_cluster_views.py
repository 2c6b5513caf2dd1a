"""Cluster and Views operators on real Blender meshes."""
import json
import math

import bpy
import numpy as np
import pytest

from shadow_maps.addon import mesh_layout, scene_io
from shadow_maps.core import uv_raster


def add_cube(subdivisions=0, name="Cube", location=(0.0, 0.0, 0.0)):
    bpy.ops.mesh.primitive_cube_add(size=2.0, location=location)
    obj = bpy.context.active_object
    obj.name = name
    if subdivisions:
        bpy.ops.object.mode_set(mode='EDIT')
        bpy.ops.mesh.subdivide(number_cuts=subdivisions)
        bpy.ops.object.mode_set(mode='OBJECT')
    return obj


def select_only(*objects):
    for o in bpy.context.scene.objects:
        o.select_set(o in objects)
    bpy.context.view_layer.objects.active = objects[-1]


@pytest.mark.parametrize("cuts", [0, 9])
def test_cube_and_subdivided_cube_cluster_into_six_faces(cuts):
    obj = add_cube(cuts)
    assert len(obj.data.polygons) == 6 * (cuts + 1) ** 2
    assert bpy.ops.shadow_maps.cluster() == {'FINISHED'}
    faces = scene_io.face_attribute(obj.data)
    assert len(np.unique(faces)) == 6
    assert sorted(np.bincount(faces).tolist()) == [(cuts + 1) ** 2] * 6


def test_show_clusters_paints_one_colour_per_face():
    obj = add_cube(2)
    bpy.ops.shadow_maps.cluster(show=True)
    colors = obj.data.color_attributes[scene_io.CLUSTER_COLOR_ATTRIBUTE]
    rgba = np.empty(len(colors.data) * 4, np.float32)
    colors.data.foreach_get("color", rgba)
    totals = np.array([p.loop_total for p in obj.data.polygons])
    loop_face = np.repeat(scene_io.face_attribute(obj.data), totals)
    per_face = {tuple(np.round(c, 3)) for f in range(6)
                for c in [rgba.reshape(-1, 4)[loop_face == f][0]]}
    assert len(per_face) == 6
    for f in range(6):
        assert len({tuple(c) for c in rgba.reshape(-1, 4)[loop_face == f]}) == 1


def test_polls_explain_what_is_missing():
    assert not bpy.ops.shadow_maps.cluster.poll()
    assert not bpy.ops.shadow_maps.views.poll()
    add_cube()
    assert bpy.ops.shadow_maps.cluster.poll() and bpy.ops.shadow_maps.views.poll()


def uv_layout(obj):
    mesh = obj.data
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers["ShadowMap"].data.foreach_get("uv", uv)
    return uv.reshape(-1, 2).astype(np.float64)


@pytest.mark.parametrize("scope", ["OBJECT", "SCENE"])
def test_views_write_non_overlapping_uvs_at_the_requested_density(scope):
    a = add_cube(3, "A")
    b = add_cube(0, "B", location=(4.0, 0.0, 0.0))
    b.scale = (1.0, 0.5, 2.0)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=1.0,
                                         location=(0.0, 4.0, 0.0))
    sphere = bpy.context.active_object
    select_only(a, b, sphere)
    settings = bpy.context.scene.shadow_maps
    settings.texel_size, settings.atlas_scope, settings.cluster_angle = 0.05, scope, math.radians(20.0)
    assert bpy.ops.shadow_maps.views() == {'FINISHED'}   # clusters first: none had faces
    records = {o.name: json.loads(o.data[mesh_layout.LAYOUT_KEY]) for o in (a, b, sphere)}
    if scope == 'SCENE':
        assert len({tuple(map(tuple, r["pages"])) for r in records.values()}) == 1
    for obj in (a, b, sphere):
        uv = uv_layout(obj)
        (page, width, height), = records[obj.name]["pages"] if scope == 'OBJECT' else [
            records[obj.name]["pages"][0]]
        assert np.all((uv >= 0) & (uv <= 1))      # one tile (1001)
        points, offsets, indices, _ = scene_io.mesh_arrays(obj.data, obj.matrix_world)
        face = scene_io.face_attribute(obj.data)
        sizes = np.diff(offsets)
        # fan-triangulate polygons in world space and in pixel space
        first = np.repeat(offsets[:-1], sizes - 2)
        k = np.concatenate([np.arange(1, s - 1) for s in sizes])
        tri = np.stack([first, first + k, first + k + 1], axis=1)
        px = uv * [width, height]
        world = points[indices[tri]]
        area_world = 0.5 * np.linalg.norm(np.cross(world[:, 1] - world[:, 0],
                                                   world[:, 2] - world[:, 0]), axis=1)
        p = px[tri]
        area_px = 0.5 * np.abs(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
        tri_face = np.repeat(face, sizes - 2)
        # texel density: projected pixel area per world area = 1 / texel², within 5 %
        # (faces within the cluster angle of their view plane are foreshortened by cos)
        face_px = np.bincount(tri_face, area_px)
        face_world = np.bincount(tri_face, area_world)
        density = face_px / face_world * settings.texel_size ** 2
        assert np.all((density > 0.95 * np.cos(np.radians(20.0))) & (density < 1.05))
        if obj is not sphere:   # planar faces: exact
            assert np.allclose(density, 1.0, rtol=1e-3)
        # no texel centre covered by two different faces
        cover = uv_raster.coverage(p, width, height, ids=tri_face)
        assert cover.max() == 1
        # every face's pixels lie inside its own integer-aligned rectangle, whose
        # border is at least half a texel away from the face (texel centres = map vertices)
        for f in np.unique(face):
            q = px[np.repeat(face, sizes) == f]
            lo, hi = np.floor(q.min(axis=0) - 0.5 + 1e-6), np.ceil(q.max(axis=0) + 0.5 - 1e-6)
            assert np.all(q - lo >= 0.5 - 1e-4) and np.all(hi - q >= 0.5 - 1e-4)


def test_views_of_two_objects_keep_rectangles_apart_in_a_shared_atlas():
    a, b = add_cube(0, "A"), add_cube(0, "B", location=(3.0, 0.0, 0.0))
    select_only(a, b)
    bpy.context.scene.shadow_maps.atlas_scope = 'SCENE'
    bpy.ops.shadow_maps.views()
    (page, w, h), = json.loads(a.data[mesh_layout.LAYOUT_KEY])["pages"]
    tris = []
    for obj in (a, b):
        uv = uv_layout(obj) * [w, h]
        tris.append(uv[np.array([[0, 1, 2], [0, 2, 3]]) + 4 * np.arange(6)[:, None, None]].reshape(-1, 3, 2))
    ids = np.repeat(np.arange(24), 2)
    # float32 UVs: sample texel centres with a 1e-3 texel tolerance
    cover = uv_raster.coverage(np.concatenate(tris), w, h, ids=ids, halfwidth=1e-3)
    assert cover.max() == 1
    # 2 m faces at 5 cm: 41 × 41 map vertices each, all texel centres of their chart
    assert (cover == 1).sum() == 12 * 41 * 41


def test_panel_estimate_matches_the_layout_texel_count():
    from shadow_maps.addon import estimates
    obj = add_cube(0)
    settings = bpy.context.scene.shadow_maps
    settings.texel_size = 0.05
    before = estimates.estimate_texels([obj], settings)  # from the surface area
    bpy.ops.shadow_maps.views()
    after = estimates.estimate_texels([obj], settings)   # from the stored layout
    assert after == json.loads(obj.data[mesh_layout.LAYOUT_KEY])["texels"] == 6 * 41 * 41
    # area / texel² x the grid's overhead (1.15): a 2 m cube at 5 cm has 41 map
    # vertices per 40 texels of side (1.05 per side)
    assert 0.9 * after < before < 1.15 * after
    settings.texel_size = 0.1                            # the record no longer applies
    assert estimates.estimate_texels([obj], settings) == pytest.approx(before / 4, rel=1e-3)
    assert hasattr(bpy.types, "RENDER_PT_shadow_maps")
