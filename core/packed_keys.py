"""Three small non-negative integers packed into one sortable int64 key.

``pack(a, b, c) = (a << 42) | (b << 21) | c`` with ``b`` and ``c`` in ``[0, 2**21)``
(``a`` as well): sorting keys orders by ``a``, then ``b``, then ``c``.  Texel keys are ``pack(face, j, i)`` (:func:`texel_keys`); elements and patches of
the indirect pass, and the cubes of `direct.near_any`, use the same packing.

Nothing here imports Blender.
"""
import numpy as np

__all__ = ["BITS", "LIMIT", "pack", "unpack", "texel_keys", "key_parts", "find_keys",
           "neighbour_keys"]

#: Bits of each of the two low fields.
BITS = 21
#: Fields must lie in ``[0, LIMIT)``.
LIMIT = 1 << BITS
_MASK = LIMIT - 1


def pack(a, b, c):
    """(...) int64 keys ``(a << 42) | (b << 21) | c`` (fields in ``[0, LIMIT)``)."""
    return ((np.asarray(a, np.int64) << (2 * BITS)) | (np.asarray(b, np.int64) << BITS)
            | np.asarray(c, np.int64))


def unpack(keys):
    """``(a, b, c)`` of keys made by :func:`pack`."""
    k = np.asarray(keys, np.int64)
    return k >> (2 * BITS), (k >> BITS) & _MASK, k & _MASK


def texel_keys(face, i, j):
    """(n,) int64 keys ``(face << 42) | (j << 21) | i`` (:func:`pack`): sorting
    them orders texels by face, row, column; ``key + (dj << 21) + di`` is a neighbour."""
    return pack(face, j, i)


def key_parts(keys):
    """(face, i, j) of packed texel keys."""
    f, j, i = unpack(keys)
    return f, i, j


def find_keys(sorted_keys, want):
    """Index of each ``want`` key in ``sorted_keys`` (ascending), -1 where absent."""
    want = np.asarray(want, np.int64)
    if not len(sorted_keys):
        return np.full(want.shape, -1, np.int64)
    at = np.minimum(np.searchsorted(sorted_keys, want), len(sorted_keys) - 1)
    return np.where(sorted_keys[at] == want, at, -1)


def neighbour_keys(keys, offsets):
    """(n, k) keys of the grid neighbours ``(di, dj)`` of each key; -1 where the
    neighbour would fall off the grid (negative index)."""
    f, i, j = key_parts(keys)
    off = np.asarray(offsets, np.int64).reshape(-1, 2)
    ni = i[:, None] + off[None, :, 0]
    nj = j[:, None] + off[None, :, 1]
    ok = (ni >= 0) & (nj >= 0)
    return np.where(ok, texel_keys(f[:, None], np.maximum(ni, 0), np.maximum(nj, 0)), -1)
