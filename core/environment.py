"""World light: the world shader as an emitter at infinity.

An `Environment` is the world's radiance seen from the scene, either one
colour for every direction (a plain Background: colour x strength) or an
equirectangular map ``radiance`` (H, W, 3) in world directions, Blender's
layout: row ``i`` at polar angle ``theta = pi (i + 1/2) / H`` from +Z (row 0
the zenith), column ``j`` at azimuth ``phi = pi - 2 pi (j + 1/2) / W`` (the
centre column looks along +X, a quarter to the left +Y) -- what an
Environment Texture shows of an image, and what ``addon/world.py`` renders
any world into.  A pixel's value is the mean radiance over its (phi, theta)
rectangle.

The irradiance on a receiver of unit normal n is

    E = \\int_H L(w) V(w) cos dw = E0 * f,

E0 the exact unoccluded part (uniform: pi L; a map: the sum over pixels,
see below), f the visible fraction, estimated per colour channel from
shadow rays: ``f_c = sum_j w_cj V_j / sum_j w_cj``, ``w_cj = L_c(w_j) cos_j
/ pdf(w_j)``.  A receiver whose first rays all escape gets f = 1 exactly
(E = E0, noise-free), one whose first rays are all blocked gets 0; the
others take all their rays.

A map is split in two parts, each with its own rays (as two emitters):

* the *sun*: pixels brighter than `SUN_CONTRAST` times the map's mean
  radiance (a sky's sun disc, an HDRI's sun; at most `SUN_PIXELS`), picked
  by power (luminance x solid angle), uniform within the pixel; E0 is the
  sum over them of ``L Omega max(0, n . w_pixel)``;
* the *sky*: the rest, cosine-distributed rays (the sun's few pixels would
  make a cosine estimate of the whole map noisy, not the sky's smooth rest);
  E0 is a sum over blocks of pixels of ``max(0, n . M_b)``, ``M_b`` the
  block's first moment ``sum L Omega w`` (exact for blocks wholly above the
  receiver's horizon, within 0.1 % of the cosine integral for a uniform map
  otherwise).

Sampling is deterministic: Sobol points shifted per receiver
(`emitter_samples.receiver_shifts`, salted per part), so a receiver's value
depends on its position, normal and the environment only.

Nothing here imports Blender.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from .formfactor import tangent_frames
from .emitter_samples import concentric_disk, receiver_shifts, sobol_2d
from .visibility import shadow_segments
from . import map_points

__all__ = ["Environment", "KIND", "environment_irradiance", "has_sun", "unoccluded_irradiance", "sun_direction",
           "pixel_directions", "pixel_solid_angles", "direction_pixels", "world_share",
           "SUN_CONTRAST", "SUN_PIXELS", "SKY_FIRST", "SKY_RAYS", "parts_of", "sky_irradiance"]

PI = math.pi
KIND = "ENVIRONMENT"
_LUMA = np.array([0.2126, 0.7152, 0.0722])
#: Pixels brighter than this many times the map's mean radiance are the sun's.
SUN_CONTRAST = 50.0
#: At most this many sun pixels (the brightest).
SUN_PIXELS = 4096
#: Sky rays: the first stage takes at least this many (a window seen from deep in a
#: room covers a few per cent of the hemisphere) ...
SKY_FIRST = 64
#: ... and this many times the lamps' first and most rays: the direct pass's second
#: look around penumbrae (`direct.direct_irradiance`, ``ring``) asks for 4 x the first
#: rays, so a receiver whose 64 first rays all missed a small window takes 256 new
#: ones there (with the first count fixed at 64 it took the same 64 again: the window
#: room's wall beside the window, lit through it at grazing angles, read 22 % low).
SKY_RAYS = 4
#: A receiver whose first sky rays are all blocked takes this many times as many
#: before it is taken as seeing no sky (`_fraction`): the direct pass's edge test
#: (`bake.tasks.abrupt_texels`) reads a receiver that missed a window among others
#: that saw it as a light edge, and its texel mean takes first-stage rays only.
SKY_DARK = 4
#: Sky blocks of the E0 sum (rows, columns) at most.
_SKY_BLOCKS = (32, 64)
#: Rays per tracing block.
_RAYS_PER_BLOCK = 1 << 19
#: The world's own salt (its rays never depend on the other emitters).
_SALT = 0xE7A1 << 8
#: Receivers per E0 block.
_E0_BLOCK = 512


@dataclass
class Environment:
    """The world as an emitter at infinity (see the module doc).

    Attributes
    ----------
    kind : 'ENVIRONMENT'
    color : (3,) float
        Radiance of a uniform world [W/(m^2 sr)] (used when ``radiance`` is None).
    radiance : (H, W, 3) float, optional
        Equirectangular radiance map (module doc for the layout).
    cast_shadow : bool
        Trace shadow rays.
    name : str
    """
    kind: str = KIND
    color: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radiance: np.ndarray = None
    cast_shadow: bool = True
    name: str = "World"

    def __post_init__(self):
        self.kind = KIND
        self.color = np.asarray(self.color, np.float64).reshape(3)
        if self.radiance is not None:
            R = np.asarray(self.radiance, np.float32)
            if R.ndim != 3 or R.shape[2] != 3 or R.shape[0] < 1 or R.shape[1] < 1:
                raise ValueError("radiance must be an (H, W, 3) map")
            self.radiance = np.ascontiguousarray(R)

    def parts(self):
        """The sun and sky split of this world (:class:`_Parts`), made once and made
        again when ``radiance`` or ``color`` change (kept on the object, not a field)."""
        p = getattr(self, "_parts", None)
        if p is None or p[0] is not self.radiance or not np.array_equal(p[1], self.color):
            p = (self.radiance, self.color.copy(), _Parts(self))
            object.__setattr__(self, "_parts", p)
        return p[2]

    def mean_radiance(self):
        """(3,) mean radiance over the sphere (solid-angle weighted)."""
        if self.radiance is None:
            return self.color.copy()
        H, W = self.radiance.shape[:2]
        om = pixel_solid_angles(H, W)
        return np.einsum("hwc,h->c", self.radiance.astype(np.float64), om) / (4 * PI)


# -- the map's geometry ------------------------------------------------------
def _theta_edges(H):
    return np.linspace(0.0, PI, H + 1)


def pixel_solid_angles(H, W):
    """(H,) solid angle of one pixel of each row."""
    t = _theta_edges(H)
    return (2 * PI / W) * (np.cos(t[:-1]) - np.cos(t[1:]))


def _dirs(theta, phi):
    theta, phi = np.broadcast_arrays(theta, phi)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def pixel_directions(H, W):
    """(H, W, 3) unit directions of the pixel centres."""
    theta = PI * (np.arange(H) + 0.5) / H
    phi = PI - 2 * PI * (np.arange(W) + 0.5) / W
    return _dirs(theta[:, None], phi[None, :])


def direction_pixels(dirs, H, W, unit=False):
    """(row, column) int arrays of the pixels directions ``dirs`` (..., 3) fall in
    (``unit``: they are unit vectors already)."""
    d = np.asarray(dirs, np.float64)
    if unit:
        z = np.clip(d[..., 2], -1.0, 1.0)
    else:
        z = np.clip(d[..., 2] / np.maximum(np.linalg.norm(d, axis=-1), 1e-300), -1.0, 1.0)
    row = np.clip((np.arccos(z) * (H / PI)).astype(np.int64), 0, H - 1)
    u = (PI - np.arctan2(d[..., 1], d[..., 0])) / (2 * PI)
    col = np.clip((u * W).astype(np.int64), 0, W - 1)
    return row, col


# -- the parts: sun pixels and sky ------------------------------------------
class _Parts:
    """What sampling needs of an environment, computed once per object."""

    def __init__(self, env):
        self.uniform = env.radiance is None
        if self.uniform:
            self.sun = None
            self.sky_color = env.color
            return
        L = env.radiance.astype(np.float64)
        H, W = L.shape[:2]
        self.H, self.W = H, W
        om = pixel_solid_angles(H, W)
        lum = np.maximum(L @ _LUMA, 0.0)
        mean = float((lum * om[:, None]).sum() / (4 * PI))
        sun = lum > SUN_CONTRAST * mean if mean > 0 else np.zeros_like(lum, bool)
        if sun.sum() > SUN_PIXELS:
            cut = np.partition(lum.ravel(), -SUN_PIXELS)[-SUN_PIXELS]
            sun &= lum >= cut
        rows, cols = np.nonzero(sun)
        sky = L.copy()
        sky[rows, cols] = 0.0
        self.sky = sky.astype(np.float32)
        self.sun = None
        if rows.size:
            power = lum[rows, cols] * om[rows]
            te = _theta_edges(H)
            self.sun = dict(
                radiance=L[rows, cols], omega=om[rows],
                dirs=pixel_directions(H, W)[rows, cols],
                cos0=np.cos(te[rows]), cos1=np.cos(te[rows + 1]),
                u0=cols / W, du=1.0 / W,
                cdf=np.cumsum(power) / power.sum(), prob=power / power.sum())
            self.sun["cdf"][-1] = 1.0
        # first moments of the sky's blocks
        bh = max(1, H // _SKY_BLOCKS[0])
        while H % bh:
            bh -= 1
        bw = max(1, W // _SKY_BLOCKS[1])
        while W % bw:
            bw -= 1
        w = pixel_directions(H, W) * om[:, None, None]                    # (H, W, 3)
        M = np.einsum("hwc,hwk->hwck", sky, w)                            # (H, W, 3c, 3k)
        M = M.reshape(H // bh, bh, W // bw, bw, 3, 3).sum(axis=(1, 3)).reshape(-1, 3, 3)
        self.moments = np.ascontiguousarray(M.transpose(2, 0, 1).reshape(3, -1))  # (3k, B*3c)
        self.sky_color = None


def parts_of(env):
    """``env``'s sun and sky split (:meth:`Environment.parts`)."""
    return env.parts()


def _per_normal(fn, N):
    """``fn(normals)`` evaluated once per distinct normal (a flat face's texels share
    theirs): the same values, computed row by row, whatever the batch."""
    if len(N) < 2:
        return fn(N)
    U, inv = np.unique(N, axis=0, return_inverse=True)
    return fn(U)[inv.reshape(-1)]


def sky_irradiance(parts, N):
    if parts.uniform:
        return np.broadcast_to(PI * parts.sky_color, (len(N), 3)).copy()

    def e0(U):
        out = np.zeros((len(U), 3))
        for a in range(0, len(U), _E0_BLOCK):
            d = np.einsum("nk,km->nm", U[a:a + _E0_BLOCK], parts.moments)  # no BLAS: per row
            out[a:a + _E0_BLOCK] = np.maximum(d, 0.0).reshape(len(d), -1, 3).sum(axis=1)
        return out
    return _per_normal(e0, N)


def _sun_e0(parts, N):
    s = parts.sun
    LO = s["radiance"] * s["omega"][:, None]

    def e0(U):
        out = np.zeros((len(U), 3))
        for a in range(0, len(U), _E0_BLOCK):
            cos = np.maximum(U[a:a + _E0_BLOCK] @ s["dirs"].T, 0.0)        # (n, K)
            out[a:a + _E0_BLOCK] = np.einsum("nk,kc->nc", cos, LO)
        return out
    return _per_normal(e0, N)


def unoccluded_irradiance(env, normals):
    """(n, 3) irradiance of unit normals ``normals`` (n, 3) with nothing in the way."""
    N = np.asarray(normals, np.float64).reshape(-1, 3)
    parts = parts_of(env)
    E = sky_irradiance(parts, N)
    if parts.sun is not None:
        E += _sun_e0(parts, N)
    return E


# -- visible fractions -------------------------------------------------------
def _trace(tracer, P, N, dirs, weights):
    """(n, k) bool: rays from P (n, 3) along dirs (n, k, 3) that escape (only
    those with a positive weight in any channel are traced; the rest False)."""
    n, k = dirs.shape[:2]
    go = np.flatnonzero((weights > 0).any(axis=2).reshape(-1))
    vis = np.zeros(n * k, bool)
    if go.size:
        rec = go // k
        Pr = P[rec]
        far = (2.0 * tracer.scale + np.linalg.norm(P - tracer.center, axis=1))[rec]
        ends = Pr + dirs.reshape(-1, 3)[go] * far[:, None]
        O, E, eps = shadow_segments(Pr, N[rec], ends, tracer.scale)
        vis[go] = ~tracer.occluded(O, E, eps)
    return vis.reshape(n, k)


def _fraction(P, N, tracer, gen, n0, nmax, nzero=0):
    """Per-channel visible fraction (n, 3) from ``gen(idx, lo, hi) -> (dirs (m, k, 3),
    weights (m, k, 3))``: the first ``n0`` rays, then up to ``nmax`` for the
    receivers whose first positive rays disagree (or that had fewer than
    ``n0 / 2`` positive ones).  With ``nzero > n0``, a receiver whose first rays
    were all blocked takes rays up to ``nzero`` before it is taken as hidden
    (and up to ``nmax`` when one of them escapes): a small opening seen from
    afar (a window from deep in a room, 2 % of the cosine-weighted hemisphere)
    is missed by all 64 first rays of 27 % of the receivers."""
    n = len(P)
    sw = np.zeros((n, 3))
    sv = np.zeros((n, 3))
    nvis = np.zeros(n, np.int64)
    npos = np.zeros(n, np.int64)

    def shoot(active, lo, hi):
        if hi <= lo or not active.size:
            return
        step = max(1, _RAYS_PER_BLOCK // (hi - lo))
        for a in range(0, active.size, step):
            idx = active[a:a + step]
            dirs, w = gen(idx, lo, hi)
            vis = _trace(tracer, P[idx], N[idx], dirs, w)
            pos = (w > 0).any(axis=2)
            sw[idx] += w.sum(axis=1)
            sv[idx] += np.where(vis[..., None], w, 0.0).sum(axis=1)
            nvis[idx] += (vis & pos).sum(axis=1)
            npos[idx] += pos.sum(axis=1)

    everyone = np.arange(n)
    shoot(everyone, 0, n0)
    enough = 2 * npos >= n0
    more = everyone[~(((nvis == npos) | (nvis == 0)) & enough)]
    if nzero > n0:
        dark = everyone[(nvis == 0) & enough]
        shoot(dark, n0, nzero)
        shoot(dark[nvis[dark] > 0], nzero, nmax)
    shoot(more, n0, nmax)
    f = np.divide(sv, sw, out=np.zeros_like(sv), where=sw > 0)
    f[(nvis == npos) & (npos > 0)] = 1.0
    f[nvis == 0] = 0.0
    return f


def _sky_gen(parts, P, N, shifts):
    t, b = tangent_frames(N)
    frames = np.stack([t, b, N], axis=1)                                  # (n, 3, 3)
    sky = None if parts.uniform else parts.sky.reshape(-1, 3)

    def gen(idx, lo, hi):
        xy = concentric_disk(sobol_2d(lo, hi, shifts[idx]))              # (m, k, 2)
        z = np.sqrt(np.maximum(1.0 - (xy * xy).sum(axis=-1), 0.0))
        d = np.matmul(np.concatenate([xy, z[..., None]], axis=-1), frames[idx])
        if sky is None:
            w = np.broadcast_to(parts.sky_color, d.shape)
        else:
            r, c = direction_pixels(d, parts.H, parts.W, unit=True)
            w = sky[r * parts.W + c].astype(np.float64)
        rim = z <= 0
        if rim.any():
            w = np.where(rim[..., None], 0.0, w)
        return d, w
    return gen


def _sun_gen(parts, N, shifts):
    s = parts.sun

    def gen(idx, lo, hi):
        uv = sobol_2d(lo, hi, shifts[idx])                                 # (m, k, 2)
        k = np.minimum(np.searchsorted(s["cdf"], uv[..., 0], side="right"), len(s["cdf"]) - 1)
        start = np.where(k > 0, s["cdf"][np.maximum(k - 1, 0)], 0.0)
        a = np.clip((uv[..., 0] - start) / s["prob"][k], 0.0, 1.0)
        phi = PI - 2 * PI * (s["u0"][k] + a * s["du"])
        ct = s["cos0"][k] + uv[..., 1] * (s["cos1"][k] - s["cos0"][k])
        d = _dirs(np.arccos(np.clip(ct, -1.0, 1.0)), phi)
        cos = np.maximum(np.einsum("mj,mkj->mk", N[idx], d), 0.0)
        w = s["radiance"][k] * (cos * s["omega"][k] / s["prob"][k])[..., None]
        return d, w
    return gen


def sun_direction(env):
    """Unit world direction (3,) towards the environment's sun (its pixels' power-
    weighted mean direction), or None where it has none (uniform, no bright pixels)."""
    s = parts_of(env).sun
    if s is None:
        return None
    d = (s["prob"][:, None] * s["dirs"]).sum(axis=0)
    n = float(np.linalg.norm(d))
    return d / n if n > 0 else None


def has_sun(env):
    """Whether the environment has sun pixels (a part of its own, `SUN_CONTRAST`)."""
    return parts_of(env).sun is not None


def environment_irradiance(env, points, normals, tracer=None, counts=(16, 256, 0.0), salt=0,
                           split=False, part=None):
    """RGB irradiance (n, 3) on one side of receivers, and their visible fraction (n,)
    (luminance-weighted; 1 unshadowed), for ``direct.direct_irradiance``; ``split``:
    also the sun's part of the irradiance (n, 3) (zeros without a sun).  ``part``:
    'sky' or 'sun' for that part alone (its own visible fraction), None for both.

    ``counts`` are the lamps' (first-stage rays, rays at most, tolerance):
    the sun part takes them as they are, the sky part `SKY_RAYS` times as many
    (at least `SKY_FIRST` first).  Of ``salt`` only the parity (the
    receiver's side in ``direct.direct_irradiance``) is used: the world's rays do not
    depend on its place among the emitters, so lamps and world baked together are
    exactly the sum of the two baked apart.
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    N = np.asarray(normals, np.float64).reshape(-1, 3)
    parts = parts_of(env)
    if part not in (None, "sky", "sun"):
        raise ValueError(f"part must be None, 'sky' or 'sun', not {part!r}")
    n0, nmax = int(counts[0]), int(counts[1])
    salt = _SALT + (int(salt) - 1) % 2
    sky = sky_irradiance(parts, N) if part != "sun" else np.zeros((len(N), 3))
    sun = _sun_e0(parts, N) if parts.sun is not None and part != "sky" else None
    E0 = sky if sun is None else sky + sun
    if tracer is None or not env.cast_shadow or not len(P):
        if split:
            return E0, np.ones(len(P)), (np.zeros_like(E0) if sun is None else sun)
        return E0, np.ones(len(P))
    E = np.zeros((len(P), 3))
    E_sun = np.zeros((len(P), 3))
    on = np.flatnonzero((sky > 0).any(axis=1))
    if on.size:
        shifts = receiver_shifts(P[on], N[on], salt)
        first = max(SKY_RAYS * n0, SKY_FIRST)
        f = _fraction(P[on], N[on], tracer, _sky_gen(parts, P[on], N[on], shifts),
                      first, max(SKY_RAYS * nmax, first), SKY_DARK * first)
        E[on] += sky[on] * f
    if sun is not None:
        on = np.flatnonzero((sun > 0).any(axis=1))
        if on.size:
            shifts = receiver_shifts(P[on], N[on], (int(salt) << 1) ^ 0x5EED)
            f = _fraction(P[on], N[on], tracer, _sun_gen(parts, N[on], shifts), n0, nmax)
            E_sun[on] = sun[on] * f
            E[on] += E_sun[on]
    y0 = E0 @ _LUMA
    vis = np.divide(E @ _LUMA, y0, out=np.ones(len(P)), where=y0 > 0)
    if split:
        return E, np.clip(vis, 0.0, 1.0), E_sun
    return E, np.clip(vis, 0.0, 1.0)


def world_share(points, normals, emitters, tracer, irradiance, quality=1.0):
    """Fraction of the direct light (luminance of the irradiance summed over the
    receivers, one side each: ``normals`` point to it) that comes from the
    environments among ``emitters``; ``irradiance`` is
    ``direct.direct_irradiance``.  0 without an environment."""
    env = [e for e in emitters if getattr(e, "kind", None) == KIND]
    if not env or not len(points):
        return 0.0
    rest = [e for e in emitters if getattr(e, "kind", None) != KIND]
    w = irradiance(points, normals, env, tracer, quality=quality)[0] @ _LUMA
    r = irradiance(points, normals, rest, tracer, quality=quality)[0] @ _LUMA if rest else 0.0
    total = float(np.sum(w) + np.sum(r))
    return float(np.sum(w)) / total if total > 0 else 0.0


#: Texels the bake's report measures the world's share on (evenly strided).
SHARE_TEXELS = 2048


def bake_world_share(bake_input, result, tracer, irradiance, quality=1.0,
                     limit=SHARE_TEXELS):
    """`world_share` over at most ``limit`` of a finished bake's map vertices (every
    k-th inside one, on its baked side): the report's "world: x % of the direct
    light"; 0 without an environment."""
    if not any(getattr(e, "kind", None) == KIND for e in bake_input.emitters):
        return 0.0
    texels = result.baked
    if texels is None or not len(texels):
        return 0.0
    s = texels.samples()
    inside = np.flatnonzero(s.inside)
    pick = inside[::max(1, -(-len(inside) // int(limit)))]
    if not pick.size:
        return 0.0
    mask = np.zeros(len(s.inside), bool)
    mask[pick] = True
    s = map_points.surface(bake_input, s.take(mask), inset=False)
    side = np.asarray(result.side)[s.face]
    N = np.where((side == 1)[:, None], -s.normals, s.normals)
    return world_share(s.points, N, bake_input.emitters, tracer, irradiance, quality)
