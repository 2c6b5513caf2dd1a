"""The indirect pass's factor rows before the first shot.

:meth:`.indirect.Indirect.factor_steps` computes every element's row of factors
to the patches once, before the solve, in one of two ways:

* the hemicube's rows (:func:`.hemicube.receiver_rows` through the factor pool),
  the first bounce's brightest patches then given occluded analytic columns
  (:func:`exact_steps`);
* with analytic factors, every patch's column (:func:`analytic_steps`), the rows
  balanced to what a coarse hemicube at each element sees.

:func:`balance_rows` scales a row to the share of its hemisphere that meets baked
surfaces; :func:`patch_shares` gives the solver each patch's world and other
shares for the ledger.  Functions of the solver (:class:`.radiosity.Solver`),
its receivers and the factor pool (:class:`.factor_pool.FactorPool`): no state
of their own.

Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

from . import radiosity

__all__ = ["balance_rows", "patch_shares", "dead_patches", "analytic_steps", "exact_steps",
           "EXACT_SHARE", "EXACT_PATCHES", "EXACT_NEAR", "BALANCE_GAIN", "BALANCE_RES",
           "BALANCE_OPEN"]

#: The hemicube's patches that carry the first :data:`EXACT_SHARE` of the first
#: bounce's power (at most :data:`EXACT_PATCHES` of them) get analytic factors
#: (:func:`exact_steps`).
EXACT_SHARE = 0.9
EXACT_PATCHES = 256
#: ... from receivers farther than this many patch radii (nearer ones, beside a
#: junction, keep the hemicube's: it resolves a near patch well, and point
#: factors there miss light that goes into the corner).
EXACT_NEAR = 4.0
#: Largest gain (and 1 / the largest loss) :func:`balance_rows` gives a row.
BALANCE_GAIN = 4.0
#: Hemicube resolution of the shares analytic rows are balanced to.
BALANCE_RES = 16
#: World share of a hemicube beyond which analytic rows keep their own sum
#: (plus what the hemicube sees lost), see :func:`balance_rows`.
BALANCE_OPEN = 0.02


def patch_shares(sv, rc, shares):
    """Give the solver ``sv`` each patch's world and other shares (``escape``,
    ``absorb``: its elements' area-weighted means of their hemicube ``shares``
    (world, other, lost; (Ne, 3)): a patch's light leaves as its elements'
    hemispheres see), for the ledger."""
    A = np.bincount(sv.patch_of, rc.area, minlength=sv.n_patches)
    for k, name in enumerate(("escape", "absorb")):
        num = np.bincount(sv.patch_of, rc.area * shares[:, k], minlength=sv.n_patches)
        setattr(sv, name, np.where(A > 0, num / np.where(A > 0, A, 1.0), 0.0))


def dead_patches(sv, rc):
    """(M,) bool: patches whose elements hold no area (they never shoot)."""
    return np.bincount(sv.patch_of, rc.area, minlength=sv.n_patches) <= 0


def analytic_steps(sv, rc, pool, items, chunk=64):
    """Generator (yields the fraction done): every patch's analytic column into
    the solver's matrix, then the rows balanced (:func:`balance_rows`) to the
    shares a coarse hemicube (:data:`BALANCE_RES`) at each element sees.
    Returns ``(shares (Ne, 3), row gains (Ne,))``.

    ``sv``: the solver (its column hook gives the analytic columns); ``rc``: its
    receivers (the elements); ``pool``: the factor pool; ``items``: the
    :class:`.factor_pool.HitItems` of the hemicube's rays."""
    shares = np.zeros((len(rc), 3))
    coarse = np.zeros((len(rc), sv.n_patches), np.float32)
    step = max(64, (len(rc) + 9) // 10)
    for a in range(0, len(rc), step):
        b = min(len(rc), a + step)
        coarse[a:b], shares[a:b] = pool.rows(rc.points[a:b], rc.normals[a:b], items,
                                             sv.n_patches, BALANCE_RES, shares=True)
        yield 0.2 * b / len(rc)
    patch_shares(sv, rc, shares)
    every = np.arange(sv.n_patches)
    for a in range(0, len(every), chunk):
        sv.factors_to(every[a:a + chunk])
        yield 0.2 + 0.8 * min(1.0, (a + chunk) / len(every))
    # a receiving point whose analytic factors see almost nothing of what its
    # hemicube sees (every shadow ray blocked at a contact) takes the hemicube's row
    want = 1.0 - shares[:, 0] - shares[:, 1]
    blind = np.flatnonzero((sv.matrix.sum(axis=1) < 0.5 * want) & (want > 0.05))
    if len(blind):
        sv.matrix[blind] = coarse[blind]
    del coarse
    gain = balance_rows(sv.matrix, shares, dead=dead_patches(sv, rc), exact=True)
    sv.transfer[:] = 1.0        # balanced rows: what lands is what they receive
    return shares, gain


def exact_steps(rows, sv, rc, pool, polygons, contours, chunk=32):
    """Generator (yields the fraction done) giving the first bounce's brightest
    patches occluded analytic columns in the hemicube's ``rows`` (Ne, M), in place:
    those carrying the first :data:`EXACT_SHARE` of its power that lands on a
    receiver (:data:`EXACT_PATCHES` at most), from receivers beyond
    :data:`EXACT_NEAR` patch radii.  Each row keeps the hemicube's sum (the solid
    angle it sees, exact in a closed room): the rest of the row takes up the
    difference.  A 32-pixel hemicube aliases a small bright source seen from afar
    (a sun patch seen from a wall): a room lit through a window had its walls
    2-3 % off a gather of the same maps, either way (``docs/bake.md``).  Returns the
    number of patches given analytic columns.

    ``sv``, ``rc``, ``pool``: as :func:`analytic_steps`; ``polygons`` (M, K, 3) and
    ``contours``: the patches' (the solver's polygons, `patches.patch_geometry`)."""
    power = np.bincount(sv.patch_of, (rc.radiance0 @ radiosity.LUMA) * rc.area,
                        minlength=sv.n_patches)
    power *= radiosity.weighted_columns(rc.area, rows) / sv.patch_area     # the share that lands
    if power.sum() <= 0 or EXACT_PATCHES <= 0:
        return 0
    order = np.lexsort((np.arange(sv.n_patches), -power))
    order = order[power[order] > 0]
    upto = np.searchsorted(np.cumsum(power[order]), EXACT_SHARE * power.sum()) + 1
    ms = np.sort(order[:min(upto, EXACT_PATCHES)])
    poly = polygons[ms]
    centre = poly.mean(axis=1)
    radius = np.linalg.norm(poly - centre[:, None], axis=2).max(axis=1)
    jobs, cols = [], []
    for a in range(0, len(ms), chunk):
        part = [(int(m), np.flatnonzero(np.linalg.norm(rc.points - centre[a + k], axis=1)
                                        > EXACT_NEAR * radius[a + k]))
                for k, m in enumerate(ms[a:a + chunk].tolist())]
        cols += pool.factors(rc.points, rc.normals, polygons, part, contours)
        jobs += part
        yield min(1.0, (a + chunk) / len(ms))
    total = rows.sum(axis=1, dtype=np.float64)
    old = np.zeros(len(rc))
    new = np.zeros(len(rc))
    for (m, far), c in zip(jobs, cols):
        old[far] += rows[far, m]
        new[far] += c
    rest = total - old
    scale = np.where(rest > 1e-6, (total - new) / np.where(rest > 1e-6, rest, 1.0), 1.0)
    rows *= np.clip(scale, 0.0, 2.0).astype(rows.dtype)[:, None]
    for (m, far), c in zip(jobs, cols):
        rows[far, m] = c
    return len(ms)


def balance_rows(matrix, shares, gain=None, dead=None, exact=False):
    """Scale each receiver's row of ``matrix`` (Ne, M), in place, so that it sums to
    the share of its hemisphere that meets baked surfaces: ``1 - world - other``
    of its hemicube ``shares`` (Ne, 3).  The hemicube's *lost* cells (the back of a
    surface, a map vertex without an element: a receiving point at a junction, a
    crack between abutting boxes) then stand for the light of the rest of the row,
    not for black; a closed furnace is exact at the elements.  The gain is clipped
    to [1 / ``gain``, ``gain``] (:data:`BALANCE_GAIN`); rows summing to 0 stay.
    ``dead`` (M,) bool: patches that hold no area (every texel of theirs buried):
    what a row gives them is lost too, their columns are emptied.  ``exact``: the
    rows are analytic factors.  Where the hemicube sees no world, its cells tell
    exactly how much of the hemisphere is surface; where the world shows, a coarse
    hemicube's share of it aliases (about 1 % of a unit square's factor at 16 cells)
    and the analytic row is exact but for what the hemicube sees lost: the target
    goes from the first to ``row + lost`` as the world's share grows to
    :data:`BALANCE_OPEN`.  Returns the (Ne,) gains applied."""
    gain = BALANCE_GAIN if gain is None else float(gain)
    if dead is not None and np.any(dead):
        matrix[:, np.flatnonzero(dead)] = 0
    total = np.asarray(matrix.sum(axis=1, dtype=np.float64)).reshape(-1)
    want = np.clip(1.0 - shares[:, 0] - shares[:, 1], 0.0, 1.0)
    if exact:
        w = np.clip(1.0 - (shares[:, 0] + shares[:, 1]) / BALANCE_OPEN, 0.0, 1.0)
        want = w * want + (1.0 - w) * (total + shares[:, 2])
    g = np.where(total > 1e-9, want / np.where(total > 1e-9, total, 1.0), 1.0)
    g = np.clip(g, 1.0 / gain, gain)
    matrix *= g.astype(matrix.dtype)[:, None]
    return g
