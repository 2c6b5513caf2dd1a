"""Form factors of Blender's area lights (square, rectangle, disk, ellipse).

``E = pi * L * F`` for an area light of radiance L (W/(m^2 sr)); receivers are
points (N, 3) with unit normals (N, 3).  Area lights lie in their local XY
plane, centred at the origin, and emit from their front, the local -Z (one-
sided); ``matrix`` is the 4x4 (or 3x4) object-to-world matrix.  Squares and
rectangles go through the polygon kernel (`formfactor`), disks have a closed
form while wholly in front of the receiver, ellipses are area-matched
polygons of `DISK_SIDES` sides.

Nothing here imports Blender.
"""
import math

import numpy as np

from .formfactor import PLANE_TOL, polygon_form_factors
from .vectors import rows, tangent_frames, unit

__all__ = ["disk_form_factor", "area_light_polygon", "area_light_factor", "DISK_SIDES"]

PI = math.pi
#: Sides of the polygon that stands in for a disk or ellipse where no closed
#: form applies.  The polygon has the disk's area (radius scaled by
#: sqrt(2 pi / (n sin(2 pi / n)))).  Its error against the exact disk is
#: bounded by F(circumscribed n-gon) - F(inscribed n-gon) (tested); measured
#: at 128 sides over random receivers: absolute error <= 3e-7 farther than
#: 10 % of the radius from the rim, up to 2.5e-3 within 1 % of it (the
#: polygon's edges cross the rim; inside that band the exact disk is
#: used whenever the disk lies wholly above the receiver's tangent plane).
DISK_SIDES = 128


def disk_form_factor(points, normals, center, normal, radius):
    """Form factor from receivers to a one-sided disk, F (N,).

    Exact (Lambert's light vector of a disk) where the disk lies wholly above
    the receiver's tangent plane; where the plane cuts the disk, the kernel
    evaluates a clipped regular polygon of `DISK_SIDES` sides with the disk's
    area.  Receivers behind the disk get 0.

    With z the receiver's height over the disk, rho its distance from the
    axis, a the radius, S = z^2 + rho^2 + a^2, D = sqrt(S^2 - 4 rho^2 a^2):
    the light vector has the axial part pi/2 (1 - (z^2 + rho^2 - a^2)/D) and
    the radial part 2 pi z rho a^2 / (D (S + D)), pointing at the disk, and
    F = N . (light vector) / pi.

    Parameters
    ----------
    points, normals : array_like, (N, 3)
    center, normal : array_like, (3,)
        Disk centre and its front (emitting) normal.
    radius : float
    """
    P, N = rows(points), rows(normals)
    c = np.asarray(center, dtype=np.float64)
    ne = unit(normal)
    a = float(radius)
    v = P - c
    z = v @ ne
    rv = v - z[:, None] * ne
    rho = np.linalg.norm(rv, axis=1)
    rh = np.divide(rv, rho[:, None], out=np.zeros_like(rv), where=rho[:, None] > 0)
    S = z * z + rho * rho + a * a
    D = np.sqrt(np.maximum(S * S - 4 * rho * rho * a * a, 0.0))
    T = z * z + rho * rho - a * a
    Dsafe = np.where(D > 0, D, 1.0)
    DmT = np.where(T > 0, 4 * a * a * z * z / np.where(D + T > 0, D + T, 1.0), D - T)
    phz = 0.5 * PI * DmT / Dsafe
    phr = 2 * PI * z * rho * a * a / (Dsafe * (S + D))
    F = -(phz * (N @ ne) + phr * np.einsum("ij,ij->i", N, rh)) / PI
    # wholly above the tangent plane: lowest rim point has N.(x - P) >= 0
    low = -np.einsum("ij,ij->i", v, N) - a * np.sqrt(np.maximum(1.0 - (N @ ne) ** 2, 0.0))
    front = z > PLANE_TOL * a
    exact = front & (low >= 0) & (D > 0)
    out = np.where(exact, np.maximum(F, 0.0), 0.0)
    rest = front & ~exact
    if np.any(rest):
        t, b = tangent_frames(ne[None])
        poly = _regular_polygon(c, t[0] * a, b[0] * a, DISK_SIDES)   # front: t x b = ne
        out[rest] = polygon_form_factors(P[rest], N[rest], poly[None])[:, 0]
    return out


def _regular_polygon(c, u, v, n):
    """Area-matched n-gon c + rho (cos p u + sin p v), front by u x v."""
    scale = math.sqrt(2 * PI / (n * math.sin(2 * PI / n)))
    p = np.arange(n) * (2 * PI / n)
    return c + scale * (np.cos(p)[:, None] * u + np.sin(p)[:, None] * v)


def _frame(matrix):
    M = np.asarray(matrix, dtype=np.float64)
    return M[:3, :3], M[:3, 3]


def area_light_polygon(matrix, shape="SQUARE", size=1.0, size_y=None, n_sides=None):
    """World vertices of a Blender area light, front = its local -Z.

    Parameters
    ----------
    matrix : array_like, (4, 4) or (3, 4)
        Object-to-world matrix.
    shape : {'SQUARE', 'RECTANGLE', 'DISK', 'ELLIPSE'}
    size, size_y : float
        Blender ``size`` / ``size_y`` (side lengths, or diameters); ``size_y``
        is used by RECTANGLE and ELLIPSE only.
    n_sides : int, optional
        Sides for DISK / ELLIPSE (default `DISK_SIDES`); area-matched.

    Returns
    -------
    ndarray, (K, 3)
        Vertices, counter-clockwise seen from the emitting side (so the
        formfactor module's front is the light's -Z, also under mirroring).
    """
    R, t = _frame(matrix)
    shape = shape.upper()
    sx = float(size)
    sy = float(size_y if (size_y is not None and shape in ("RECTANGLE", "ELLIPSE")) else size)
    if shape in ("SQUARE", "RECTANGLE"):
        loc = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]], float) * [0.5 * sx, 0.5 * sy]
    elif shape in ("DISK", "ELLIPSE"):
        n = int(n_sides or DISK_SIDES)
        loc = _regular_polygon(np.zeros(2), np.array([0.5 * sx, 0.0]),
                               np.array([0.0, -0.5 * sy]), n)     # clockwise from +Z
    else:
        raise ValueError(f"unknown area light shape {shape!r}")
    poly = np.c_[loc, np.zeros(len(loc))] @ R.T + t
    front = -R[:, 2]
    nrm = np.cross(poly[1] - poly[0], poly[2] - poly[0])
    if nrm @ front < 0:
        poly = poly[::-1].copy()
    return poly


def area_light_factor(points, normals, matrix, shape="SQUARE", size=1.0, size_y=None):
    """Form factor F (N,) of a Blender area light, ``E = pi * L * F``.

    SQUARE and RECTANGLE are exact (the kernel on the rectangle).  A DISK
    whose matrix is a similarity uses `disk_form_factor` (exact while fully
    in front, a clipped `DISK_SIDES`-gon otherwise); ELLIPSE, and a disk
    under non-uniform scale, use the area-matched `DISK_SIDES`-gon
    throughout.  One-sided: receivers behind the light get 0.
    """
    P, N = rows(points), rows(normals)
    shape = shape.upper()
    if shape == "DISK":
        R, t = _frame(matrix)
        u, v = R[:, 0] * (0.5 * size), R[:, 1] * (0.5 * size)
        lu, lv = np.linalg.norm(u), np.linalg.norm(v)
        if abs(lu - lv) <= 1e-12 * lu and abs(u @ v) <= 1e-12 * lu * lv:
            return disk_form_factor(P, N, t, -R[:, 2], lu)
    poly = area_light_polygon(matrix, shape, size, size_y)
    return polygon_form_factors(P, N, poly[None])[:, 0]
