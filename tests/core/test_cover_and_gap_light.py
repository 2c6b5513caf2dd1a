"""Texels covered by nearby geometry (issue 15), without Blender: the light out of a
closed gap (`gap_light.gap_light`) and the short-range cover (`cover.NEAR_POINT`)."""
import numpy as np

from shadow_maps.core import cover, texels as texels_mod, visibility

import scenes  # noqa: E402  (sample_blends/, on the path from tests/conftest.py)
from inputs import prepare  # noqa: E402  (tests/core helper)

L = 10.0


def _panel_under_ceiling(gap):
    """A 0.4 m ceiling (facing down) with a 0.1 m emissive panel ``gap`` below it, a
    floor 1 m below; 2 cm texels."""
    ceiling = scenes.quad_grid((-0.2, -0.2, 1.0), (0, 0.4, 0), (0.4, 0, 0))
    panel = scenes.quad_grid((-0.05, -0.05, 1.0 - gap), (0, 0.1, 0), (0.1, 0, 0))
    floor = scenes.quad_grid((-0.2, -0.2, 0.0), (0.4, 0, 0), (0, 0.4, 0))
    tris = np.concatenate([ceiling, panel, floor])
    emission = np.zeros((len(tris), 3))
    emission[len(ceiling):len(ceiling) + len(panel)] = L
    bi, res = prepare(tris, 0.02, 0.7, emission=emission)
    return texels_mod.texels(bi, res, visibility.build(tris))


def test_light_out_of_a_mounted_panels_gap_is_a_few_percent_of_its_back():
    """Panel 1 mm below the ceiling: of what its back emits (pi L A), the slit
    estimate lets about 2 % out straight (the opening, 4 x 0.1 m x 1 mm, half of
    whose view is the panel) and about 0.7 x 2 % after the ceiling's reflection.
    Measured 2.10 %; asserted 1-4 %.  Hung 20 cm below, nothing is close-covered:
    the direct pass has all of that light, nothing is added."""
    back = np.pi * L * 0.1 * 0.1
    tx = _panel_under_ceiling(0.001)
    share = tx.gap_power[0] / back
    print(f"\nlight out of the gap: {100 * share:.2f} % of the back's")
    assert 0.01 < share < 0.04
    assert np.all(tx.gap_irradiance >= 0)
    hung = _panel_under_ceiling(0.2)
    assert np.all(hung.gap_power == 0)


def test_wall_behind_a_frame_is_covered_at_short_range():
    """A 10 x 10 x 1 cm box 1 cm in front of a wall, 2 cm texels: wall map vertices
    behind it are covered at short range (`NEAR_POINT`) and show a neighbour's light;
    the wall 10 cm away, and the floor along the wall's foot (a perpendicular
    junction), are not."""
    wall = scenes.quad_grid((-0.3, 0.0, 0.0), (0, 0, 0.6), (0.6, 0, 0))      # facing -y
    floor = scenes.quad_grid((-0.3, -0.4, 0.0), (0.6, 0, 0), (0, 0.4, 0))
    frame = scenes.box((-0.05, -0.02, 0.25), (0.05, -0.01, 0.35))
    tris = np.concatenate([wall, floor, frame])
    emission = np.zeros((len(tris), 3))
    light = scenes.quad_grid((-0.2, -0.6, 0.1), (0, 0, 0.5), (0.4, 0, 0))   # facing +y
    tris = np.concatenate([tris, light])
    emission = np.concatenate([emission, np.full((len(light), 3), 5.0)])
    bi, res = prepare(tris, 0.02, 0.7, emission=emission)
    tx = texels_mod.texels(bi, res, visibility.build(tris))
    on_wall = np.abs(tx.points[:, 1]) < 1e-6
    x, z = tx.points[:, 0], tx.points[:, 2]
    behind = on_wall & (np.abs(x) < 0.03) & (np.abs(z - 0.3) < 0.03)
    far = on_wall & ((np.abs(x) > 0.15) | (np.abs(z - 0.3) > 0.15)) & (z > 0.05)
    assert behind.sum() >= 4 and np.all(tx.near[behind] > cover.NEAR_POINT)
    assert np.all(tx.near[far] == 0)
    foot = on_wall & (z < 0.015)
    assert foot.sum() > 10 and np.all(tx.near[foot] <= cover.NEAR_POINT)
    idx, donor = tx.donors
    edge = np.flatnonzero(on_wall & (np.abs(x) > 0.04) & (np.abs(x) < 0.06)
                          & (np.abs(z - 0.3) < 0.03))
    shown = np.isin(edge, idx)
    assert shown.any()
    d = donor[np.searchsorted(idx, edge[shown])]
    assert np.all(tx.near[d] < tx.near[edge[shown]])


def test_a_covered_texel_shows_the_visible_part_of_its_cell():
    """The frame's edges at x = +-4.5 cm, 2 cm texels: the wall map vertices at
    x = +-4 cm lie behind it, their cells reach 5 mm past its edge.  Where some of a
    cell's points look out as openly as a vertex shown as it is (at the frame's
    corners), the vertex shows their mean direct light (`cover.visible_light`): less
    than the donor farther out gets (the frame shades the wall beside it), more
    than nothing; a vertex whose cell is wholly behind the frame keeps its donor's."""
    wall = scenes.quad_grid((-0.3, 0.0, 0.0), (0, 0, 0.6), (0.6, 0, 0))      # facing -y
    frame = scenes.box((-0.045, -0.02, 0.25), (0.045, -0.01, 0.35))
    light = scenes.quad_grid((-0.2, -0.6, 0.1), (0, 0, 0.5), (0.4, 0, 0))   # facing +y
    tris = np.concatenate([wall, frame, light])
    emission = np.zeros((len(tris), 3))
    emission[len(wall) + len(frame):] = 5.0
    bi, res = prepare(tris, 0.02, 0.7, emission=emission)
    tx = texels_mod.texels(bi, res, visibility.build(tris))
    idx, donor = tx.donors
    vis, E = tx.visible_light
    on_wall = np.abs(tx.points[:, 1]) < 1e-6
    x, z = tx.points[:, 0], tx.points[:, 2]
    rim = on_wall & (np.abs(np.abs(x) - 0.04) < 1e-3) & (np.abs(z - 0.3) < 0.05)
    assert len(vis) >= 4 and rim[vis].all()
    np.testing.assert_array_equal(tx.radiance0[vis], tx.albedo[vis] * E / np.pi)
    luma = np.array([0.2126, 0.7152, 0.0722])
    at = np.searchsorted(idx, vis)
    donors_E = np.pi * (tx.radiance0[donor[at]] / tx.albedo[vis]) @ luma
    ratio = (E @ luma) / donors_E
    assert np.all((ratio > 0.2) & (ratio < 1.0)), ratio
    inner = on_wall & (np.abs(x) < 0.025) & (np.abs(z - 0.3) < 0.025)
    assert inner.any() and not np.isin(np.flatnonzero(inner), vis).any()
