"""Both sides of thin surfaces (core/two_sided.py): back faces as receivers and
shooters of their own, each into its own half-space."""

import numpy as np
import pytest

from shadow_maps.core import packed_keys, radiosity, two_sided, visibility

import scenes  # noqa: E402  (sample_blends/, on the path from tests/conftest.py)
import inputs
from inputs import solve


def prepare_two_sided(tris, texel, albedo, emission, irradiance=None):
    """Cluster, lay out, direct-bake and split ``tris`` (`two_sided.split`);
    returns (BakeInput, BakeResult, back_of, the one-sided result)."""
    bi, res = inputs.prepare(tris, texel, albedo, emission, irradiance)
    bi2, res2, back_of = two_sided.split(bi, res, margin=2)
    return bi2, res2, back_of, res


def panel(z=0.5, lo=0.25, hi=0.75):
    """A single-sided square at height ``z``, facing +z."""
    return scenes.quad_grid(np.array([lo, lo, z]), np.array([hi - lo, 0, 0]),
                            np.array([0, hi - lo, 0]), 1, 1)


def test_open_surfaces_and_the_faces_that_get_a_back():
    """A closed box's faces are not open, a free panel's are; the panel inside an
    emitting box is lit on both sides and gets a back face, the box's walls do not."""
    box = scenes.closed_box(n=2).triangles
    tris = np.concatenate([box, panel()])
    E = np.ones((len(tris), 3))
    bi, res, back_of, one = prepare_two_sided(tris, 0.1, 0.5, E)
    nb = len(one.side)
    opened, _ = two_sided.open_faces(bi)
    panel_faces = np.unique(bi.tri_face[len(box):])
    assert opened[panel_faces].all() and not opened[np.unique(bi.tri_face[:len(box)])].any()
    assert back_of.tolist() == panel_faces.tolist()
    assert bi.n_faces == nb + len(back_of) and (bi.tri_back[len(box):] == nb).all()
    assert (bi.tri_back[:len(box)] == -1).all()
    assert res.side[panel_faces].tolist() == [0] and res.side[nb:].tolist() == [1]
    assert res.two_sided == []
    # the back face's texels are the front's map vertices, with the back's radiance
    f = packed_keys.key_parts(res.baked.keys)[0]
    np.testing.assert_array_equal(res.baked.tri[f == nb], res.baked.tri[f == panel_faces[0]])
    # the same scene without the panel: nothing to split, the very same objects
    bi1, res1, b1, one1 = prepare_two_sided(box, 0.1, 0.5, np.ones((len(box), 3)))
    assert len(b1) == 0 and res1 is one1 and bi1.tri_back is None


@pytest.mark.slow
def test_furnace_of_single_sided_planes_seen_from_both_sides():
    """A closed emitting box (albedo rho, emission E) holding two single-sided
    panels: every visible texel, both sides of each panel included, converges to
    E / (1 - rho).  One-sided (the panels' backs unbaked) the panels' fronts see
    the other panel's back black and the box receives nothing from the backs.

    Tolerance 1 % per face (the closed furnace of `test_indirect` holds 0.5 % on a
    box at 0.1 m; the panels' edges, seen edge-on from the walls, cost more):
    measured -0.68 to -0.82 % on the walls, -0.23 to -0.32 % on the four panel
    sides at 0.1 m texels (-0.13 to -0.43 % at 0.05 m)."""
    rho, E = 0.5, 1.0
    box = scenes.closed_box(n=2).triangles
    tris = np.concatenate([box, panel(0.35), panel(0.65)[:, ::-1]])
    bi, res, back_of, _ = prepare_two_sided(tris, 0.1, rho, np.full((len(tris), 3), E))
    assert len(back_of) == 2
    tr = visibility.build(tris)
    ind, Ei = solve(bi, res, tr, threshold=1e-4, form_factors="analytic")
    tx = ind.texels
    seen = tx.area > 0
    total = E + tx.radiance0 + tx.albedo * Ei / np.pi
    Y = total @ radiosity.LUMA
    want = E / (1 - rho)
    for f in np.unique(tx.face):
        sel = seen & (tx.face == f)
        mean = float((Y[sel] * tx.area[sel]).sum() / tx.area[sel].sum())
        assert abs(mean / want - 1) < 0.01, (f, mean / want - 1)
    assert seen[np.isin(tx.face, np.arange(len(res.side))[-2:])].mean() > 0.9
