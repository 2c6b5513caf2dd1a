"""Element nodes on the faces' map grids (the indirect pass's elements).

On each face, along each axis, the map vertices ``0, stride, 2 stride, ...,
res - 1`` (an axis shorter than ``stride``: its middle vertex), and on an axis at
least ``2 stride`` long also ``1`` and ``res - 2`` (`EDGE_NODES`), held as CSR
arrays over faces; a texel's nearest node and the two nodes around it.
"""
from __future__ import annotations

import numpy as np

from .packed_keys import BITS

__all__ = ["axis_nodes", "nearest_node", "bracket"]

#: Also a node one map vertex in from each end of an axis at least ``2 stride`` long:
#: indirect light changes fastest beside a junction (a floor beside a lit wall).
#: What they change is measured in docs/bake.md (Elements).
EDGE_NODES = True


def axis_nodes(res, stride):
    """Element nodes along one axis of every face: CSR ``(offsets (F+1,), pos)``.

    ``0, stride, ..., res - 1`` where the axis is at least ``stride`` long,
    else its middle map vertex."""
    res = np.asarray(res, np.int64)
    long = res - 1 >= stride
    reg = -(-res // stride)                               # 0, stride, ... below res
    extra = ((res - 1) % stride) != 0                     # res - 1 not on the grid
    count = np.where(long, reg + extra, 1)
    offsets = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
    owner = np.repeat(np.arange(len(res)), count)
    k = np.arange(offsets[-1]) - offsets[owner]
    pos = np.where(long[owner], np.minimum(k * stride, res[owner] - 1), (res[owner] - 1) // 2)
    edged = np.flatnonzero(res - 1 >= 2 * stride) if EDGE_NODES and stride > 1 else []
    if len(edged):
        f = np.concatenate([owner, edged, edged])
        p = np.concatenate([pos, np.ones(len(edged), np.int64), res[edged] - 2])
        key = np.unique((f << BITS) + p)                  # sorted, without repeats
        f, pos = key >> BITS, key & ((1 << BITS) - 1)
        offsets = np.concatenate([[0], np.cumsum(np.bincount(f, minlength=len(res)))])
        offsets = offsets.astype(np.int64)
    return offsets, pos


def nearest_node(offsets, pos, f, x):
    """Index (within face ``f``'s nodes) of the node nearest ``x`` (ties: lower)."""
    key = (np.repeat(np.arange(len(offsets) - 1), np.diff(offsets)) << BITS) + pos
    q = (f << BITS) + x
    k = np.searchsorted(key, q, side="left")            # first node >= x
    lo, hi = offsets[f], offsets[f + 1] - 1
    right = np.clip(k, lo, hi)
    left = np.clip(k - 1, lo, hi)
    use_left = (x - pos[left]) <= (pos[right] - x)
    return np.where(use_left, left, right) - lo


def bracket(offsets, pos, f, x):
    """Nodes (a0, a1) within face ``f`` around ``x`` and the weight of a1."""
    n = offsets[f + 1] - offsets[f]
    key = (np.repeat(np.arange(len(offsets) - 1), np.diff(offsets)) << BITS) + pos
    k = np.searchsorted(key, (f << BITS) + x, side="right") - 1 - offsets[f]
    a0 = np.clip(k, 0, np.maximum(n - 2, 0))
    a1 = np.minimum(a0 + 1, n - 1)
    p0, p1 = pos[offsets[f] + a0], pos[offsets[f] + a1]
    w = np.where(p1 > p0, (x - p0) / np.where(p1 > p0, p1 - p0, 1), 0.0)
    return a0, a1, w
