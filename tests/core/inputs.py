"""Bake inputs for the core tests: triangles in, a clustered and laid-out `BakeInput` out.

One helper for what the tests otherwise write again and again (cluster the soup,
lay it out, wrap it with albedo, emission and emitters), a serial direct bake of
it, the indirect solve, and a stand-in for point lights.
"""
import numpy as np

from shadow_maps.core import bake, cluster, executors, indirect, layout
from shadow_maps.core import emitters as em

import scenes  # noqa: E402  (sample_blends/, on the path from tests/conftest.py)


def bake_input(tris, texel, albedo=0.5, emission=None, emitters=None, face=None, margin=2,
               angle=5.0, epsilon=1e-9, up=(0, 0, 1), receivers=None):
    """A `BakeInput` of the triangle soup ``tris`` (T, 3, 3), metres.

    Faces from `cluster.cluster_polygons` (``angle`` degrees, ``epsilon``) unless
    ``face`` (T,) is given; ``receivers`` (T,) bool leaves the other triangles
    unbaked (face -1).  ``emission`` (T, 3) or scalar, default black; ``emitters``
    default: the emissive triangles as mesh emitters."""
    tris = np.asarray(tris, np.float64)
    pts, off, idx = scenes.soup_polygons(tris)
    if face is None:
        face = cluster.cluster_polygons(pts, off, idx, angle, epsilon).face
    face = np.asarray(face)
    lay = layout.build_layout(pts, off, idx, face, texel, margin=margin, up=up)
    emission = np.zeros((len(tris), 3)) if emission is None else emission
    if emitters is None:
        glow = np.broadcast_to(np.asarray(emission, np.float64), (len(tris), 3))
        lit = np.any(glow > 0, axis=1)
        emitters = em.mesh_emitters(tris[lit], glow[lit]) if lit.any() else []
    tf = face if receivers is None else np.where(receivers, face, -1)
    return bake.BakeInput(tris, tf, albedo, emission, lay.views, lay.atlas,
                          emitters=list(emitters))


def prepare(tris, texel, albedo, emission=None, irradiance=None, receivers=None):
    """Cluster, lay out and direct-bake ``tris`` here; returns (BakeInput, BakeResult)."""
    bi = bake_input(tris, texel, albedo, emission, receivers=receivers)
    with executors.SerialExecutor() as ex:
        res = bake.bake(bi, ex, irradiance=irradiance)
    return bi, res


def solve(bi, res, tracer=None, **kw):
    """The indirect pass run to its end: (Indirect, (N, 3) texel irradiance)."""
    ind = indirect.Indirect(bi, res, tracer, **kw)
    for _ in ind.steps():
        pass
    return ind, ind.texel_irradiance()


def point_lights(points, normals, emitters, tracer=None, quality=1.0):
    """Stand-in irradiance: unoccluded point lights, E = I max(+-cos, 0) / d^2, for
    the front and the back of each receiver: ((R, 3), (R, 3))."""
    Ef = np.zeros((len(points), 3))
    Eb = np.zeros((len(points), 3))
    for pos, inten in emitters:
        d = np.asarray(pos) - points
        r = np.linalg.norm(d, axis=1)
        c = np.einsum("ij,ij->i", d, normals) / r
        Ef += np.outer(np.maximum(c, 0) / r ** 2, inten)
        Eb += np.outer(np.maximum(-c, 0) / r ** 2, inten)
    return Ef, Eb


def furnace_bake(tris, texel, rho, c, lamp_at):
    """(BakeInput, BakeResult) of a furnace: ``tris`` laid out at ``texel``, albedo
    ``rho``, every baked texel at radiance ``c``; a point light at ``lamp_at`` chooses
    the lit sides (a furnace lit on both sides of every face would leave the side
    rule a tie)."""
    M = np.eye(4)
    M[:3, 3] = lamp_at
    lamp = em.from_blender_light("POINT", M, energy=10.0, radius=0.01)
    bi = bake_input(tris, texel, np.full((len(tris), 3), rho), emitters=[lamp])
    with executors.SerialExecutor() as ex:
        res = bake.bake(bi, ex)
    res.baked.radiance[:] = c
    return bi, res


def room_with_box(texel=0.05):
    """Closed 1 m room (inward), a 0.3 m box resting on its floor, a lamp quad."""
    room = scenes.closed_box(n=2).triangles
    block = scenes.box((0.35, 0.35, 0.0), (0.65, 0.65, 0.3))
    lamp = np.array([[[0.4, 0.4, 0.98], [0.6, 0.6, 0.98], [0.6, 0.4, 0.98]],
                     [[0.4, 0.4, 0.98], [0.4, 0.6, 0.98], [0.6, 0.6, 0.98]]])
    tris = np.concatenate([room, block, lamp])
    emission = np.zeros((len(tris), 3))
    emission[len(room) + len(block):] = 5.0
    receivers = np.arange(len(tris)) < len(room) + len(block)
    return prepare(tris, texel, 0.6, emission=emission, receivers=receivers)


def cornell_scene():
    """The Cornell box in metres as (triangles, faces, albedo, emission, emitters)."""
    sc = scenes.cornell_box()
    tris = sc.triangles / 1000.0
    T = len(tris)
    pts, off, idx = scenes.soup_polygons(tris)
    face = cluster.cluster_polygons(pts, off, idx, 5.0, 1e-6).face
    names = np.array(sc.names)[sc.groups]
    alb = np.full((T, 3), 0.7)
    alb[names == "left_wall"] = [0.63, 0.065, 0.05]
    alb[names == "right_wall"] = [0.14, 0.45, 0.09]
    emi = np.zeros((T, 3))
    emi[names == "light"] = 10.0
    ems = em.mesh_emitters(tris[names == "light"], emi[names == "light"])
    return tris, face, alb, emi, ems


def selection_input(scene, faces, texel=0.02):
    """A bake of the scene's faces ``faces`` (in this order: face k of the bake
    is scene face ``faces[k]``), every triangle occluding, as a Blender
    session with that selection builds it (views and atlas of the selection;
    every scene face stands for an object, whose tasks are its own)."""
    tris, face, alb, emi, ems = scene
    local = np.full(face.max() + 1, -1)
    local[list(faces)] = np.arange(len(faces))
    tri_face = local[face]
    sel = np.flatnonzero(tri_face >= 0)
    pts, off, idx = scenes.soup_polygons(tris[sel])
    lay = layout.build_layout(pts, off, idx, tri_face[sel], texel, margin=2, up=(0, 1, 0),
                              n_faces=len(faces))
    return bake.BakeInput(tris, tri_face, alb, emi, lay.views, lay.atlas, emitters=ems,
                          face_group=np.asarray(list(faces)))


def light_group_room(texel=0.1):
    """Closed 1 m room with a box, an emissive ceiling quad (group 'panel') and a
    point light (group 'lamp'); (BakeInput, result, emitter groups, triangle groups)."""
    room = scenes.closed_box(n=2).triangles
    block = scenes.box((0.35, 0.35, 0.0), (0.65, 0.65, 0.3))
    panel = np.array([[[0.1, 0.1, 0.98], [0.3, 0.3, 0.98], [0.3, 0.1, 0.98]],
                      [[0.1, 0.1, 0.98], [0.1, 0.3, 0.98], [0.3, 0.3, 0.98]]])
    tris = np.concatenate([room, block, panel])
    emission = np.zeros((len(tris), 3))
    emission[len(room) + len(block):] = (40.0, 30.0, 20.0)
    receivers = np.arange(len(tris)) < len(room) + len(block)
    bi, _ = prepare(tris, texel, 0.6, emission=emission, receivers=receivers)
    M = np.eye(4)
    M[:3, 3] = (0.75, 0.7, 0.6)
    lamp = em.from_blender_light("POINT", M, color=(0.4, 0.6, 1.0), energy=100.0, radius=0.05)
    bi.emitters = list(bi.emitters) + [lamp]
    emitter_group = ["panel"] * (len(bi.emitters) - 1) + ["lamp"]
    tri_group = np.where(np.any(emission > 0, axis=1), "panel", "")
    return bi, emitter_group, tri_group
