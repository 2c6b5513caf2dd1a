"""Blender's emitters in radiometric terms, and the direct irradiance they give.

Nothing here imports Blender: ``addon/scene_lights.py`` reads the light
objects and calls `from_blender_light`; the bake calls `direct_irradiance`.

Units (measured against Cycles 4.5 DIFFUSE bakes, see the table below and
``tests/blender/test_emitters_vs_cycles.py``).  Blender's light strength is
``S = color * energy * 2**exposure`` (times ``temperature_color`` when
``use_temperature``), per linear RGB channel.  ``diffuse_factor`` is *not*
applied by Cycles (measured: a 0.7 factor changes nothing) and is ignored.

=======================  ===========================  ============================
Blender light            ``Emitter.color`` holds      conversion (``normalize`` on /
                                                      off)
=======================  ===========================  ============================
POINT / SPOT, radius 0   radiant intensity I [W/sr]   I = S / (4 pi)  /  I = S / pi
POINT / SPOT, radius r   I [W/sr]; the emitting       I = S / (4 pi)  /  I = S r^2
                         surface has radiance
                         I / (pi r^2)
SUN                      irradiance E_sun [W/m^2] on  E_sun = S  /
                         a surface facing the sun     E_sun = S pi sin^2(angle/2)
                                                      (S if angle = 0)
AREA                     radiance L [W/(m^2 sr)]      L = S / (pi A)  /  L = S / pi
                                                      A: world area (object scale
                                                      included; disk / ellipse
                                                      pi/4 sx sy)
MESH (emission shader)   radiance per triangle        L = emission color x strength
                         [W/(m^2 sr)], both sides
POLYGON (no Blender      radiance L [W/(m^2 sr)] on   -- (a patch of the indirect
light)                   a convex polygon             pass shooting its light)
=======================  ===========================  ============================

Geometry and semantics (Cycles 4.5):

* POINT with radius r and ``use_soft_falloff`` off: a uniform sphere (exact
  `lights.sphere_form_factor`).  With ``use_soft_falloff`` on (Blender's
  default): a uniform *disk* of radius r centred on the light and facing each
  receiver point, so a receiver facing the light at distance d gets
  ``E = I cos / (d^2 + r^2)`` instead of ``I cos / d^2``.
* SPOT: the point model times Blender's cone mask ``smoothstep((z - c0) /
  ((1 - c0) blend))``, ``c0 = cos(spot_size / 2)``, z the cosine between the
  spot axis (local -Z) and the direction the light travels, evaluated *per
  emitting point* (the ray from the sampled point on the sphere or disk to
  the receiver), in the light's local frame (non-uniform object scale
  squeezes the cone).  Sphere model: no mask for receivers inside the sphere.
  ``use_square`` is ignored (not measured; the Cycles spot kernel code we
  read has no square cone).
* SUN with ``angle``: a uniform disk of that angular diameter, exact also when
  it straddles the horizon (`lights.sun_light_factor`).
* AREA: emits from its front (local -Z) only, Lambertian.  ``spread`` < 180
  degrees is not modelled (recorded in ``Emitter.spread``; treated as 180).
* MESH: emissive triangles emit from both sides (Cycles).
* POLYGON: one-sided uniform polygon; square and rectangular AREA lights are
  evaluated as POLYGON emitters, through `polygon_factors`, the function the
  indirect pass shoots its patches with: polygon light of every bounce takes
  one path.

Measured (Cycles 4.5 CPU bakes, 32x32 texels, adaptive sampling off; the
same constants hold in Blender 5.0.1, unoccluded check): every conversion
above agrees to better than 0.05 % in the mean (area: ratio to P/(pi A)
1.00003-1.00006; point, spot, sun, mesh within Cycles' noise), and the
per-texel error on fully lit texels is at Cycles' noise level (0.02-0.13 %
RMS) except where the first 16 shadow rays all missed a small part of a
blocker (sphere light with a blocker: 0.36 % RMS at quality 1, 0.07 % at
quality 4).  ``tests/blender/test_emitters_vs_cycles.py`` prints the table.

`direct_irradiance` returns the irradiance on both sides of each receiver;
the bake turns it into outgoing radiance ``albedo * E / pi`` for the side it
keeps.

Noise and cost.  Unoccluded factors are analytic (exact) except: soft-falloff
disks whose disk straddles the receiver's horizon, and the spot mask where it
is neither 0 nor 1 across the emitting surface (quasi-Monte Carlo, `MASK_SAMPLES`
points).  Visibility uses the adaptive deterministic shadow rays of
``core/occlusion.py``: a receiver whose first rays all reach the light gets
the exact factor (noise-free), penumbra receivers take all ``nmax`` rays.
Given the receivers' spacing (the bake passes the texel size), receivers
next to a penumbra are traced again with four times the first-stage rays,
so the rim of a soft shadow, where a blocker hides only a sliver of the
emitter, is not missed (`_one_side_refined`).  A mesh emitter
(a group of triangles with one radiance, or a group the caller chose) gets
one visible fraction per receiver, from rays importance-sampled over its
triangles by their unoccluded contribution; the fraction is taken over the
luminance, so a partly shadowed group of differently coloured triangles is
only approximately coloured.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from . import formfactor as _ff
from . import lights as _li
from . import occlusion as _oc
from . import visibility as _vis

__all__ = ["Emitter", "from_blender_light", "mesh_emitters", "direct_irradiance",
           "polygon_factors", "surface_factors", "spot_mask_dirs", "MASK_SAMPLES"]

PI = math.pi
KINDS = ("POINT", "SPOT", "SUN", "AREA", "MESH", "POLYGON")
#: Quasi-Monte Carlo points for partial spot masks and straddling soft disks.
MASK_SAMPLES = 1024
#: Receivers per work block (bounds the (n, samples, 3) arrays).
_BLOCK = 512
#: Receiver x triangle pairs per form-factor block for mesh emitters.
_PAIRS = 1 << 21
_LUMA = np.array([0.2126, 0.7152, 0.0722])


def _vec3(x):
    return np.asarray(x, dtype=np.float64).reshape(3)


@dataclass
class Emitter:
    """One emitter in radiometric units (see the module table).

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
            self.polygon = _ff.distinct_vertices(np.asarray(self.polygon, dtype=np.float64).reshape(-1, 3))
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
        return -_unit(self.matrix[:3, 2])

    def area_polygon(self, n_sides=None):
        """World vertices of an AREA emitter (front = local -Z)."""
        return _li.area_light_polygon(self.matrix, self.shape, self.size, self.size_y,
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


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _frame_towards(position, direction):
    """Rigid 4x4 matrix at ``position`` whose local -Z is ``direction``."""
    z = -_unit(_vec3(direction))
    t, b = _ff.tangent_frames(z[None])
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


# --------------------------------------------------------------------------
# sampling helpers
# --------------------------------------------------------------------------

def _shifts(P, N, salt):
    """Per-receiver uint32 (n, 2) digital shifts, a hash of the receiver bits."""
    return _oc.receiver_shifts(P, N, salt)


def _cone_dirs(axis, cos_max, uv):
    """Directions uniform in solid angle in cones: axis (n,3), cos_max (n,), uv (n,S,2)."""
    t, b = _ff.tangent_frames(axis)
    ct = 1.0 - uv[..., 0] * (1.0 - cos_max[:, None])
    st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
    ph = 2 * PI * uv[..., 1]
    return ((st * np.cos(ph))[..., None] * t[:, None] + (st * np.sin(ph))[..., None] * b[:, None]
            + ct[..., None] * axis[:, None])


def _concentric(uv):
    """Shirley-Chiu square-to-disk map, (..., 2) -> (..., 2) on the unit disk."""
    a = 2 * uv[..., 0] - 1
    b = 2 * uv[..., 1] - 1
    big = np.abs(a) > np.abs(b)
    r = np.where(big, a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(big, (PI / 4) * (b / a), PI / 2 - (PI / 4) * (a / b))
    phi = np.where((a == 0) & (b == 0), 0.0, phi)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def spot_mask_dirs(em, dirs):
    """Blender's spot mask for travel directions ``dirs`` (..., 3) of a SPOT.

    ``smoothstep((z - cos(spot_size/2)) / ((1 - cos(spot_size/2)) blend))``
    with z the -Z component of the direction in the light's local frame
    (``inverse(matrix)``, normalised), as Cycles' ``spot_light_to_local``.
    """
    Minv = np.linalg.inv(em.matrix[:3, :3])
    loc = _unit(np.asarray(dirs, np.float64) @ Minv.T)
    z = -loc[..., 2]
    c0 = math.cos(0.5 * em.spot_size)
    den = (1.0 - c0) * em.spot_blend
    if den <= 0:
        return (z > c0).astype(np.float64)
    x = np.clip((z - c0) / den, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _spot_trivial(em, P, spread):
    """Receivers whose whole emitter is inside (1) / outside (0) the spot cone.

    ``spread`` (n,) is the half-angle the emitting surface subtends around
    the direction light centre -> receiver.  Returns ``(ones, zeros)`` bool
    masks; both empty (all False) under non-uniform object scale, where the
    cone is not circular.
    """
    R = em.matrix[:3, :3]
    s = np.linalg.svd(R, compute_uv=False)
    n = len(P)
    if s.min() <= 0 or (s.max() - s.min()) > 1e-9 * s.max():
        return np.zeros(n, bool), np.zeros(n, bool)
    ax = em.direction
    cth = _unit(P - em.position) @ ax
    th = np.arccos(np.clip(cth, -1.0, 1.0))
    c0 = math.cos(0.5 * em.spot_size)
    inner = math.acos(min(1.0, c0 + (1.0 - c0) * max(em.spot_blend, 0.0)))
    outer = 0.5 * em.spot_size
    eps = 1e-9
    return th + spread <= inner - eps, th - spread >= outer + eps


def _fraction(p, n, Y, w, tracer, counts, en=None, directional=False, two_sided=False):
    """Weighted visible fraction, samples with positive weight traced first.

    ``occlusion.occluded_fraction`` judges a receiver by its first
    ``min_samples`` samples; where those all have zero weight (the part of
    the emitter above the horizon, or inside a spot cone, is small) it would
    give 0.  Moving the positive-weight samples to the front (stable, so
    they keep their low-discrepancy order) avoids that.
    """
    n0, nmax, tol = counts
    if not (w <= 0).any():      # nothing to move
        return _oc.occluded_fraction(p, n, Y, tracer, weights=w, sample_normals=en,
                                     directional=directional, two_sided=two_sided,
                                     min_samples=n0, max_samples=nmax, tol=tol)
    order = np.argsort(w <= 0, axis=1, kind="stable")
    w = np.take_along_axis(w, order, axis=1)
    Y = np.take_along_axis(Y, order[..., None], axis=1)
    if en is not None and np.ndim(en) == 3:
        en = np.take_along_axis(np.asarray(en), order[..., None], axis=1)
    return _oc.occluded_fraction(p, n, Y, tracer, weights=w, sample_normals=en,
                                 directional=directional, two_sided=two_sided,
                                 min_samples=n0, max_samples=nmax, tol=tol)


def _counts(quality):
    """(first-stage rays, penumbra rays, doubling tolerance) for a quality.

    Tolerance 0: a penumbra receiver always gets all ``nmax`` rays (stopping
    when two successive estimates agree stopped too early and left noise of
    a few per cent in wide penumbrae).
    """
    q = max(float(quality), 1e-3)
    n0 = int(2 ** max(2, round(math.log2(16 * q))))
    nmax = int(2 ** max(round(math.log2(256 * q)), math.log2(n0)))
    return n0, nmax, 0.0


# --------------------------------------------------------------------------
# per-kind irradiance (one side: normals N are the side's normals)
# --------------------------------------------------------------------------

def _point_zero_radius(em, P, N, tracer):
    c = em.position
    d = c - P
    d2 = np.einsum("ij,ij->i", d, d)
    safe = np.where(d2 > 0, d2, 1.0)
    G = np.maximum(np.einsum("ij,ij->i", N, d), 0.0) / (safe * np.sqrt(safe))
    G[d2 == 0] = 0.0
    if em.kind == "SPOT":
        G *= spot_mask_dirs(em, -d)
    if tracer is not None and em.cast_shadow:
        on = np.flatnonzero(G > 0)
        if on.size:
            O, E, eps = _vis.shadow_segments(P[on], N[on], np.broadcast_to(c, (on.size, 3)),
                                             tracer.scale)
            G[on[tracer.occluded(O, E, eps)]] = 0.0
    return G


def _sphere(em, P, N, tracer, counts, salt):
    """Sphere model (soft falloff off): G in 1/m^2 (E = I G)."""
    c, r = em.position, em.radius
    G = _li.point_light_factor(P, N, c, r)
    spot = em.kind == "SPOT"
    shadow = tracer is not None and em.cast_shadow
    partial = np.zeros(len(P), bool)
    if spot:
        dist = np.linalg.norm(P - c, axis=1)
        ones, zeros = _spot_trivial(em, P, np.arcsin(np.minimum(r / np.maximum(dist, 1e-300), 1.0)))
        ins = dist <= r
        G[zeros & ~ins] = 0.0
        partial = ~(ones | zeros | ins)
    vis = np.ones(len(P))
    if not (partial.any() or shadow):
        return G, vis
    n0, nmax, tol = counts
    todo = np.flatnonzero((G > 0) & (partial | shadow))
    for a in range(0, todo.size, _BLOCK):
        idx = todo[a:a + _BLOCK]
        spot_b = bool(partial[idx].any())
        S = max(nmax, MASK_SAMPLES if spot_b else 0)
        p, n = P[idx], N[idx]
        d = c - p
        dist = np.linalg.norm(d, axis=1)
        inside = dist <= r
        axis = np.where(inside[:, None], n, d / np.where(inside, 1.0, dist)[:, None])
        sa = np.minimum(r / np.where(inside, 1.0, dist), 1.0)
        cmax = np.where(inside, 0.0, np.sqrt(1 - sa * sa))       # inside: hemisphere
        uv = _oc.sobol_2d(0, S, _shifts(p, n, salt))
        w = _cone_dirs(axis, cmax, uv)                         # (n, S, 3)
        bb = np.einsum("nkj,nj->nk", w, d)
        disc = np.maximum(bb * bb - (dist * dist - r * r)[:, None], 0.0)
        s = np.where(inside[:, None], bb + np.sqrt(disc), bb - np.sqrt(disc))
        Y = p[:, None] + s[..., None] * w
        cos = np.maximum(np.einsum("nj,nkj->nk", n, w), 0.0)
        wt = cos
        if spot_b:
            m = spot_mask_dirs(em, -w)
            m[~partial[idx]] = 1.0
            sw = cos.sum(axis=1)
            g = np.divide((m * cos).sum(axis=1), sw, out=np.zeros_like(sw), where=sw > 0)
            G[idx] *= g
            wt = m * cos
        if shadow:
            ok = np.flatnonzero(G[idx] > 0)
            if ok.size:
                f = _fraction(p[ok], n[ok], Y[ok], wt[ok], tracer, (n0, nmax, tol))
                G[idx[ok]] *= f
                vis[idx[ok]] = f
    return G, vis


def _soft_disk(em, P, N, tracer, counts, salt):
    """Soft-falloff model: a disk of radius r at the light, facing each receiver."""
    c, r = em.position, em.radius
    v = P - c
    d2 = np.einsum("ij,ij->i", v, v)
    d = np.sqrt(d2)
    u = np.divide(v, d[:, None], out=np.zeros_like(v), where=d[:, None] > 0)
    cos = -np.einsum("ij,ij->i", N, u)                 # receiver cosine to the centre
    sin = np.sqrt(np.maximum(1 - cos * cos, 0.0))
    low = d * cos - r * sin                            # lowest disk point above the plane
    high = d * cos + r * sin
    G = np.where(low >= 0, np.maximum(cos, 0.0) / np.where(d2 > 0, d2 + r * r, 1.0), 0.0)
    G[d2 == 0] = 0.0
    part = (high > 0) & (low < 0) & (d2 > 0)
    spot = em.kind == "SPOT"
    shadow = tracer is not None and em.cast_shadow
    partial = np.zeros(len(P), bool)
    if spot:
        ones, zeros = _spot_trivial(em, P, np.arctan2(r, d))
        G[zeros] = 0.0
        part &= ~zeros
        partial = ~(ones | zeros)
    need = np.flatnonzero(part | ((G > 0) & (partial | shadow)))
    vis = np.ones(len(P))
    if not need.size:
        return G, vis
    n0, nmax, tol = counts
    for a in range(0, need.size, _BLOCK):
        idx = need[a:a + _BLOCK]
        spot_b = bool(partial[idx].any())
        S = max(nmax, MASK_SAMPLES if (spot_b or part[idx].any()) else 0)
        p, n, uu = P[idx], N[idx], u[idx]
        t, b = _ff.tangent_frames(uu)
        xy = _concentric(_oc.sobol_2d(0, S, _shifts(p, n, salt)))   # (n, S, 2)
        Y = c + r * (xy[..., :1] * t[:, None] + xy[..., 1:] * b[:, None])
        D = Y - p[:, None]
        t2 = np.einsum("nkj,nkj->nk", D, D)
        t2s = np.where(t2 > 0, t2, 1.0)
        cr = np.maximum(np.einsum("nj,nkj->nk", n, D), 0.0)
        ce = np.maximum(-np.einsum("nj,nkj->nk", uu, D), 0.0)
        k = cr * ce / (t2s * t2s)                       # cos cos' / t^2
        pi_ = part[idx]
        if pi_.any():                                   # straddling: mean kernel (QMC)
            G[idx[pi_]] = k[pi_].mean(axis=1)
        wt = k
        if spot_b:
            m = spot_mask_dirs(em, -D)
            m[~partial[idx]] = 1.0
            sk = k.sum(axis=1)
            g = np.divide((m * k).sum(axis=1), sk, out=np.zeros_like(sk), where=sk > 0)
            G[idx] *= g
            wt = m * k
        if shadow:
            ok = np.flatnonzero(G[idx] > 0)
            if ok.size:
                en = np.broadcast_to(uu[ok][:, None], Y[ok].shape)
                f = _fraction(p[ok], n[ok], Y[ok], wt[ok], tracer, (n0, nmax, tol), en=en)
                G[idx[ok]] *= f
                vis[idx[ok]] = f
    return G, vis


def _sun(em, P, N, tracer, counts, salt):
    to_sun = -em.direction
    G = _li.sun_light_factor(N, to_sun, em.angle)
    vis = np.ones(len(P))
    if tracer is None or not em.cast_shadow:
        return G, vis
    on = np.flatnonzero(G > 0)
    if not on.size:
        return G, vis
    if em.angle <= 0:
        far = 2.0 * tracer.scale + np.linalg.norm(P[on] - tracer.center, axis=1)
        O, E, eps = _vis.shadow_segments(P[on], N[on], P[on] + far[:, None] * to_sun,
                                         tracer.scale)
        G[on[tracer.occluded(O, E, eps)]] = 0.0
        return G, vis
    n0, nmax, tol = counts
    cmax = math.cos(0.5 * min(em.angle, PI))
    for a in range(0, on.size, _BLOCK):
        idx = on[a:a + _BLOCK]
        p, n = P[idx], N[idx]
        uv = _oc.sobol_2d(0, nmax, _shifts(p, n, salt))
        w = _cone_dirs(np.broadcast_to(to_sun, (len(idx), 3)), np.full(len(idx), cmax), uv)
        cos = np.maximum(np.einsum("nj,nkj->nk", n, w), 0.0)
        f = _fraction(p, n, w, cos, tracer, (n0, nmax, tol), directional=True)
        G[idx] *= f
        vis[idx] = f
    return G, vis


def _area(em, P, N, tracer, counts, salt):
    """Form factor F of a DISK or ELLIPSE AREA light (E = pi L F); square and
    rectangular ones are POLYGON emitters (`polygon_factors`)."""
    F = _li.area_light_factor(P, N, em.matrix, em.shape, em.size, em.size_y)
    vis = np.ones(len(P))
    if tracer is None or not em.cast_shadow or not np.any(F > 0):
        return F, vis
    nmax = counts[1]
    R, c = em.matrix[:3, :3], em.matrix[:3, 3]
    sx = float(em.size)
    sy = float(em.size_y if em.shape in ("RECTANGLE", "ELLIPSE") else em.size)
    ex, ey = R[:, 0] * sx, R[:, 1] * sy
    ne = -_unit(R[:, 2])                               # front: local -Z
    on = np.flatnonzero(F > 0)
    for a in range(0, on.size, _BLOCK):
        idx = on[a:a + _BLOCK]
        p, n = P[idx], N[idx]
        uv = _oc.sobol_2d(0, nmax, _shifts(p, n, salt))
        if em.shape in ("DISK", "ELLIPSE"):
            xy = 0.5 * _concentric(uv)
        else:
            xy = uv - 0.5
        Y = c + xy[..., :1] * ex + xy[..., 1:] * ey
        D = Y - p[:, None]
        r2 = np.einsum("nkj,nkj->nk", D, D)
        r2s = np.where(r2 > 0, r2, 1.0)
        w = (np.maximum(np.einsum("nj,nkj->nk", n, D), 0.0)
             * np.maximum(-(D @ ne), 0.0) / (r2s * r2s))
        f = _fraction(p, n, Y, w, tracer, counts, en=np.broadcast_to(ne, Y.shape))
        F[idx] *= f
        vis[idx] = f
    return F, vis


def _mesh(em, P, N, tracer, counts, salt):
    """RGB irradiance (n, 3) from a MESH emitter (two-sided triangles)."""
    T, L = em.triangles, em.radiance
    K = len(T)
    out = np.zeros((len(P), 3))
    vis = np.ones(len(P))
    lum = np.maximum(L @ _LUMA, 0.0)
    lum = np.where(lum > 0, lum, np.abs(L).sum(axis=1) / 3)
    shadow = tracer is not None and em.cast_shadow
    n0, nmax, tol = counts
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    cr = np.cross(e1, e2)
    area = 0.5 * np.linalg.norm(cr, axis=1)
    tn = cr / (2 * area)[:, None]
    block = max(1, min(len(P), _PAIRS // max(K, 1)))
    for a in range(0, len(P), block):
        sl = slice(a, min(len(P), a + block))
        p, n = P[sl], N[sl]
        F = _ff.polygon_form_factors(p, n, T, two_sided=em.two_sided)    # (n, K)
        F = np.maximum(F, 0.0)
        # per-row reduction (not BLAS): each receiver's sum is independent of the batch
        E = PI * np.einsum("nk,kc->nc", F, L)
        if shadow:
            c = F * lum                                                  # contribution
            C = c.sum(axis=1)
            ok = np.flatnonzero(C > 0)
            for b in range(0, ok.size, _BLOCK):
                idx = ok[b:b + _BLOCK]
                f = _mesh_fraction(p[idx], n[idx], c[idx], C[idx], T, e1, e2, tn, area,
                                   lum, tracer, em.two_sided, n0, nmax, tol, salt)
                E[idx] *= f[:, None]
                vis[a + idx] = f
        out[sl] = E
    return out, vis


def _mesh_fraction(p, n, c, C, T, e1, e2, tn, area, lum, tracer, two_sided, n0, nmax,
                   tol, salt):
    """Luminance-weighted visible fraction of a triangle group, (n,).

    Two passes with the same result as one: most receivers are decided by
    their first ``n0`` positive-weight samples (all visible or all hidden), so
    a first pass builds only a ``2 n0`` prefix of the sample sequence; the
    receivers it leaves undecided (penumbra, or fewer than ``n0`` positive
    samples in the prefix) are redone with all ``nmax`` samples.  The sample
    sequence is prefix-consistent and ordered stably, so a receiver decided in
    the first pass gets exactly the value the full pass would give.
    """
    first = min(nmax, 2 * n0)
    if first >= nmax:
        return _mesh_fraction_samples(p, n, c, C, T, e1, e2, tn, area, lum, tracer,
                                      two_sided, n0, nmax, tol, salt)[0]
    f, positive = _mesh_fraction_samples(p, n, c, C, T, e1, e2, tn, area, lum, tracer,
                                         two_sided, n0, first, tol, salt)
    redo = np.flatnonzero(~(((f == 0.0) | (f == 1.0)) & (positive >= n0)))
    if redo.size:
        f[redo] = _mesh_fraction_samples(p[redo], n[redo], c[redo], C[redo], T, e1, e2, tn,
                                         area, lum, tracer, two_sided, n0, nmax, tol,
                                         salt)[0]
    return f


def _mesh_fraction_samples(p, n, c, C, T, e1, e2, tn, area, lum, tracer, two_sided, n0,
                           nmax, tol, salt):
    """Visible fraction from the first ``nmax`` samples, and their positive-weight count.

    Sample j of a receiver picks triangle k with probability ``c_k / C`` (its
    unoccluded contribution) from the first Sobol coordinate, reused as the
    first barycentric coordinate, and a uniform point on it.
    """
    uv = _oc.sobol_2d(0, nmax, _shifts(p, n, salt))                    # (n, S, 2)
    nrec, K = c.shape
    u, t = uv[..., 0], uv[..., 1]
    if K == 1:
        k = np.zeros(u.shape, np.intp)
        s, pk = u, 1.0
    else:
        cdf = np.cumsum(c, axis=1) / C[:, None]                        # (n, K)
        cdf[:, -1] = 1.0
        if K <= 8:
            k = np.count_nonzero(u[..., None] >= cdf[:, None, :-1], axis=2)
        else:   # searchsorted row by row via offsets
            off = np.arange(nrec)[:, None] * 2.0
            k = np.searchsorted((cdf + off).ravel(), (u + off).ravel(), side="right")
            k = np.clip(k.reshape(nrec, -1) - np.arange(nrec)[:, None] * K, 0, K - 1)
        rows = np.arange(nrec)[:, None]
        hi = cdf[rows, k]
        lo = np.where(k > 0, cdf[rows, np.maximum(k - 1, 0)], 0.0)
        pk = hi - lo                                                   # P(triangle)
        s = np.clip((u - lo) / np.where(pk > 0, pk, 1.0), 0.0, 1.0)
        pk = c[rows, k] / C[:, None]
    fold = s + t > 1.0
    s, t = np.where(fold, 1.0 - s, s), np.where(fold, 1.0 - t, t)
    Y = np.take(T[:, 0], k, axis=0)                                     # (n, S, 3)
    Y += s[..., None] * np.take(e1, k, axis=0)
    Y += t[..., None] * np.take(e2, k, axis=0)
    Y -= p[:, None]                                                     # D = Y - p
    r2 = np.einsum("nkj,nkj->nk", Y, Y)
    r2[r2 <= 0] = 1.0
    en = np.take(tn, k, axis=0)
    crs = np.einsum("nj,nkj->nk", n, Y)
    ce = np.einsum("nkj,nkj->nk", en, Y)
    ce = np.abs(ce) if two_sided else np.minimum(ce, 0.0)
    w = np.maximum(crs, 0.0) * np.abs(ce) / (r2 * r2)
    w *= np.take(lum * area, k) if K > 1 else lum[0] * area[0]
    if K > 1:
        w /= np.where(pk > 0, pk, np.inf)
    Y += p[:, None]
    return (_fraction(p, n, Y, w, tracer, (n0, nmax, tol), en=en, two_sided=two_sided),
            np.count_nonzero(w > 0, axis=1))


def surface_factors(points, normals, surfaces, two_sided=False):
    """(n, M) unoccluded factors to M surfaces given as (p, K, 3) pieces each
    (the sum over the pieces); single-piece ones in one batched call."""
    F = np.zeros((len(points), len(surfaces)))
    one = [k for k, c in enumerate(surfaces) if len(c) == 1]
    if one:
        K = max(surfaces[k].shape[1] for k in one)
        Q = np.stack([np.concatenate([surfaces[k][0], np.repeat(surfaces[k][0][-1:],
                                      K - surfaces[k].shape[1], axis=0)]) for k in one])
        F[:, one] = _ff.polygon_form_factors(points, normals, Q, two_sided=two_sided)
    for k, c in enumerate(surfaces):
        if len(c) != 1:
            F[:, k] = _ff.polygon_form_factors(points, normals, c,
                                               two_sided=two_sided).sum(axis=1)
    return F


def polygon_factors(points, normals, polygons, tracer=None, surfaces=None,
                    counts=(16, 256, 0.0), salt=0, two_sided=False, unoccluded=None):
    """Occluded form factors (n, M) from receivers to uniform polygons.

    The one path for polygon light of every bounce: rectangular AREA lights
    and POLYGON emitters in `direct_irradiance`, the patches of the
    indirect pass (``indirect.factor_groups``) and of ``radiosity.Solver``
    all come here.  Irradiance from polygon m of radiance L_m is
    ``pi L_m F[:, m]``.

    Parameters
    ----------
    points, normals : (n, 3) float
        Receivers and unit normals (the side they see).
    polygons : list of (K, 3) float
        Planar convex polygons, front by the right-hand rule; shadow rays
        aim at them.
    tracer : visibility.Tracer, optional
        None: unoccluded factors.
    surfaces : list of (p, K', 3) float, optional
        The surfaces whose unoccluded factor counts (default: the polygons).
        Shadow rays are weighted from both sides of the polygon: the factor
        decides which receivers see it (a patch's polygon, moved in front of
        a bulging face, is only where its rays aim).
    counts : (int, int, float)
        First-stage rays, rays at most, doubling tolerance
        (``occlusion.occluded_factor_matrix``).
    salt : int
        Decorrelates the sample sequences of different emitters.
    two_sided : bool
        The polygons emit from both faces.
    unoccluded : (n, M) float, optional
        The unoccluded factors, when the caller has them already (this
        function's own result with ``tracer=None``).

    Returns
    -------
    (n, M) float
        ``F_unoccluded * visible fraction``.
    """
    P = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    Nn = np.ascontiguousarray(normals, np.float64).reshape(-1, 3)
    polys = [_ff.distinct_vertices(q) for q in polygons]
    if unoccluded is not None:
        F = np.asarray(unoccluded, np.float64).reshape(len(P), len(polys))
    else:
        F = surface_factors(P, Nn, [q[None] for q in polys] if surfaces is None else surfaces,
                            two_sided=two_sided)
    if tracer is None or not len(P) or not polys:
        return F
    n0, nmax, tol = counts
    return _oc.occluded_factor_matrix(P, Nn, polys, tracer, min_samples=n0,
                                      max_samples=nmax, tol=tol, unoccluded=F, salt=salt)


def _polygon(em, P, N, tracer, counts, salt):
    """Form factor F of a POLYGON emitter (E = pi L F), and its visible fraction."""
    surfaces = None if em.surface is None else [em.surface]
    F0 = polygon_factors(P, N, [em.polygon], None, surfaces)[:, 0]
    if tracer is None or not em.cast_shadow or not np.any(F0 > 0):
        return F0, np.ones(len(P))
    F = polygon_factors(P, N, [em.polygon], tracer, surfaces, counts, salt,
                        unoccluded=F0[:, None])[:, 0]
    vis = np.where(F0 > 0, F / np.where(F0 > 0, F0, 1.0), 1.0)
    return F, vis


def _one_side(em, P, N, tracer, counts, salt):
    """RGB irradiance (n, 3) and visible fraction (n,) (1: unshadowed)."""
    if em.kind == "MESH":
        return _mesh(em, P, N, tracer, counts, salt)
    if em.kind in ("POINT", "SPOT"):
        if em.radius <= 0:
            G, vis = _point_zero_radius(em, P, N, tracer), np.ones(len(P))
        elif em.soft_falloff:
            G, vis = _soft_disk(em, P, N, tracer, counts, salt)
        else:
            G, vis = _sphere(em, P, N, tracer, counts, salt)
        return G[:, None] * em.color, vis
    if em.kind == "SUN":
        G, vis = _sun(em, P, N, tracer, counts, salt)
        return G[:, None] * em.color, vis
    if em.kind == "AREA" and em.shape in ("SQUARE", "RECTANGLE"):
        return _one_side(Emitter.from_polygon(em.area_polygon(), em.color,
                                              cast_shadow=em.cast_shadow),
                         P, N, tracer, counts, salt)
    if em.kind == "AREA":
        F, vis = _area(em, P, N, tracer, counts, salt)
        return (PI * F)[:, None] * em.color, vis
    if em.kind == "POLYGON":
        F, vis = _polygon(em, P, N, tracer, counts, salt)
        return (PI * F)[:, None] * em.color, vis
    raise ValueError(em.kind)


#: Receivers closer than this many ``spacing`` to a penumbra receiver get more rays.
HALO = 2.0


_AROUND = np.array([(dx << 42) + (dy << 21) + dz for dx in (-1, 0, 1)
                    for dy in (-1, 0, 1) for dz in (-1, 0, 1)], np.int64)


def _near_any(P, seeds, radius):
    """(n,) bool: points within ``radius`` of a seed point (seeds themselves too).

    Bucketed by cubes of side ``radius``: each seed's 27 neighbouring cubes,
    then the exact distance.
    """
    out = seeds.copy()
    S = np.flatnonzero(seeds)
    if not S.size or radius <= 0:
        return out
    k = np.clip(np.floor(P / radius), -(1 << 20) + 1, (1 << 20) - 2).astype(np.int64) + (1 << 20)
    code = (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]
    order = np.argsort(code, kind="stable")
    sc = code[order]
    want = (code[S][:, None] + _AROUND[None]).ravel()             # (S*27,)
    lo = np.searchsorted(sc, want, side="left")
    hi = np.searchsorted(sc, want, side="right")
    cnt = hi - lo
    if not cnt.sum():
        return out
    seed = np.repeat(np.repeat(S, 27), cnt)
    start = np.repeat(lo - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt)
    cand = order[start + np.arange(cnt.sum())]
    d = P[cand] - P[seed]
    close = np.einsum("ij,ij->i", d, d) <= radius * radius
    out[cand[close]] = True
    return out


def _one_side_refined(em, P, N, tracer, counts, salt, spacing):
    """`_one_side`, with more rays next to penumbrae.

    A receiver is judged by its first ``n0`` rays: when they all agree it
    stops.  Just outside a penumbra a blocker hides a small part of the
    emitter that all of them can miss.  Receivers within ``HALO`` x
    ``spacing`` of a penumbra receiver (a receiver whose first rays did not
    agree) are therefore traced again with four times the first-stage rays.
    A receiver's value depends only on itself and on the first-stage verdict
    of its neighbours, so callers that split receivers into groups pass each
    group with the receivers around it (``bake.run_task`` adds rows).
    """
    E, vis = _one_side(em, P, N, tracer, counts, salt)
    if spacing is None or tracer is None or not len(P):
        return E
    seeds = (vis > 0.0) & (vis < 1.0)
    if not seeds.any():
        return E
    ring = np.flatnonzero(_near_any(P, seeds, HALO * float(spacing)) & ~seeds)
    if ring.size:
        n0, nmax, tol = counts
        E[ring] = _one_side(em, P[ring], N[ring], tracer, (min(4 * n0, nmax), nmax, tol),
                            salt)[0]
    return E


def direct_irradiance(points, normals, emitters, tracer=None, quality=1.0, spacing=None):
    """Direct RGB irradiance on both sides of receiver points.

    Parameters
    ----------
    points, normals : (N, 3) float
        Receivers (texel centres on surfaces) and unit normals.
    emitters : iterable of Emitter
    tracer : visibility.Tracer, optional
        Scene triangles for shadow rays (None: no occlusion).  Receivers
        are moved off their own surface along the side's normal
        (``visibility.shadow_segments``), so they are not shadowed by the
        triangle they lie on.
    quality : float
        Scales the shadow-ray counts (16 first-stage rays, 256 in penumbrae
        at 1.0).
    spacing : float, optional
        Distance between neighbouring receivers (the texel size, m):
        receivers next to a penumbra get more rays (`_one_side_refined`).

    Returns
    -------
    E_front, E_back : (N, 3) float
        Irradiance [W/m^2] on the side the normal points to and on the
        opposite side.  Outgoing diffuse radiance of the side is
        ``albedo * E / pi``.
    """
    P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    N = _unit(np.ascontiguousarray(normals, dtype=np.float64).reshape(-1, 3))
    out = [np.zeros((len(P), 3)), np.zeros((len(P), 3))]
    if not len(P):
        return out[0], out[1]
    for i, em in enumerate(emitters):
        for side, sgn in enumerate((1.0, -1.0)):
            out[side] += _one_side_refined(em, P, sgn * N, tracer, _counts(quality),
                                           2 * i + side + 1, spacing)
    return out[0], out[1]
