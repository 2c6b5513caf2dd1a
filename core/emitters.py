"""Blender's emitters in radiometric terms: `Emitter` records.

`from_blender_light` (called by ``addon/scene_lights.py`` with a light's settings) and
`mesh_emitters` (emissive triangles) make the records that ``direct.direct_irradiance``
lights receivers with.  ``Emitter.color`` holds, per linear RGB channel: radiant
intensity I [W/sr] (POINT, SPOT), irradiance E_sun [W/m^2] on a surface facing the sun
(SUN), radiance L [W/(m^2 sr)] (AREA, MESH, POLYGON); Blender's strength is
``S = color * energy * 2**exposure``.  The conversions, the geometry each kind stands
for (Cycles 4.5 semantics) and their measurement against Cycles: ``docs/bake.md``,
"Emitters".

Nothing here imports Blender.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from .area_lights import area_light_polygon
from .polygon_arrays import distinct_vertices
from .vectors import tangent_frames, unit

__all__ = ["Emitter", "from_blender_light", "mesh_emitters", "spot_mask_dirs", "KINDS"]

PI = math.pi
KINDS = ("POINT", "SPOT", "SUN", "AREA", "MESH", "POLYGON")


def _vec3(x):
    return np.asarray(x, dtype=np.float64).reshape(3)


@dataclass
class Emitter:
    """One emitter in radiometric units (module docstring; docs/bake.md, "Emitters").

    Attributes
    ----------
    kind : {'POINT', 'SPOT', 'SUN', 'AREA', 'MESH', 'POLYGON'}
    color : (3,) float
        POINT / SPOT: radiant intensity I [W/sr] (spot: the unmasked
        intensity); SUN: irradiance on a surface facing the sun [W/m^2];
        AREA, POLYGON: radiance [W/(m^2 sr)].  Unused by MESH.
    matrix : (4, 4) float
        Object-to-world matrix (position = column 3, the light travels
        along local -Z).  Unused by MESH.
    radius : float
        POINT / SPOT radius (Blender ``shadow_soft_size``).
    soft_falloff : bool
        POINT / SPOT with radius: disk facing the receiver (True, Blender's
        default) or sphere (False).
    spot_size, spot_blend : float
        Full cone angle (radians) and blend in [0, 1].
    angle : float
        SUN angular diameter (radians).
    shape, size, size_y : str, float, float
        AREA shape ('SQUARE', 'RECTANGLE', 'DISK', 'ELLIPSE') and sizes
        (side lengths or diameters, before object scale).
    spread : float
        AREA spread (radians); only pi is modelled.
    triangles : (K, 3, 3) float
        MESH triangles (world).
    radiance : (K, 3) float
        MESH radiance per triangle.
    two_sided : bool
        MESH emits from both sides (Cycles: True); POLYGON: see ``surface``.
    polygon : (K, 3) float
        POLYGON: a planar convex polygon of uniform radiance, front by the
        right-hand rule -- a patch of the indirect pass shooting the light
        it received (``indirect``).  Shadow rays aim at it.
    surface : (p, K', 3) float, optional
        POLYGON: the surface whose form factor counts, in pieces (a patch on
        its face's own triangles); default the polygon.  Given, receivers on
        both sides of the polygon see it (its shadow rays are weighted from
        both sides, since the polygon is only where they aim).
    cast_shadow : bool
        Trace shadow rays (Blender ``use_shadow``).
    name : str
    """
    kind: str
    color: np.ndarray = field(default_factory=lambda: np.ones(3))
    matrix: np.ndarray = field(default_factory=lambda: np.eye(4))
    radius: float = 0.0
    soft_falloff: bool = True
    spot_size: float = PI / 4
    spot_blend: float = 0.15
    angle: float = 0.0
    shape: str = "SQUARE"
    size: float = 1.0
    size_y: float = 1.0
    spread: float = PI
    triangles: np.ndarray = None
    radiance: np.ndarray = None
    two_sided: bool = True
    polygon: np.ndarray = None
    surface: np.ndarray = None
    cast_shadow: bool = True
    name: str = ""

    def __post_init__(self):
        self.kind = str(self.kind).upper()
        if self.kind not in KINDS:
            raise ValueError(f"unknown emitter kind {self.kind!r}")
        self.color = _vec3(self.color)
        M = np.asarray(self.matrix, dtype=np.float64)
        if M.shape == (3, 4):
            M = np.vstack([M, [0, 0, 0, 1.0]])
        if M.shape != (4, 4):
            raise ValueError("matrix must be 4x4 or 3x4")
        self.matrix = M
        self.shape = str(self.shape).upper()
        if self.kind == "MESH":
            T = np.asarray(self.triangles, dtype=np.float64).reshape(-1, 3, 3)
            R = np.asarray(self.radiance, dtype=np.float64)
            R = np.broadcast_to(R.reshape(-1, 3) if R.size != 3 else R.reshape(1, 3),
                                (len(T), 3)).copy()
            self.triangles, self.radiance = T, R
        if self.kind == "POLYGON":
            self.polygon = distinct_vertices(np.asarray(self.polygon, dtype=np.float64).reshape(-1, 3))
            if self.surface is not None:
                self.surface = np.asarray(self.surface, dtype=np.float64).reshape(
                    -1, *np.shape(self.surface)[-2:])

    # -- geometry ---------------------------------------------------------
    @classmethod
    def point(cls, position, intensity, radius=0.0, soft_falloff=True, **kw):
        """POINT emitter at ``position`` with intensity I (scalar or RGB)."""
        M = np.eye(4)
        M[:3, 3] = _vec3(position)
        return cls("POINT", color=np.broadcast_to(intensity, 3), matrix=M,
                   radius=radius, soft_falloff=soft_falloff, **kw)

    @classmethod
    def spot(cls, position, direction, intensity, spot_size, spot_blend=0.0,
             radius=0.0, soft_falloff=True, **kw):
        """SPOT emitter; ``direction`` is the way the light travels."""
        return cls("SPOT", color=np.broadcast_to(intensity, 3),
                   matrix=_frame_towards(position, direction), radius=radius,
                   soft_falloff=soft_falloff, spot_size=spot_size,
                   spot_blend=spot_blend, **kw)

    @classmethod
    def sun(cls, to_sun, irradiance, angle=0.0, **kw):
        """SUN emitter; ``to_sun`` points towards the sun."""
        return cls("SUN", color=np.broadcast_to(irradiance, 3),
                   matrix=_frame_towards(np.zeros(3), -_vec3(to_sun)), angle=angle, **kw)

    @classmethod
    def area(cls, matrix, radiance, shape="SQUARE", size=1.0, size_y=None, **kw):
        """AREA emitter (front = local -Z) of radiance L."""
        return cls("AREA", color=np.broadcast_to(radiance, 3), matrix=matrix,
                   shape=shape, size=size, size_y=size if size_y is None else size_y, **kw)

    @classmethod
    def from_polygon(cls, polygon, radiance, surface=None, **kw):
        """POLYGON emitter: uniform radiance L on a planar convex polygon."""
        return cls("POLYGON", color=np.broadcast_to(radiance, 3), polygon=polygon,
                   surface=surface, **kw)

    @property
    def position(self):
        return self.matrix[:3, 3].copy()

    @property
    def direction(self):
        """Unit direction the light travels (local -Z)."""
        return -unit(self.matrix[:3, 2])

    def area_polygon(self, n_sides=None):
        """World vertices of an AREA emitter (front = local -Z)."""
        return area_light_polygon(self.matrix, self.shape, self.size, self.size_y,
                                  n_sides)

    def world_area(self):
        """AREA: world area (object scale included); MESH: total area."""
        if self.kind == "MESH":
            t = self.triangles
            return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]),
                                              axis=1).sum())
        if self.kind != "AREA":
            raise ValueError("world_area is defined for AREA and MESH")
        sx = float(self.size)
        sy = float(self.size_y if self.shape in ("RECTANGLE", "ELLIPSE") else self.size)
        a = np.linalg.norm(self.matrix[:3, 0]) * sx * np.linalg.norm(self.matrix[:3, 1]) * sy
        return float(a * (PI / 4 if self.shape in ("DISK", "ELLIPSE") else 1.0))


def _frame_towards(position, direction):
    """Rigid 4x4 matrix at ``position`` whose local -Z is ``direction``."""
    z = -unit(_vec3(direction))
    t, b = tangent_frames(z[None])
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = t[0], b[0], z, _vec3(position)
    return M


# --------------------------------------------------------------------------
# Blender units
# --------------------------------------------------------------------------

def from_blender_light(light_type, matrix, color=(1.0, 1.0, 1.0), energy=10.0,
                       exposure=0.0, normalize=True, temperature_color=None,
                       radius=0.0, soft_falloff=True, spot_size=PI / 4,
                       spot_blend=0.15, angle=0.0, shape="SQUARE", size=1.0,
                       size_y=1.0, spread=PI, cast_shadow=True, name=""):
    """An `Emitter` from a Blender light's properties (Cycles 4.5 semantics).

    Parameters mirror ``bpy.types.Light`` and its subclasses:
    ``radius`` is ``shadow_soft_size``; ``temperature_color`` is given only
    when ``use_temperature`` is on.  Angles in radians.

    Returns
    -------
    Emitter or None
        None when the light emits nothing (zero strength or zero area).
    """
    kind = str(light_type).upper()
    S = _vec3(color) * float(energy) * 2.0 ** float(exposure)
    if temperature_color is not None:
        S = S * _vec3(temperature_color)
    M = np.asarray(matrix, dtype=np.float64)
    if M.shape == (3, 4):
        M = np.vstack([M, [0, 0, 0, 1.0]])
    r = max(float(radius), 0.0)
    common = dict(matrix=M, cast_shadow=bool(cast_shadow), name=name)
    if kind in ("POINT", "SPOT"):
        if normalize:
            I = S / (4 * PI)
        else:
            I = S * (r * r) if r > 0 else S / PI
        extra = {}
        if kind == "SPOT":
            extra = dict(spot_size=float(spot_size), spot_blend=float(spot_blend))
        em = Emitter(kind, color=I, radius=r, soft_falloff=bool(soft_falloff), **extra,
                     **common)
    elif kind == "SUN":
        a = max(float(angle), 0.0)
        E = S if (normalize or a <= 0) else S * PI * math.sin(0.5 * min(a, PI)) ** 2
        em = Emitter("SUN", color=E, angle=a, **common)
    elif kind == "AREA":
        em = Emitter("AREA", shape=shape, size=float(size), size_y=float(size_y),
                     spread=float(spread), **common)
        A = em.world_area()
        if A <= 0:
            return None
        em.color = S / (PI * A) if normalize else S / PI
    else:
        raise ValueError(f"unknown Blender light type {light_type!r}")
    if not np.any(em.color != 0):
        return None
    return em


def mesh_emitters(triangles, radiance, groups=None, name="mesh"):
    """MESH emitters (two-sided) from emissive triangles.

    Parameters
    ----------
    triangles : (T, 3, 3) float
        World-space triangles.
    radiance : (T, 3) float
        Emitted radiance (emission colour x strength) per triangle.
    groups : (T,) int, optional
        Occlusion groups (e.g. the object index): one visible fraction per
        receiver and group.  Default: one group per distinct radiance.

    Returns
    -------
    list of Emitter
        Triangles with zero radiance or zero area are dropped.
    """
    T = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    R = np.asarray(radiance, dtype=np.float64).reshape(-1, 3)
    if len(R) != len(T):
        raise ValueError("radiance must have one RGB row per triangle")
    area2 = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    keep = (area2 > 0) & np.any(R != 0, axis=1)
    T, R = T[keep], R[keep]
    if not len(T):
        return []
    if groups is None:
        _, gid = np.unique(R, axis=0, return_inverse=True)
    else:
        gid = np.asarray(groups).reshape(-1)[keep]
        _, gid = np.unique(gid, return_inverse=True)
    gid = gid.reshape(-1)
    out = []
    for g in range(gid.max() + 1):
        sel = gid == g
        out.append(Emitter("MESH", triangles=T[sel], radiance=R[sel], two_sided=True,
                           name=f"{name}[{g}]"))
    return out


def spot_mask_dirs(em, dirs):
    """Blender's spot mask for travel directions ``dirs`` (..., 3) of a SPOT.

    ``smoothstep((z - cos(spot_size/2)) / ((1 - cos(spot_size/2)) blend))``
    with z the -Z component of the direction in the light's local frame
    (``inverse(matrix)``, normalised), as Cycles' ``spot_light_to_local``.
    """
    Minv = np.linalg.inv(em.matrix[:3, :3])
    loc = unit(np.asarray(dirs, np.float64) @ Minv.T)
    z = -loc[..., 2]
    c0 = math.cos(0.5 * em.spot_size)
    den = (1.0 - c0) * em.spot_blend
    if den <= 0:
        return (z > c0).astype(np.float64)
    x = np.clip((z - c0) / den, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)
