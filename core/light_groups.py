"""Light groups: one map set per group of emitters, on the full bake's layout.

Every group is baked on its own (its emitters, its emissive triangles, the full
inter-reflection) on the full bake's faces, atlas, baked sides and back faces, so
its pages line up texel for texel with the full bake's.  The per-group bakes take
their own sampling decisions (edge samples, penumbra rays, shot order, texel
refinement), so their plain sum differs from the full bake by the bake's own
decision noise (measured in ``docs/bake.md``, "Light groups"); :func:`normalize`
scales every group's texel by ``full / sum`` (per RGB channel), so the groups at
intensity 1 add up to the full bake within float rounding, and each group keeps
its own share of every texel.

Nothing here imports Blender.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import packed_keys, source_split, two_sided
from .bake.assembly import fill_pages

__all__ = ["labels", "group_input", "with_sides", "normalize", "bake_groups", "share_factors"]


def labels(bi, emitter_group, tri_group):
    """Sorted distinct group names (list of str) of the emitters (``emitter_group``
    (E,)) and of the emissive triangles (``tri_group`` (T,), where ``bi.tri_emission``
    is not black)."""
    lit = np.any(np.asarray(bi.tri_emission) != 0, axis=1)
    return sorted(set(map(str, emitter_group)) | set(map(str, np.asarray(tri_group)[lit])))


def group_input(bi, emitter_group, tri_group, group):
    """A copy of ``bi`` lit by group ``group`` only: its emitters (``emitter_group``
    (E,) names, one per ``bi.emitters``) and emission on its triangles
    (``tri_group`` (T,) names); the other emissive triangles become black."""
    keep = [em for em, g in zip(bi.emitters, emitter_group) if str(g) == group]
    mine = np.asarray([str(g) == group for g in tri_group], bool)
    emission = np.where(mine[:, None], np.asarray(bi.tri_emission, np.float64), 0.0)
    return dataclasses.replace(bi, emitters=keep, tri_emission=emission)


def with_sides(bi, result, side):
    """``result`` (a direct bake of ``bi``) with each face baked on ``side`` (F,)
    (the full bake's: 0 front, 1 back): faces whose own side rule chose the other
    side swap their texels' radiance and ``other``; pages refilled."""
    side = np.asarray(side, np.int8)
    t = result.baked
    f = packed_keys.key_parts(t.keys)[0]
    flip = (np.asarray(result.side)[f] != side[f]) & (side[f] >= 0)
    if not flip.any():
        return dataclasses.replace(result, side=side.copy())
    rad = np.where(flip[:, None], t.other, t.radiance).astype(np.float32)
    other = np.where(flip[:, None], t.radiance, t.other).astype(np.float32)
    extra = {}
    if t.direction is not None and t.other_direction is not None:
        extra = dict(direction=np.where(flip[:, None], t.other_direction, t.direction),
                     other_direction=np.where(flip[:, None], t.direction, t.other_direction))
    baked = dataclasses.replace(t, radiance=rad, other=other, **extra)
    faces = np.flatnonzero(side >= 0)
    pages = fill_pages(bi, faces, t.keys, np.asarray(rad, np.float64))
    return dataclasses.replace(result, side=side.copy(), baked=baked, pages=pages)


def normalize(full_pages, group_pages):
    """Scale the groups' pages so that they add up to ``full_pages``.

    Parameters
    ----------
    full_pages : list of (H, W, 4) float32
        The full bake's pages (RGB radiance, alpha coverage).
    group_pages : list (one per group) of lists of (H, W, 4) float32
        Each group's pages on the same atlas.

    Returns
    -------
    pages : list (one per group) of lists of (H, W, 4) float32
        ``group * full / sum(groups)`` per texel and channel, alpha the full's;
        where the groups hold nothing but the full bake does, each group gets
        ``full / K``.
    stats : dict
        ``max_ratio_error``: largest ``|sum / full - 1|`` over texels with
        ``full`` above 1e-3 of the page's largest value (the decision noise),
        ``rms_ratio_error`` its root mean square over those texels;
        ``unowned``: texel channels the groups left black and the full did not.
    """
    K = len(group_pages)
    out = [[] for _ in range(K)]
    worst, unowned, sq, n = 0.0, 0, 0.0, 0
    for p, F in enumerate(full_pages):
        F = np.asarray(F, np.float64)
        G = np.stack([np.asarray(g[p], np.float64)[..., :3] for g in group_pages])
        S = G.sum(axis=0)
        rgb = F[..., :3]
        have = S > 0
        scale = np.where(have, rgb / np.where(have, S, 1.0), 0.0)
        bright = rgb > 1e-3 * max(float(rgb.max()), 1e-30)
        if (bright & have).any():
            err = (S / np.where(rgb > 0, rgb, 1.0) - 1.0)[bright & have]
            worst = max(worst, float(np.abs(err).max()))
            sq, n = sq + float(err @ err), n + len(err)
        lone = ~have & (rgb != 0)
        unowned += int(lone.sum())
        for k in range(K):
            g = np.where(have, G[k] * scale, np.where(lone, rgb / K, 0.0))
            out[k].append(np.concatenate([g, F[..., 3:]], axis=-1).astype(np.float32))
    return out, dict(max_ratio_error=worst, rms_ratio_error=(sq / n) ** 0.5 if n else 0.0,
                     unowned=unowned)


def bake_groups(bi, full_result, emitter_group, tri_group, direct, finish, back=None):
    """Bake every group on the full bake's layout; generator of (k, K) steps whose
    return value is ``{group: pages}`` before :func:`normalize`.

    Parameters
    ----------
    bi : BakeInput
        The input the full direct pass ran on (before any back faces).
    full_result : BakeResult
        That direct pass's result (its ``side`` is imposed on every group).
    emitter_group, tri_group : see :func:`group_input`
    direct : callable
        ``direct(bake_input) -> BakeResult``: a direct pass (generator allowed:
        then its steps are passed through and its return value taken).
    finish : callable
        ``finish(bake_input, direct_result) -> pages``: what the full bake did after
        its direct pass (inter-reflection, hidden texels), for one group
        (generator allowed, as ``direct``).
    back : (bi2, back_of), optional
        The full bake's input with back faces and the faces that got one
        (`two_sided`): every group gets the same back faces.
    """
    groups = labels(bi, emitter_group, tri_group)
    out = {}
    for k, g in enumerate(groups):
        gi = group_input(bi, emitter_group, tri_group, g)
        res = yield from _run(direct(gi))
        res = with_sides(gi, res, full_result.side)
        if back is not None and len(back[1]):
            bi2 = group_input(back[0], emitter_group, tri_group, g)
            res = two_sided.back_result(bi2, res, back[1])
            gi = bi2
        out[g] = yield from _run(finish(gi, res))
        yield k + 1, len(groups)
    return out


def _run(value):
    """The return value of ``value`` when it is a generator (its steps passed on)."""
    if hasattr(value, "send") and hasattr(value, "__next__"):
        return (yield from value)
    return value


def share_factors(ind, full):
    """Give ``ind`` (an :class:`.indirect.Indirect` of one group, set up, no factors
    yet) the factors of ``full`` (the full bake's, prepared): its factor matrix or
    cached columns, landing, transfer and world shares, row gains; then run the
    group's own source split (its light).  The elements and patches must be the
    same (they are on the same layout and sides); returns False (nothing changed)
    when they are not, and ``ind`` computes its own factors."""
    a, b, sa, sb = ind.elements, full.elements, ind.solver, full.solver
    if (not full.prepared or ind.prepared or len(a) != len(b)
            or sa.n_patches != sb.n_patches or not np.array_equal(a.points, b.points)
            or not np.array_equal(sa.patch_of, sb.patch_of)):
        return False
    ind.take_factors(full.factor_share())
    if ind.splits:
        E = source_split.split_correction(ind)
        sa.irradiance += E
        sa.B += a.albedo * E / np.pi
    return True
