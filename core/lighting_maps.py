"""Lighting maps: a bake that stores irradiance / pi instead of outgoing radiance.

A *lighting* map holds, per texel, the mean irradiance over the texel's cell
divided by pi (direct + indirect, RGB, no emission): the number that, multiplied
by the surface's albedo, gives its outgoing diffuse radiance.  The display
multiplies it with the material's own albedo at full resolution
(``addon/results.py``), so textures finer than a texel are kept.

How it is baked, with the radiance bake's own passes:

- the direct pass runs on :func:`white_input` (albedo 1, no textures, no
  emission): its maps are exactly the cell-mean ``E / pi`` (the sides, shadow
  rays, edge samples and task split are the radiance bake's: they depend on the
  irradiance only);
- the inter-reflection needs the true reflected radiance: :func:`radiance_result`
  turns the white bake into the radiance bake's result, ``albedo_cell * E / pi +
  emission`` per map vertex, ``albedo_cell`` the mean albedo over the texel's cell
  (`map_points.albedo`), the same albedo the indirect pass reflects with;
- :func:`pages` adds the indirect irradiance / pi (`Indirect.texel_irradiance`)
  to the white pages, and moves hidden texels' light as the radiance bake does
  (``Texels.donors``, `cover.hidden_donors`).

Nothing here imports Blender.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import map_points

from . import packed_keys
from .bake.assembly import fill_pages

__all__ = ["RADIANCE", "LIGHTING", "MODES", "white_input", "radiance_result", "pages",
           "donor_shift"]

RADIANCE = "radiance"
LIGHTING = "lighting"
MODES = (RADIANCE, LIGHTING)


def white_input(bi):
    """A copy of the bake input whose surfaces reflect everything (albedo 1, no
    albedo textures) and emit nothing in their maps (emissive triangles still
    light the scene: they are among ``bi.emitters``)."""
    T = len(bi.triangles)
    return dataclasses.replace(bi, tri_albedo=np.ones((T, 3)), tri_emission=np.zeros((T, 3)),
                               tri_texture=None, tri_uv=None, textures=[])


def radiance_result(bi, result):
    """The radiance bake's :class:`~.bake.assembly.BakeResult` from a bake of
    :func:`white_input` (``result``): every map vertex's radiance is its cell's mean
    albedo times the baked ``E / pi``, plus its emission (pages left as they are:
    the indirect pass reads ``baked`` and ``side`` only)."""
    baked = result.baked
    s = baked.samples()
    light = np.asarray(baked.radiance, np.float64)
    rad = map_points.albedo(bi, s) * light + bi.tri_emission[s.tri]
    return dataclasses.replace(result, baked=dataclasses.replace(
        baked, radiance=rad.astype(np.float32)))


def donor_shift(tx, light):
    """(N,3) what hidden map vertices add to show their donor's light (as
    `indirect.hidden_shift`, for a map of ``light``)."""
    out = np.zeros((len(tx), 3))
    if tx.radiance0_shift is None or tx.donors is None:
        return out
    idx, donor = tx.donors
    out[idx] = light[donor] - light[idx]
    if tx.visible_light is not None:       # covered at short range: the visible part's
        rows, E = tx.visible_light
        out[rows] = E / math.pi - light[rows]
    return out


def pages(bi, white, tx=None, indirect_irradiance=None):
    """Lighting pages: the white bake's pages (``white``: its BakeResult), plus
    ``indirect_irradiance`` (N,3) / pi at the texels ``tx`` (`texels.Texels` of the
    indirect pass or of the direct-only visibility pass), hidden map vertices
    showing their donor's light.  Copies; ``tx`` None: the white pages."""
    if tx is None:
        return white.pages
    light = np.asarray(white.baked.radiance, np.float64)
    add = donor_shift(tx, light)
    if indirect_irradiance is not None:
        add = add + np.asarray(indirect_irradiance, np.float64) / math.pi
    faces = np.unique(packed_keys.key_parts(tx.keys)[0])
    return fill_pages(bi, faces, tx.keys, add, pages=white.pages, add=True)
