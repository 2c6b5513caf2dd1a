"""Texels partly covered by nearby geometry (issue 15), against Cycles.

A surface partly covered by something close to it -- a light panel mounted just
below a ceiling, a lamp a few millimetres off a wall, a picture frame in front of
a wall -- must show the light of the part of its cells that the scene sees, and
the light emitted into the closed gap must reach the room only through the gap's
openings, as in Cycles.
"""
import pathlib
import sys

import bpy
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "blender"))
sys.path.insert(0, str(ROOT / "sample_blends"))
import render_compare as rc  # noqa: E402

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

    The issue asks for at most 2 % relative RMSE.  Measured: 1.13 %, mean
    -0.31 / -0.32 / -0.34 % (R, G, B) over 5376 px (1024 samples: the same to
    0.05 %).  The ceiling texels above the panel look out from inside the gap
    and show their neighbours' light (`texels.hidden_donors`); before that rule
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
    channel.  Measured: see docs/bake.md (Known limits)."""
    scene = mounted_panel_cornell()
    assert scene.shadow_maps.indirect
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    rmse, mean, count = _compare(scene, 1024, 16)
    print(f"\nmounted panel, full: RMSE {100 * rmse:.2f} % over {count} px, "
          f"mean {np.round(100 * mean, 2)} %")
    assert count > 0.5 * SIZE * SIZE
    assert rmse < 0.03
    assert np.all(np.abs(mean) < 0.01)
