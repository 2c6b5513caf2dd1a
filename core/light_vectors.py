"""Light vectors at receiver points: the direction part of a directional bake.

The direct pass (:mod:`.direct`, ``directions=True``) sums, per receiver and
side, each emitter's :func:`light_vector` along its :func:`emitter_directions`;
:mod:`.directional` turns the sums into the directional pages (its module doc
derives ``V_i`` and says what gets no direction). Below the bake: this module
needs only vectors and colour.

Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

from .color import LUMA
from .vectors import unit

__all__ = ["MIN_COS", "DIRECTIONAL_KINDS", "ROUND_SIDES", "polygon_vector",
           "emitter_directions", "light_vector"]

#: Floor of ``n0 . l`` in :func:`light_vector`: a light this close to the horizon
#: (about 84 degrees) keeps at most 10 x its irradiance in the tangent part.
MIN_COS = 0.1
#: Emitter kinds whose light gets a direction (the rest is added without one).
DIRECTIONAL_KINDS = ("POINT", "SPOT", "SUN", "AREA", "POLYGON")


#: Sides of the polygon a round (disk, ellipse) area light's direction is taken from.
ROUND_SIDES = 16


def polygon_vector(polygon, points):
    """Unit vector irradiance directions (n, 3) of a uniform polygon (K, 3) seen from
    ``points`` (n, 3): the direction of ``sum_k gamma_k c_k / |c_k|`` (Lambert's edge
    sum; ``c_k = a_k x a_k+1`` of the edge's end points relative to the point,
    ``gamma_k`` the angle between them), oriented towards the polygon.  For a normal
    ``n`` with the whole polygon above its horizon the polygon's form factor is
    proportional to ``n`` dotted with it: the exact direction of a large light."""
    Q = np.asarray(polygon, np.float64).reshape(-1, 3)
    P = np.asarray(points, np.float64).reshape(-1, 3)
    A = Q[None, :, :] - P[:, None, :]                        # (n, K, 3)
    B = np.roll(A, -1, axis=1)
    C = np.cross(A, B)
    norm = np.linalg.norm(C, axis=2)
    gamma = np.arctan2(norm, np.einsum("nki,nki->nk", A, B))
    v = np.einsum("nk,nki->ni", gamma / np.maximum(norm, 1e-300), C)
    towards = np.einsum("ni,ni->n", v, Q.mean(axis=0)[None, :] - P)
    return unit(np.where(towards[:, None] < 0, -v, v))


def emitter_directions(em, points):
    """Unit directions (n, 3) from ``points`` (n, 3) [m] to emitter ``em``, or None
    for an emitter whose light is kept without a direction (meshes; the world, whose
    sun `direct.direct_irradiance` takes apart).

    POINT, SPOT: towards the light's position; SUN: towards the sun (local +Z);
    AREA, POLYGON: the polygon's vector irradiance (:func:`polygon_vector`; a disk
    or ellipse as a polygon of :data:`ROUND_SIDES` sides).
    """
    kind = getattr(em, "kind", None)
    if kind not in DIRECTIONAL_KINDS:
        return None
    P = np.asarray(points, np.float64).reshape(-1, 3)
    if kind == "SUN":
        return np.broadcast_to(-em.direction, P.shape).copy()
    if kind == "POLYGON":
        return polygon_vector(em.polygon, P)
    if kind == "AREA":
        round_ = em.shape not in ("SQUARE", "RECTANGLE")
        return polygon_vector(em.area_polygon(ROUND_SIDES if round_ else None), P)
    return unit(em.position[None, :] - P)


def light_vector(E, l, N):
    """Per-emitter light vectors (n, 4): ``V`` (3, luminance W/m^2 along world
    axes) and ``Y_d = V . N`` (1); module doc.

    Parameters
    ----------
    E : (n, 3) float
        The emitter's irradiance [W/m^2] on the side of normal ``N``.
    l : (n, 3) float
        Unit directions to the emitter.
    N : (n, 3) float
        Unit normals of the side.
    """
    Y = np.asarray(E, np.float64) @ LUMA
    c = np.einsum("ij,ij->i", l, N)
    t = l - c[:, None] * N
    V = Y[:, None] * (N + t / np.maximum(c, MIN_COS)[:, None])
    return np.concatenate([V, Y[:, None]], axis=1)
