"""Element nodes on the faces' map grids (the indirect pass's elements).

On each face, along each axis, the map vertices ``0, stride, 2 stride, ...,
res - 1`` (an axis shorter than ``stride``: its middle vertex), and on an axis at
least ``2 stride`` long also ``1`` and ``res - 2`` (`EDGE_NODES`), held as CSR
arrays over faces; a texel's nearest node and the two nodes around it; and
the elements themselves (:func:`build_elements`): the texel on each node, moved
to a neighbour that looks out where the node's is buried or hidden.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .packed_keys import BITS, find_keys, pack, unpack

__all__ = ["axis_nodes", "nearest_node", "bracket", "Elements", "build_elements", "HIDDEN",
           "BURIAL_PROBE"]

#: Also a node one map vertex in from each end of an axis at least ``2 stride`` long:
#: indirect light changes fastest beside a junction (a floor beside a lit wall).
#: What they change is measured in docs/bake.md (Elements).
EDGE_NODES = True
#: An element's node that sees more than this fraction of its test rays meet the
#: unlit side of surfaces is hidden: the element receives at another of its texels.
HIDDEN = 0.5
#: Test rays per node (and per candidate texel) of that check.
BURIAL_PROBE = 16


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


class Elements(NamedTuple):
    """The indirect pass's elements (:func:`build_elements`)."""
    texel: np.ndarray       #: (Ne,) texel index of each element
    of_texel: np.ndarray    #: (N,) element of each texel, -1: none
    ab: np.ndarray          #: (Ne, 2) the element's node (a, b) on its face's grid
    key: np.ndarray         #: (Ne,) (face, a, b) packed, ascending
    texel_ok: np.ndarray    #: (N,) bool: the texel belongs to an element
    axes_u: tuple           #: :func:`axis_nodes` of every face along u
    axes_v: tuple           #: ... and along v


def build_elements(tx, res, stride, hidden_fraction):
    """Elements: the texels on each face's grid nodes (vectorized over faces).

    Parameters
    ----------
    tx : texels.Texels
        Every baked map vertex (``face``, ``i``, ``j``, ``area``).
    res : (F, 2) int
        The faces' map resolutions.
    stride : int
        Texels between nodes (`indirect.choose_stride`).
    hidden_fraction : callable(idx) -> (k,) float
        The share of test rays of texels ``idx`` that meet the unlit side of
        surfaces (:data:`BURIAL_PROBE` rays; zeros without a tracer).

    Returns
    -------
    Elements
    """
    axes_u = axis_nodes(res[:, 0], stride)
    axes_v = axis_nodes(res[:, 1], stride)
    (ou, pu), (ov, pv) = axes_u, axes_v
    a = nearest_node(ou, pu, tx.face, tx.i)
    b = nearest_node(ov, pv, tx.face, tx.j)
    el_key = pack(tx.face, a, b)                        # (face, a, b) of the nearest node
    on_node = (pu[ou[tx.face] + a] == tx.i) & (pv[ov[tx.face] + b] == tx.j)
    nodes = np.flatnonzero(on_node)
    nodes = nodes[np.argsort(el_key[nodes], kind="stable")]
    keys = el_key[nodes]
    at = find_keys(keys, el_key)
    of = at.copy()
    # texels whose node has no texel: the nearest element of their face
    lost = np.flatnonzero(at < 0)
    if len(lost):
        nf = tx.face[nodes]
        lo = np.searchsorted(nf, tx.face[lost], side="left")
        hi = np.searchsorted(nf, tx.face[lost], side="right")
        cnt = hi - lo
        has = cnt > 0
        lost, lo, cnt = lost[has], lo[has], cnt[has]
        if len(lost):
            owner = np.repeat(np.arange(len(lost)), cnt)
            cand = np.repeat(lo - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt) \
                + np.arange(cnt.sum())
            d = ((tx.i[lost[owner]] - tx.i[nodes[cand]]) ** 2
                 + (tx.j[lost[owner]] - tx.j[nodes[cand]]) ** 2)
            best = np.lexsort((cand, d, owner))
            head = np.r_[True, owner[best][1:] != owner[best][:-1]]
            of[lost[owner[best][head]]] = cand[best][head]
    keep = of >= 0
    # an element whose node has no area (buried under an object, off the face)
    # or looks out from inside geometry (most rays meet the unlit side of
    # surfaces: a floor under a wall of abutting boxes) receives at its texel
    # that looks out best instead, of largest area, nearest the node on ties:
    # a hidden point would receive nothing for the visible area it stands for,
    # and everything looking at that area would see it black
    nodes = nodes.copy()
    hidden = hidden_fraction(nodes)
    dead = np.flatnonzero((tx.area[nodes] <= 0) | (hidden > HIDDEN))
    if len(dead):
        is_dead = np.zeros(len(nodes), bool)
        is_dead[dead] = True
        mine = np.flatnonzero(keep & (tx.area > 0) & is_dead[np.maximum(of, 0)])
        if len(mine):
            e = of[mine]
            d2 = (tx.i[mine] - tx.i[nodes[e]]) ** 2 + (tx.j[mine] - tx.j[nodes[e]]) ** 2
            h = np.round(hidden_fraction(mine) * BURIAL_PROBE)
            order = np.lexsort((d2, -tx.area[mine], h, e))    # per element: best first
            first = np.r_[True, e[order][1:] != e[order][:-1]]
            nodes[e[order][first]] = mine[order][first]
    return Elements(texel=nodes, of_texel=of, ab=np.stack(unpack(keys)[1:], 1), key=keys,
                    texel_ok=keep, axes_u=axes_u, axes_v=axes_v)
