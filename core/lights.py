"""Geometric factors of Blender's light types, in radiometric terms.

No Blender units here (watts, "strength"): `emitters` maps them.  Each
factor is vectorised over receivers (points (N, 3), unit normals (N, 3)) and
multiplies one radiometric quantity of the light:

=================  ===============================  =========================
light              factor returned                  irradiance at a receiver
=================  ===============================  =========================
area (polygon,     ``F`` (dimensionless),           ``E = pi * L * F``
square, rect,      the form factor                  ``L``: radiance, W/(m^2 sr)
disk, ellipse)     (`area_lights`)
sphere             ``F`` (`sphere_form_factor`)     ``E = pi * L * F``
point / spot       ``G`` in 1/m^2                   ``E = I * G``
(any radius)       (`point_light_factor`)           ``I``: radiant intensity,
                                                    W/sr (spot: on the axis)
sun                ``G`` (dimensionless)            ``E = E_sun * G``;
                   (`sun_light_factor`)             ``E_sun``: irradiance on a
                                                    surface facing the sun
=================  ===============================  =========================

Horizon-straddling lights are exact (`cone_projected_solid_angle`); how the
factors relate (``G = F / r^2`` for a sphere): ``docs/bake.md``, "Emitters".
Blender's light frame: a light emits along its local -Z.

Nothing here imports Blender.
"""
import math

import numpy as np

from .vectors import rows, unit

__all__ = [
    "cone_projected_solid_angle", "sphere_form_factor", "point_light_factor",
    "spot_mask", "spot_light_factor", "sun_light_factor",
]

PI = math.pi


def cone_projected_solid_angle(cos_theta, sin_alpha):
    """Projected solid angle of a circular cone, clipped to the hemisphere.

    Exact, including cones that straddle the horizon (Snyder 1996, as used
    in Lagarde & de Rousiers 2014): with t the polar angle of the cone's axis
    from the normal and a its half-angle,

    * t <= pi/2 - a:  pi sin^2 a cos t
    * t >= pi/2 + a:  0
    * otherwise:      (cos t acos y - x sin t sqrt(1 - y^2)) sin^2 a
                      + atan(sin t sqrt(1 - y^2) / x),
      x = cot a, y = -x cot t.

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the axis' angle from the receiver normal.
    sin_alpha : array_like
        Sine of the half-angle, in [0, 1] (1: a full hemisphere-sized cone).

    Returns
    -------
    ndarray
        Projected solid angle in sr, in [0, pi].
    """
    ct = np.clip(np.asarray(cos_theta, dtype=np.float64), -1.0, 1.0)
    sa = np.clip(np.asarray(sin_alpha, dtype=np.float64), 0.0, 1.0)
    shape = np.broadcast(ct, sa).shape
    ct = np.broadcast_to(ct, shape).ravel()
    sa = np.broadcast_to(sa, shape).ravel()
    s2 = sa * sa
    out = PI * s2 * np.maximum(ct, 0.0)
    part = (ct * ct < s2) & (sa > 0)
    if np.any(part):
        c, s2p = ct[part], s2[part]
        st = np.sqrt(np.maximum(1.0 - c * c, 0.0))
        ca = np.sqrt(np.maximum(1.0 - s2p, 0.0))
        x = ca / np.sqrt(s2p)                           # cot a
        y = np.clip(-x * c / np.maximum(st, 1e-300), -1.0, 1.0)
        q = st * np.sqrt(np.maximum(1.0 - y * y, 0.0))
        val = (c * np.arccos(y) - x * q) * s2p + np.arctan2(q, x)
        out[part] = np.clip(val, 0.0, PI)
    return out.reshape(shape)


def sphere_form_factor(points, normals, center, radius):
    """Form factor from receivers to a Lambertian sphere, F (N,).

    ``E = pi * L * F`` for a sphere of uniform radiance L.  Exact for every
    position: the visible part of a sphere is the cone of its silhouette.
    Receivers inside the sphere get 1.

    Parameters
    ----------
    points, normals : array_like, (N, 3)
        Receivers and their unit normals.
    center : array_like, (3,)
    radius : float
        In scene units (> 0).
    """
    P, N = rows(points), rows(normals)
    d = np.asarray(center, dtype=np.float64) - P
    dist = np.linalg.norm(d, axis=1)
    inside = dist <= radius
    safe = np.where(inside, 1.0, dist)
    ct = np.einsum("ij,ij->i", N, d) / safe
    F = cone_projected_solid_angle(ct, np.minimum(radius / safe, 1.0)) / PI
    F[inside] = 1.0
    return F


def point_light_factor(points, normals, position, radius=0.0):
    """Point-light factor G in 1/m^2, ``E = I * G``.

    Parameters
    ----------
    points, normals : array_like, (N, 3)
        Receivers and their unit normals.
    position : array_like, (3,)
        Light centre.
    radius : float
        Sphere radius (Blender's ``shadow_soft_size``).  0: the point
        radiator, ``G = max(cos, 0) / d^2``.  > 0: a uniform sphere of
        intensity I (radiance ``I / (pi r^2)``), ``G = F_sphere / r^2``;
        equal to the point law wherever the sphere is fully above the
        horizon, exact where it straddles it, ``1 / r^2`` inside it.

    Returns
    -------
    ndarray, (N,)
    """
    P, N = rows(points), rows(normals)
    if radius > 0:
        return sphere_form_factor(P, N, position, radius) / (radius * radius)
    d = np.asarray(position, dtype=np.float64) - P
    d2 = np.einsum("ij,ij->i", d, d)
    safe = np.where(d2 > 0, d2, 1.0)
    G = np.maximum(np.einsum("ij,ij->i", N, d), 0.0) / (safe * np.sqrt(safe))
    G[d2 == 0] = 0.0
    return G


def spot_mask(points, position, direction, spot_size, spot_blend=0.0):
    """Blender's spot cone mask, in [0, 1] (N,).

    Cycles (3.x-4.x, uniform object scale)::

        c = cos(angle between the spot axis and the direction to the point)
        c0 = cos(spot_size / 2)
        x = clamp((c - c0) / ((1 - c0) * spot_blend), 0, 1)
        mask = x^2 (3 - 2 x)                  (smoothstep)

    ``spot_blend = 0`` gives a hard edge: 1 inside the cone (c > c0), 0
    outside.  The mask is evaluated at the direction from the light's centre.

    Parameters
    ----------
    points : array_like, (N, 3)
    position : array_like, (3,)
    direction : array_like, (3,)
        Spot axis, the way light travels (Blender: the object's local -Z).
    spot_size : float
        Full cone angle in radians (Blender ``spot_size``, up to pi).
    spot_blend : float
        Blender ``spot_blend`` in [0, 1].
    """
    d = rows(points) - np.asarray(position, dtype=np.float64)
    c = unit(d) @ unit(direction)
    c0 = math.cos(0.5 * spot_size)
    den = (1.0 - c0) * spot_blend
    if den <= 0:
        return (c > c0).astype(np.float64)
    x = np.clip((c - c0) / den, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def spot_light_factor(points, normals, position, direction, spot_size,
                      spot_blend=0.0, radius=0.0):
    """Spot-light factor G in 1/m^2, ``E = I * G`` (I: intensity on the axis).

    ``point_light_factor(..., radius) * spot_mask(...)``.
    """
    return (point_light_factor(points, normals, position, radius)
            * spot_mask(points, position, direction, spot_size, spot_blend))


def sun_light_factor(normals, to_sun, angle=0.0):
    """Sun factor G (dimensionless, (N,)), ``E = E_sun * G``.

    Parameters
    ----------
    normals : array_like, (N, 3)
        Unit receiver normals.
    to_sun : array_like, (3,)
        Direction towards the sun (Blender: the object's local +Z; the light
        travels along -Z).
    angle : float
        Angular diameter in radians (Blender ``angle``).  0: ``max(cos, 0)``.
        > 0: the sun is a uniform disk of that angular size and ``E_sun`` the
        irradiance it gives a surface facing it:
        ``G = cone_projected_solid_angle(cos, sin(angle/2)) / (pi sin^2(angle/2))``,
        which is exactly ``cos`` while the disk is fully above the horizon.
    """
    N = rows(normals)
    ct = N @ unit(to_sun)
    if angle <= 0:
        return np.maximum(ct, 0.0)
    sa = math.sin(0.5 * min(angle, PI))
    return cone_projected_solid_angle(ct, sa) / (PI * sa * sa)
