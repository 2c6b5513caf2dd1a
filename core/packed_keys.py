"""Three small non-negative integers packed into one sortable int64 key.

``pack(a, b, c) = (a << 42) | (b << 21) | c`` with ``b`` and ``c`` in ``[0, 2**21)``
(``a`` as well): sorting keys orders by ``a``, then ``b``, then ``c``.  Texel keys are ``pack(face, j, i)`` (`sampling.texel_keys`); elements and patches of
the indirect pass, and the cubes of `direct.near_any`, use the same packing.

Nothing here imports Blender.
"""
import numpy as np

__all__ = ["BITS", "LIMIT", "pack", "unpack"]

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
