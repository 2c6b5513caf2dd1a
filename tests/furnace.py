"""Closed furnaces for the energy tests and ``bench/bench_furnace.py``.

A furnace here is a scene whose every baked texel starts at the same first
radiance ``c`` (the light the direct pass would have reflected), albedo rho:
the inter-reflection must bring the irradiance / pi of every visible texel to
``c / (1 - rho)``, whatever the geometry.  The direct pass only lays out the
maps and chooses the lit sides (a lamp placed by the caller).
"""
import numpy as np

from shadow_maps.core import indirect as indirect_mod, radiosity

__all__ = ["furnace_indirect", "with_albedo", "texel_mean", "element_mean"]


def furnace_indirect(bake_input, result, tracer, c, **options):
    """An :class:`indirect.Indirect` set up on ``result`` whose texels and
    elements all start at radiance ``c``, not run yet.

    The set-up's own first radiance (the direct bake's, with texels covered at
    short range showing the lamp light of their visible part) is replaced, and
    the solver made again from it."""
    result.baked.radiance[:] = c
    ind = indirect_mod.Indirect(bake_input, result, tracer, **options)
    ind.texels.radiance0[:] = c
    ind.texels.gap_irradiance = None
    rc = ind.elements
    rc.radiance0 = np.full_like(rc.radiance0, c)
    sv = ind.solver
    ind.solver = radiosity.Solver(
        rc, threshold=sv.threshold, bounces=sv.bounces, ambient=sv.ambient,
        patches=(sv.patch_of, sv.polygons, sv.patch_area), batch=sv.batch,
        columns=ind.factor_columns)
    return ind


def with_albedo(ind, rho):
    """The solved furnace ``ind`` made ready to solve again at albedo ``rho``: the
    same factors (its solver's matrix handed to a new one), texels and elements of
    albedo ``rho``; the texel stage runs again on :meth:`texel_irradiance`."""
    old = ind.solver
    rc = ind.elements
    rc.albedo = np.full_like(rc.albedo, rho)
    ind.texels.albedo = np.full_like(ind.texels.albedo, rho)
    sv = radiosity.Solver(
        rc, threshold=old.threshold, bounces=old.bounces, ambient=old.ambient,
        patches=(old.patch_of, old.polygons, old.patch_area), batch=old.batch,
        columns=ind.factor_columns)
    sv.set_matrix(old.matrix)
    sv.set_landing(old.landing)
    sv.escape, sv.absorb, sv.transfer = old.escape, old.absorb, old.transfer
    ind.solver = sv
    ind.final_irradiance = None
    return ind


def texel_mean(ind):
    """Area-weighted mean of irradiance / pi (luminance) over the visible texels."""
    tx = ind.texels
    E = ind.texel_irradiance() @ radiosity.LUMA / np.pi
    seen = tx.area > 0
    return float((E[seen] * tx.area[seen]).sum() / tx.area[seen].sum())


def element_mean(ind):
    """Area-weighted mean of the elements' irradiance / pi (luminance)."""
    rc = ind.elements
    E = ind.solver.irradiance @ radiosity.LUMA / np.pi
    return float((E * rc.area).sum() / rc.area.sum())
