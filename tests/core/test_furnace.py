"""Closed furnaces on many-face geometry: the inter-reflection keeps its energy.

Every visible texel starts at radiance c, albedo rho everywhere, the scene closed:
irradiance / pi must converge to c / (1 - rho) (``tests/core/furnace.py``).  A loss
eps per bounce shows as about rho eps / (1 - rho): 1x at albedo 0.5, 4x at 0.8, 19x
at 0.95, so white interiors need a transport that loses nothing.  Bounds (the
issue's): 0.3 %, 0.5 % and 1.5 % at albedo 0.5, 0.8 and 0.95.  The atrium's
furnace is in ``tests/blender/test_indirect_bake.py`` (laid out per object, as the
add-on does); ``bench/bench_furnace.py`` prints the whole table.
"""
import pytest

from shadow_maps.core import visibility

import scenes  # noqa: E402  (sample_blends/, on the path from tests/conftest.py)
from furnace import furnace_indirect, texel_mean, with_albedo  # noqa: E402
from inputs import furnace_bake

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

BOUNDS = {0.5: 0.003, 0.8: 0.005, 0.95: 0.015}


def furnace_errors(tris, texel, lamp, c=0.5):
    """{rho: relative error of the texel mean} over BOUNDS' albedos, one set of factors."""
    rhos = sorted(BOUNDS)
    bi, res = furnace_bake(tris, texel, rhos[0], c, lamp)
    ind = furnace_indirect(bi, res, visibility.build(bi.triangles), c, threshold=1e-4)
    out = {}
    for rho in rhos:
        if rho != rhos[0]:
            with_albedo(ind, rho)
        for _ in ind.steps():
            pass
        out[rho] = texel_mean(ind) / (c / (1 - rho)) - 1
    ind.close()
    return out, ind


@pytest.mark.parametrize("texel", [0.5, 0.25, 0.1])
def test_furnace_of_stacked_objects_thin_gaps_and_small_faces(texel):
    """``scenes.stacked_room``: boxes on boxes (coincident faces), a thin table top,
    books 1 cm apart, a crate 2 mm above the floor, a panel 1 cm off a wall, a heap
    of 4 cm cubes and a sphere, in a closed room of single-sided walls; every
    texel size from texels much larger than the small faces (0.5 m: a cube's face
    holds one map vertex) to 0.1 m.  Before the rows were balanced and faces flush
    against a coincident one buried, 0.5 m read -10.9 / -17.7 / -40.7 %."""
    errs, ind = furnace_errors(scenes.stacked_room().triangles, texel, (2.0, 1.0, 2.0))
    print(f"stacked room furnace at {texel} m: "
          + ", ".join(f"{rho}: {100 * e:+.2f} %" for rho, e in errs.items()))
    led = ind.solver.ledger()
    assert led["lost"] < 0.01                          # the last solve's ledger
    for rho, err in errs.items():
        assert abs(err) < BOUNDS[rho], (rho, err)
