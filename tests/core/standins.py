"""Stand-in irradiance functions for bake tests (cheap, closed-form point lights).

They follow the bake's irradiance interface, ``f(points, normals, emitters,
tracer, quality=...) -> (E_front, E_back)``, and take their emitters as dicts
``{"position": (3,), "intensity": (3,) W/sr}``.  Worker processes import this
module by name (the test's ``sys.path`` travels with ``spawn``); it needs only
numpy and the tracer it is given.
"""
import importlib

import numpy as np


def point_light_irradiance(points, normals, emitters, tracer=None, quality=1.0):
    """Unoccluded point lights, both sides: ``E = I max(+-cos, 0) / d**2``."""
    P = np.asarray(points, np.float64)
    N = np.asarray(normals, np.float64)
    Ef = np.zeros((len(P), 3))
    Eb = np.zeros((len(P), 3))
    for e in emitters:
        d = np.asarray(e["position"], np.float64) - P
        r2 = np.einsum("ij,ij->i", d, d)
        c = np.einsum("ij,ij->i", d, N) / np.sqrt(r2)
        I = np.asarray(e["intensity"], np.float64)
        Ef += I * (np.maximum(c, 0.0) / r2)[:, None]
        Eb += I * (np.maximum(-c, 0.0) / r2)[:, None]
    return Ef, Eb


def shadowed_point_irradiance(points, normals, emitters, tracer, quality=1.0):
    """Point lights (as :func:`point_light_irradiance`) with one shadow ray per
    point and light through ``tracer``."""
    visibility = importlib.import_module(type(tracer).__module__)   # the tracer's own core
    P = np.asarray(points, np.float64)
    N = np.asarray(normals, np.float64)
    Ef = np.zeros((len(P), 3))
    Eb = np.zeros((len(P), 3))
    for e in emitters:
        L = np.broadcast_to(np.asarray(e["position"], np.float64), P.shape)
        d = L - P
        r2 = np.einsum("ij,ij->i", d, d)
        c = np.einsum("ij,ij->i", d, N) / np.sqrt(r2)
        O, E, eps = visibility.shadow_segments(P, N, L, tracer.scale, two_sided=True)
        vis = ~tracer.occluded(O, E, eps)
        I = np.asarray(e["intensity"], np.float64)
        Ef += I * (np.where(vis, np.maximum(c, 0.0), 0.0) / r2)[:, None]
        Eb += I * (np.where(vis, np.maximum(-c, 0.0), 0.0) / r2)[:, None]
    return Ef, Eb
