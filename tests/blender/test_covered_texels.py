"""Texels partly covered by nearby geometry (issue 15), against Cycles.

A surface partly covered by something close to it -- a light panel mounted just
below a ceiling, a lamp a few millimetres off a wall, a picture frame in front of
a wall -- must show the light of the part of its cells that the scene sees, and
the light emitted into the closed gap must reach the room only through the gap's
openings, as in Cycles.
"""
import pathlib

import bpy
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
import render_compare as rc  # noqa: E402

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

#: The issue's Cornell box: its light an emissive quad this far below the ceiling.
PANEL_GAP = 0.0008
SIZE = 96


def mounted_panel_cornell():
    """The Cornell box sample with an unbroken ceiling (the sample's has a hole for
    the light) and the light quad :data:`PANEL_GAP` below it: the original
    published geometry, the light emitting on both sides as Cycles has it."""
    import build_samples
    scene = build_samples.build_cornell_box()
    ceiling = bpy.data.objects["ceiling"]
    z = 0.5488
    me = bpy.data.meshes.new("ceiling full")
    me.from_pydata([(0, 0, z), (0.556, 0, z), (0.556, -0.5592, z), (0, -0.5592, z)], [],
                   [(0, 3, 2, 1)])
    me.update()
    if me.polygons[0].normal[2] > 0:        # facing down, into the room
        me.flip_normals()
    me.materials.append(ceiling.data.materials[0])
    ceiling.data = me
    light = bpy.data.objects["light"]
    assert all(abs(v.co.z - z) < 1e-6 for v in light.data.vertices)   # flush before
    for v in light.data.vertices:
        v.co.z -= PANEL_GAP
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.01
    return scene


def _compare(scene, samples, max_bounces):
    """Eevee (maps) vs Cycles over the pixels that show one flat surface, the
    emitter's own pixels and 2 px around them left out."""
    mask = rc.comparison_mask(scene, SIZE, {"light"}, dilate=2)
    eevee, _ = rc.render_linear(scene, rc.eevee_engine(), SIZE, samples=16)
    bpy.ops.shadow_maps.live_lighting()
    cycles, _ = rc.render_linear(scene, 'CYCLES', SIZE, samples=samples, max_bounces=max_bounces)
    return rc.relative_rmse(eevee, cycles, mask)


def test_mounted_panel_cornell_direct_light_matches_cycles():
    """Direct light only (Cycles: no bounce, 512 samples).

    The issue asks for at most 2 % relative RMSE.  Measured: 0.67 %, mean
    -0.16 / -0.16 / -0.18 % (R, G, B) over 5376 px (1.11 % before the four-texel lookup
    of the maps).  The ceiling texels above the panel look out from inside the gap
    and show their neighbours' light (`cover.hidden_donors`); before that rule
    the ceiling beside the panel showed, through the display's interpolation,
    the light the panel's back casts into the gap."""
    scene = mounted_panel_cornell()
    scene.shadow_maps.indirect = False
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    rmse, mean, count = _compare(scene, 512, 0)
    print(f"\nmounted panel, direct: RMSE {100 * rmse:.2f} % over {count} px, "
          f"mean {np.round(100 * mean, 2)} %")
    assert count > 0.4 * SIZE * SIZE
    assert rmse < 0.02


def test_mounted_panel_cornell_full_bake_matches_cycles():
    """Direct + inter-reflection (Cycles: 16 bounces, 1024 samples).

    The issue asks for at most 3 % relative RMSE and the mean within 1 % per
    channel.  Measured: 2.83 %, mean -0.10 / -0.05 / -0.01 % over 7379 px.  Before
    the light out of the panel's gap (`gap_light.gap_light`) 3.5 %, -1.9 / -1.8 /
    -1.6 %: a Cycles render with only the panel's back emitting gives 1.5 % of the
    full image (0.02 % with no bounce), light our bake had left in the gap.  Cycles'
    own noise at 1024 samples is about 1 % RMSE here, so the 3 % bound has little
    margin (the flush panel of the sample: 2.1 %)."""
    scene = mounted_panel_cornell()
    assert scene.shadow_maps.indirect
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    rmse, mean, count = _compare(scene, 1024, 16)
    print(f"\nmounted panel, full: RMSE {100 * rmse:.2f} % over {count} px, "
          f"mean {np.round(100 * mean, 2)} %")
    assert count > 0.5 * SIZE * SIZE
    assert rmse < 0.03
    assert np.all(np.abs(mean) < 0.01)


#: Rings of wall pixels around each object compared (1 px = about 1 cm on the wall).
BANDS = 6


def lamp_and_frame_wall():
    """A lit wall (1 x 0.8 m, y = 0, facing -y) on a floor; a wall lamp, an
    emissive 10 x 10 x 4 cm box 5 mm off the wall; a picture frame, a 25 x 20 x 1 cm
    diffuse box 1 cm in front of it; an area light in front of the wall; the camera
    facing the wall (about 1 cm a pixel there); 1 cm texels."""
    import math
    import build_samples
    import scenes
    scene = build_samples.reset()
    white = build_samples.diffuse_material("Wall white", (0.7, 0.7, 0.7))
    grey = build_samples.diffuse_material("Frame grey", (0.5, 0.45, 0.4))
    lamp = build_samples.emission_material("Lamp", (3.0, 2.5, 1.8))
    col = scene.collection
    build_samples.mesh_object("wall", scenes.quad_grid((0, 0, 0), (0, 0, 0.8), (1.0, 0, 0)),
                              white, col)
    build_samples.mesh_object("floor", scenes.quad_grid((0, -0.6, 0), (1.0, 0, 0), (0, 0.6, 0)),
                              white, col)
    build_samples.mesh_object("lamp", scenes.box((0.2, -0.045, 0.45), (0.3, -0.005, 0.55)),
                              lamp, col)
    build_samples.mesh_object("frame", scenes.box((0.55, -0.02, 0.3), (0.8, -0.01, 0.5)),
                              grey, col)
    area = bpy.data.lights.new("Area", 'AREA')
    area.shape, area.size, area.energy = 'SQUARE', 0.6, 20.0
    area_obj = bpy.data.objects.new("Area", area)
    col.objects.link(area_obj)
    area_obj.location = (0.5, -0.9, 0.6)
    area_obj.rotation_euler = (math.pi / 2, 0.0, 0.0)        # facing +y, the wall
    build_samples.add_camera(scene, (0.5, -1.2, 0.4), (0.5, 0.0, 0.4), lens=45.0, sensor=36.0)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.01
    return scene


def _object_pixels(scene, size):
    """(H, W) name index of the object each pixel's centre ray hits (-1: none) and
    the names (row 0 at the bottom, as :func:`render_compare.render_linear`)."""
    from shadow_maps.addon import scene_io
    from shadow_maps.core import visibility
    depsgraph = bpy.context.evaluated_depsgraph_get()
    objects = [o for o in scene.objects if o.type == 'MESH']
    tris, ids = [], []
    for k, obj in enumerate(objects):
        points, offsets, indices, _ = scene_io.mesh_arrays(obj.evaluated_get(depsgraph).data,
                                                           obj.matrix_world)
        sizes = np.diff(offsets)
        first = np.repeat(offsets[:-1], sizes - 2)
        step = np.concatenate([np.arange(1, s - 1) for s in sizes])
        tris.append(points[indices[np.stack([first, first + step, first + step + 1], 1)]])
        ids.append(np.full(len(first), k))
    tracer = visibility.build(np.concatenate(tris))
    ids = np.concatenate(ids)
    o, d = rc.pixel_rays(scene, size, [(0.5, 0.5)])
    _, tri, _, _ = tracer.intersect(np.ascontiguousarray(o[0]), np.ascontiguousarray(d[0]))
    return np.where(tri >= 0, ids[np.maximum(tri, 0)], -1).reshape(size, size), \
        [o.name for o in objects]


def _grow(m):
    g = m.copy()
    g[1:] |= m[:-1]
    g[:-1] |= m[1:]
    g[:, 1:] |= g[:, :-1].copy()
    g[:, :-1] |= g[:, 1:].copy()
    return g


def ring_means(ours, cycles, wall, silhouette, bands=BANDS):
    """Per ring k = 1..bands of wall pixels k pixels (8-neighbour steps) from the
    silhouette: (our mean, Cycles' mean, pixels), Rec. 709 luminance."""
    luma = np.array([0.2126, 0.7152, 0.0722])
    out, inner = [], silhouette.copy()
    for _ in range(bands):
        outer = _grow(inner)
        ring = outer & ~inner & wall
        out.append(((ours[ring] @ luma).mean(), (cycles[ring] @ luma).mean(), int(ring.sum())))
        inner = outer
    return out


@pytest.fixture(scope="module")
def lamp_and_frame_renders():
    """Full bake (direct + inter-reflection) of :func:`lamp_and_frame_wall`, its
    Eevee render, a Cycles render (16 bounces, 1024 samples), the wall pixels
    whose centre and corners all hit the wall (`render_compare.comparison_mask`)
    and each pixel's object; made once for the tests below."""
    scene = lamp_and_frame_wall()
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    hit, names = _object_pixels(scene, SIZE)
    wall = rc.comparison_mask(scene, SIZE, {"lamp"}, dilate=0) & (hit == names.index("wall"))
    eevee, _ = rc.render_linear(scene, rc.eevee_engine(), SIZE, samples=16)
    bpy.ops.shadow_maps.live_lighting()
    cycles, _ = rc.render_linear(scene, 'CYCLES', SIZE, samples=1024, max_bounces=16)
    return eevee, cycles, wall, hit, names


def _rings(renders, name):
    eevee, cycles, wall, hit, names = renders
    rings = ring_means(eevee, cycles, wall, hit == names.index(name))
    for k, (a, b, n) in enumerate(rings, 1):
        print(f"\n{name} ring {k} px: ours {a:.4f} Cycles {b:.4f} ({100 * (a / b - 1):+.2f} %, "
              f"{n} px)", end="")
        assert n >= 20
    return np.array([a / b - 1 for a, b, _ in rings])


def test_wall_lamp_shows_no_ring_against_cycles(lamp_and_frame_renders):
    """The rings of wall pixels 1-6 px (about 1-6 cm) around the wall lamp, an
    emissive box 5 mm off the wall (it emits into the gap behind it; the area light
    lights the wall too).

    The issue asks that no ring be brighter or darker than the surrounding wall by
    more than 2 %, compared with Cycles: per ring, our mean within 2 % of Cycles'.
    Measured: +0.77 / -0.61 / -0.54 / -0.00 / -0.00 / -0.07 %.  Cycles' noise on a
    ring's mean (36-88 px, 1024 samples) is about 0.2 %."""
    err = _rings(lamp_and_frame_renders, "lamp")
    assert np.all(np.abs(err) < 0.02)


def test_picture_frame_shows_no_ring_against_cycles(lamp_and_frame_renders):
    """The rings of wall pixels 1-6 px around the picture frame, 1 cm in front of
    the lit wall: per ring, our mean within the issue's 2 % of Cycles'.

    Measured: -0.36 / -0.83 / +0.24 / +0.08 / +0.04 / +0.00 %.  The map vertices
    behind the frame's edge show the light of the visible part of their cells
    (`cover.visible_light`: the first few millimetres outside the frame, in its
    contact shadow).  Before, they showed a donor's light, the fully lit wall one or
    two texels out: ring 1 +2.34 % (-0.47 % with this, before the quadrant split of
    `source_split`); and before texels covered at short range were
    told apart (`cover.NEAR_POINT`), -12.7 % (the vertices in the frame's shadow
    reached the visible wall through the interpolation).  Cycles' noise on a ring's
    mean is about 0.2 %."""
    err = _rings(lamp_and_frame_renders, "frame")
    assert np.all(np.abs(err) < 0.02)
