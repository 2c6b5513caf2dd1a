"""Small vector kernels on (..., 3) float64 arrays: rows, unit vectors, tangent frames
and directions given in them.

`unit` and `unit_and_length` differ on purpose: `unit` gives zero where a row
has no length (zero, NaN, or so small that its square underflows); the mesh
code's `unit_and_length` divides such rows by 1 and returns the lengths too.

Nothing here imports Blender.
"""
import numpy as np

__all__ = ["rows", "unit", "unit_and_length", "tangent_frames", "frame_directions"]


def rows(a):
    """``a`` as (N, 3) float64 rows (a single 3-vector gives (1, 3))."""
    return np.asarray(a, dtype=np.float64).reshape(-1, 3)


def unit(v):
    """Unit vectors of ``v`` (..., 3) along the last axis; rows of no length give 0."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def unit_and_length(v):
    """Unit vectors (zero rows stay zero) and lengths of ``v`` (..., 3)."""
    n = np.sqrt(np.einsum("...i,...i->...", v, v))
    with np.errstate(invalid="ignore"):
        out = v / np.where(n > 0, n, 1.0)[..., None]
    return out, n


def tangent_frames(normals):
    """Right-handed orthonormal frames (T, B, N) around unit normals.

    Branchless construction of Duff et al. (2017), continuous except at
    ``N_z = 0``'s sign flip.

    Parameters
    ----------
    normals : ndarray, (N, 3)
        Unit normals.

    Returns
    -------
    t, b : ndarray, (N, 3)
        Tangent and bitangent, ``t x b = normals``.
    """
    x, y, z = normals[:, 0], normals[:, 1], normals[:, 2]
    s = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (s + z)
    b = x * y * a
    t = np.stack([1.0 + s * x * x * a, s * b, -s * x], axis=1)
    bt = np.stack([b, s + y * y * a, -y], axis=1)
    return t, bt


def frame_directions(local, t, b, n):
    """World vectors of ``local`` ones given in frames (x along ``t``, y along ``b``,
    z along ``n``, each (k, 3)): ``local`` (S, 3) shared by every frame or (k, S, 3)
    per frame -> (k, S, 3)."""
    L = local if local.ndim == 3 else local[None]
    return L[..., :1] * t[:, None] + L[..., 1:2] * b[:, None] + L[..., 2:] * n[:, None]
