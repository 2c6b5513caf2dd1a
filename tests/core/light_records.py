"""Light records and stratified samplers of Blender's light types, for the tests.

Records (`PointLight`, `SpotLight`, `SunLight`, `AreaLight`) hold one light's
geometry; `light_factor` evaluates the product's factor of any of them
(``core/lights.py``, ``core/area_lights.py``), and `emitter_samples` gives
deterministic stratified points on a light's emitting surface (or, for the
sun, directions) from a Hammersley set.  The bake itself samples emitters
through ``core/emitter_samples.py`` (Sobol points) and never uses these.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from shadow_maps.core import area_lights, lights
from shadow_maps.core.emitter_samples import concentric_disk, cone_directions
from shadow_maps.core.vectors import rows, unit

PI = math.pi


def hammersley(n):
    """Deterministic stratified points in [0, 1)^2, (n, 2).

    Hammersley set: u = (i + 1/2) / n, v = van der Corput(i) + 2^-(b+1),
    2^b >= n, so every point sits in the middle of its dyadic stratum.
    """
    n = int(n)
    i = np.arange(n, dtype=np.uint64)
    bits = max(1, int(math.ceil(math.log2(max(n, 2)))))
    v = np.zeros(n)
    x = i.copy()
    f = 0.5
    for _ in range(bits):
        v += f * (x & np.uint64(1)).astype(np.float64)
        x >>= np.uint64(1)
        f *= 0.5
    v += 0.5 ** (bits + 1)
    return np.c_[(np.arange(n) + 0.5) / n, v]


def polygon_samples(polygon, n):
    """n stratified points on a planar polygon (K, 3), uniform in area.

    Fan triangulation from vertex 0 (convex or star-shaped from vertex 0);
    triangles get point counts by area (largest remainder), and each its own
    Hammersley set through the square-to-triangle map.
    """
    poly = np.asarray(polygon, dtype=np.float64)
    a, b, c = poly[0], poly[1:-1], poly[2:]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if areas.sum() <= 0:
        return np.repeat(poly.mean(0)[None], n, axis=0)
    share = areas / areas.sum() * n
    cnt = np.floor(share).astype(int)
    cnt[np.argsort(cnt - share)[: n - cnt.sum()]] += 1
    out = []
    for j in np.flatnonzero(cnt):                 # loop over the K-2 triangles
        uv = hammersley(cnt[j])
        su = np.sqrt(uv[:, :1])
        out.append(a + su * (1 - uv[:, 1:]) * (b[j] - a) + su * uv[:, 1:] * (c[j] - a))
    return np.concatenate(out)[:n]


def disk_samples(center, u, v, n):
    """n stratified points on the ellipse center + x u + y v, x^2 + y^2 <= 1."""
    d = concentric_disk(hammersley(n))
    u, v = np.asarray(u, float), np.asarray(v, float)
    return np.asarray(center, float) + d[:, :1] * u + d[:, 1:] * v


def area_light_samples(matrix, shape="SQUARE", size=1.0, size_y=None, n=16):
    """n stratified points (n, 3) on a Blender area light (world space)."""
    M = np.asarray(matrix, dtype=np.float64)
    R, t = M[:3, :3], M[:3, 3]
    shape = shape.upper()
    sx = float(size)
    sy = float(size_y if (size_y is not None and shape in ("RECTANGLE", "ELLIPSE")) else size)
    if shape in ("SQUARE", "RECTANGLE"):
        uv = hammersley(n) - 0.5
        return t + (uv[:, :1] * sx) * R[:, 0] + (uv[:, 1:] * sy) * R[:, 1]
    if shape in ("DISK", "ELLIPSE"):
        return disk_samples(t, 0.5 * sx * R[:, 0], 0.5 * sy * R[:, 1], n)
    raise ValueError(f"unknown area light shape {shape!r}")


def sphere_samples(center, radius, n):
    """n points (n, 3) spread evenly over a sphere (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = i * (PI * (3 - math.sqrt(5)))
    r = np.sqrt(np.maximum(1 - z * z, 0))
    return np.asarray(center, float) + radius * np.c_[r * np.cos(phi), r * np.sin(phi), z]


def _cone_dirs(axis, cos_max, n):
    """(N, n, 3) directions uniform in solid angle within cones about axis (N, 3)."""
    ax = unit(axis)
    cos_max = np.asarray(cos_max, float).reshape(-1)
    return cone_directions(ax, cos_max, np.broadcast_to(hammersley(n), (len(ax), n, 2)))


def sphere_visible_samples(points, center, radius, n):
    """Per receiver, n points on the part of a sphere it sees, (N, n, 3).

    Directions uniform in the solid angle of the sphere's silhouette cone
    (so each carries the same share of the sphere's radiance), traced to the
    near surface.  A receiver inside the sphere gets the centre.
    """
    P = rows(points)
    c = np.asarray(center, dtype=np.float64)
    d = c - P
    dist = np.linalg.norm(d, axis=1)
    inside = dist <= radius
    sa = np.minimum(radius / np.where(inside, 1.0, dist), 1.0)
    w = _cone_dirs(np.where(inside[:, None], [[0, 0, 1.0]], d), np.sqrt(1 - sa * sa), n)
    # nearest hit of P + s w on the sphere: s = b - sqrt(b^2 - (dist^2 - r^2))
    bb = np.einsum("nkj,nj->nk", w, d)
    disc = np.maximum(bb * bb - (dist * dist - radius * radius)[:, None], 0.0)
    s = bb - np.sqrt(disc)
    out = P[:, None] + s[..., None] * w
    out[inside] = c
    return out


def sun_directions(to_sun, angle, n):
    """n directions (n, 3) towards the sun disk, uniform in solid angle.

    ``angle`` is the angular diameter (0: n copies of ``to_sun``).
    """
    ax = unit(to_sun).reshape(1, 3)
    return _cone_dirs(ax, math.cos(0.5 * max(angle, 0.0)), n)[0]


def _vec(x):
    return np.asarray(x, dtype=np.float64).reshape(3)


@dataclass(frozen=True)
class PointLight:
    """Point light / sphere light: ``E = I * light_factor``."""
    position: np.ndarray
    radius: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "position", _vec(self.position))


@dataclass(frozen=True)
class SpotLight:
    """Spot light: ``E = I * light_factor`` (I on the axis)."""
    position: np.ndarray
    direction: np.ndarray          # the way light travels (local -Z)
    spot_size: float               # full cone angle, radians
    spot_blend: float = 0.0
    radius: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "position", _vec(self.position))
        object.__setattr__(self, "direction", unit(_vec(self.direction)))


@dataclass(frozen=True)
class SunLight:
    """Sun: ``E = E_sun * light_factor``."""
    to_sun: np.ndarray             # towards the sun (local +Z)
    angle: float = 0.0             # angular diameter, radians

    def __post_init__(self):
        object.__setattr__(self, "to_sun", unit(_vec(self.to_sun)))


@dataclass(frozen=True)
class AreaLight:
    """Area light: ``E = pi * L * light_factor``."""
    matrix: np.ndarray = field(default_factory=lambda: np.eye(4))
    shape: str = "SQUARE"
    size: float = 1.0
    size_y: float = 1.0

    def __post_init__(self):
        M = np.asarray(self.matrix, dtype=np.float64)
        if M.shape == (3, 4):
            M = np.vstack([M, [0, 0, 0, 1.0]])
        object.__setattr__(self, "matrix", M)
        object.__setattr__(self, "shape", self.shape.upper())

    def polygon(self, n_sides=None):
        """World vertices (K, 3), front = local -Z."""
        return area_lights.area_light_polygon(self.matrix, self.shape, self.size, self.size_y,
                                              n_sides)


def light_factor(light, points, normals):
    """The geometric factor of any light record (N,); see the module table."""
    if isinstance(light, SpotLight):
        return lights.spot_light_factor(points, normals, light.position, light.direction,
                                        light.spot_size, light.spot_blend, light.radius)
    if isinstance(light, PointLight):
        return lights.point_light_factor(points, normals, light.position, light.radius)
    if isinstance(light, SunLight):
        return lights.sun_light_factor(normals, light.to_sun, light.angle)
    if isinstance(light, AreaLight):
        return area_lights.area_light_factor(points, normals, light.matrix, light.shape,
                                             light.size, light.size_y)
    raise TypeError(f"not a light record: {type(light).__name__}")


def emitter_samples(light, n, points=None):
    """Deterministic stratified samples of a light's emitting surface.

    Parameters
    ----------
    light : PointLight, SpotLight, SunLight or AreaLight
    n : int
    points : array_like, (N, 3), optional
        Receivers.  Sphere lights then get per-receiver points on the
        visible cap, (N, n, 3); without receivers, points over the whole
        sphere, (n, 3).

    Returns
    -------
    ndarray
        Area lights: (n, 3) points.  Point/spot lights: (n, 3) points on the
        sphere (radius 0: n copies of the position), or (N, n, 3) with
        ``points``.  Sun: (n, 3) unit directions towards the sun.
    """
    if isinstance(light, SunLight):
        return sun_directions(light.to_sun, light.angle, n)
    if isinstance(light, (PointLight, SpotLight)):
        if light.radius <= 0:
            base = np.repeat(light.position[None], n, axis=0)
            if points is None:
                return base
            return np.broadcast_to(base, (len(rows(points)), n, 3)).copy()
        if points is None:
            return sphere_samples(light.position, light.radius, n)
        return sphere_visible_samples(points, light.position, light.radius, n)
    if isinstance(light, AreaLight):
        return area_light_samples(light.matrix, light.shape, light.size, light.size_y, n)
    raise TypeError(f"not a light record: {type(light).__name__}")
