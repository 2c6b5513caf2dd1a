"""Directional lighting maps: the direct light's dominant direction per texel.

A lighting map (:mod:`.lighting`) holds ``L = E / pi`` for the surface's own
normal ``n0``.  A normal map or a bump changes the normal the material shades
with; the diffuse light for a normal ``n`` is then ``E(n)``, not ``E(n0)``.  A
directional bake stores, beside the lighting map, an RGBA page per atlas page
that lets the display evaluate ``E(n)`` in the node tree:

    E(n) / pi = L * ((1 - f) + max(0, r . n)),   f = r . n0

with ``r`` (RGB, world space, dimensionless; alpha 1 where baked, as the
lighting map's) and ``f`` the share of the texel's light that has a direction.
The display computes ``f`` from the normal the surface has without its normal
map (the Geometry node's), so no alpha channel is needed (Blender would
un-premultiply the colour of an image with alpha below 1).

How ``r`` is made.  For each emitter ``i`` the direct pass knows the (shadowed)
irradiance ``E_i`` on the receiver's side and the unit direction ``l_i`` from the
receiver to the emitter (the light's position, the direction to the sun, the vector
irradiance of an area light or a polygon: :func:`.light_vectors.polygon_vector`).
:func:`.light_vectors.light_vector` turns it into a vector
``V_i = Y(E_i) (n0 + t_i / max(n0 . l_i, MIN_COS))``
(:data:`.light_vectors.MIN_COS`) with ``t_i = l_i - (n0 . l_i) n0``
the tangential part of ``l_i`` (``Y`` Rec. 709 luminance): where ``n0 . l_i >=
MIN_COS`` this is ``Y(E_i) l_i / (n0 . l_i)``, so ``V_i . n = Y(E_i) (n . l_i) /
(n0 . l_i)``, the exact irradiance of a small source for any normal ``n``; always
``V_i . n0 = Y(E_i)``.  The bake sums ``V = sum_i V_i`` and ``Y_d = V . n0``
(the direct luminance that has a direction) per map vertex and side, averaged
over sub-samples and texel means exactly as the irradiance is, and
:func:`encode` divides by the texel's total luminance ``pi Y(L)`` (direct +
indirect): ``r = V / (pi Y(L))``, ``f = Y_d / (pi Y(L))``.

The display (``addon/directional.py``) also multiplies the directional part by
Cycles' bump shadowing term of diffuse closures (a bumped surface lit at a grazing
angle is darker in Cycles than ``max(0, n . l)`` says).

The world's sun (an HDRI's or the sky's bright pixels, `environment.sun_direction`:
their power-weighted mean direction) is a light with a direction too; its part of the
world's light comes apart from the sky's (``environment_irradiance(split=True)``).

What has no direction (an honest L0): the indirect light (inter-reflection),
the world's sky (its rays are drawn over the hemisphere and not kept) and
emissive meshes (many triangles, one emitter record) are added as they are, in
the ``1 - f`` part, and do not respond to the shading normal.  The colour of
the light does not change with ``n`` (one direction per texel, from luminance).
Texels without directional data (no light, no image) show the plain lighting map
(``r = 0``, so ``f = 0``).

Nothing here imports Blender.
"""
from __future__ import annotations

import math

import numpy as np

from . import lighting_maps, packed_keys
from .bake.assembly import fill_pages
from .color import LUMA

__all__ = ["encode", "texel_vectors", "texel_light", "pages"]


def encode(vectors, light):
    """Directional texel values (n, 4): ``r`` (3) and ``f`` (1) (module doc; the
    pages keep ``r``).

    Parameters
    ----------
    vectors : (n, 4) float
        Summed light vectors of the baked side (``V``, ``Y_d``), W/m^2.
    light : (n, 3) float
        The lighting map's value (irradiance / pi, direct + indirect), W/(m^2 sr).
    """
    D = np.asarray(vectors, np.float64).reshape(-1, 4)
    total = math.pi * (np.asarray(light, np.float64).reshape(-1, 3) @ LUMA)
    ok = total > 1e-30 * max(1.0, float(np.max(total, initial=0.0)))
    out = np.zeros((len(D), 4))
    out[ok] = D[ok] / total[ok, None]
    # f is a fraction; a texel whose direct light has no luminance gets none
    out[:, 3] = np.clip(out[:, 3], 0.0, 1.0)
    out[out[:, 3] <= 0.0] = 0.0
    return out


def texel_vectors(white, tx=None):
    """The baked side's light vectors (N, 4) of every map vertex of the white bake
    ``white`` (:class:`~.bake.assembly.BakeResult`), hidden map vertices (``tx``:
    `texels.Texels` with donors) taking their donor's, as their light does."""
    D = np.asarray(white.baked.direction, np.float64).copy()
    if tx is not None and tx.radiance0_shift is not None and tx.donors is not None:
        idx, donor = tx.donors
        D[idx] = D[donor]
    return D


def texel_light(white, tx=None, indirect_irradiance=None):
    """The lighting map's value (N, 3) at the white bake's map vertices, as
    `lighting_maps.pages` writes it: the white bake's ``E / pi``, hidden map vertices
    showing their donor's (``tx``), plus ``indirect_irradiance`` (N, 3) / pi."""
    light = np.asarray(white.baked.radiance, np.float64)
    if tx is None:
        return light.copy()
    out = light + lighting_maps.donor_shift(tx, light)
    if indirect_irradiance is not None:
        out = out + np.asarray(indirect_irradiance, np.float64) / math.pi
    return out


def pages(bi, white, light, tx=None):
    """Directional pages (list of (H, W, 4) float32, one per atlas page): RGB =
    ``r``, alpha 1 where baked.

    Parameters
    ----------
    bi : BakeInput
    white : BakeResult
        The white (lighting) bake, with ``baked.direction``.
    light : (N, 3) float
        The lighting map's value at the map vertices ``white.baked`` (direct +
        indirect, hidden texels showing their donor's), irradiance / pi.
    tx : texels.Texels, optional
        Its hidden map vertices take their donor's direction.
    """
    keys = white.baked.keys
    code = encode(texel_vectors(white, tx), light)
    faces = np.unique(packed_keys.key_parts(keys)[0])
    return fill_pages(bi, faces, keys, code[:, :3])
