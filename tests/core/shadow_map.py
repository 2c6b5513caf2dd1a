"""The shadow map of one face (the report's map class, §5): a test helper.

The product writes maps as atlas pages; this class reads one face's map back
from them, for the tests.

A :class:`ShadowMap` stores the face's view frame (reference point, axes,
origin of the map grid, texel size) and a regular grid of radiosity values
at the map vertices ``r_ij = centre + (origin + (i, j) * texel) . (u, v)``,
``values[j, i]`` (row ``j`` along V, as in :func:`.views.map_vertex_positions`).

* :meth:`ShadowMap.get` -- the report's display rule: a 3-D point is
  projected orthographically onto the face's plane and the value is the
  bilinear interpolation of its four neighbouring map vertices.  Points
  outside the grid clamp to its border; plane coordinates within
  ``SNAP`` (1e-9 texel) of a map vertex snap to it, so ``get`` at the map
  vertices returns the stored values bit for bit.
* :meth:`ShadowMap.set` -- writes each value to the map vertex nearest to
  the point's projection (rounded plane coordinates, clamped to the grid);
  when several points of one call hit the same vertex the last one wins.
* :meth:`save` / :meth:`load` -- ``.npz`` with the frame and the values.
* :meth:`from_atlas` -- cut a face's map out of baked atlas pages.

Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

__all__ = ["ShadowMap", "SNAP"]

SNAP = 1e-9
_FORMAT = "shadow_maps.ShadowMap/1"


class ShadowMap:
    """Radiosity values on one face's map-vertex grid.

    Parameters
    ----------
    centre, u_axis, v_axis : (3,) float
        Reference point and orthonormal in-plane axes of the view.
    origin : (2,) float
        Plane coordinates ``(umin, vmin)`` of map vertex (0, 0), relative to
        ``centre``.
    texel_size : float
        Distance between neighbouring map vertices.
    values : (res_v, res_u, C) float
        Values at the map vertices (C = 3 for RGB).  ``resolution`` is
        ``(res_u, res_v)``.
    normal : (3,) float, optional
        View normal (default ``u x v``).
    """

    def __init__(self, centre, u_axis, v_axis, origin, texel_size, values,
                 normal=None):
        self.centre = np.asarray(centre, np.float64).reshape(3)
        self.u_axis = np.asarray(u_axis, np.float64).reshape(3)
        self.v_axis = np.asarray(v_axis, np.float64).reshape(3)
        self.normal = (np.cross(self.u_axis, self.v_axis) if normal is None
                       else np.asarray(normal, np.float64).reshape(3))
        self.origin = np.asarray(origin, np.float64).reshape(2)
        self.texel_size = float(texel_size)
        v = np.array(values, np.float64)
        if v.ndim == 2:
            v = v[..., None]
        if v.ndim != 3 or min(v.shape[:2]) < 1:
            raise ValueError("values must be (res_v, res_u, C)")
        self.values = v

    # -- construction -------------------------------------------------------
    @classmethod
    def from_view(cls, views, f, values=None, channels=3):
        """Map of face ``f`` of a :class:`.views.Views`; zeros by default."""
        f = int(f)
        ru, rv = (int(x) for x in views.resolution[f])
        if values is None:
            values = np.zeros((rv, ru, channels))
        values = np.asarray(values)
        if values.shape[:2] != (rv, ru):
            raise ValueError(f"values must be ({rv}, {ru}, C), got {values.shape}")
        return cls(views.centre[f], views.u_axis[f], views.v_axis[f],
                   views.origin[f], views.texel_size[f], values, views.normal[f])

    @classmethod
    def from_atlas(cls, views, atlas, pages, f, channels=3):
        """Face ``f``'s map cut out of baked pages ((H, W, >=C) images, row
        ``y`` along V): texel ``offset_f + (i, j)`` is map vertex (i, j)."""
        f = int(f)
        ru, rv = (int(x) for x in views.resolution[f])
        ox, oy = (int(x) for x in atlas.offset[f])
        img = np.asarray(pages[int(atlas.page[f])])
        return cls.from_view(views, f, img[oy:oy + rv, ox:ox + ru, :channels])

    # -- geometry ------------------------------------------------------------
    @property
    def resolution(self):
        """``(res_u, res_v)``."""
        return self.values.shape[1], self.values.shape[0]

    def plane_coordinates(self, points):
        """(N, 2) texel coordinates ``(s, t)``: map vertex (i, j) -> (i, j)."""
        q = np.asarray(points, np.float64).reshape(-1, 3) - self.centre
        st = np.stack([q @ self.u_axis, q @ self.v_axis], axis=1) - self.origin
        return st / self.texel_size

    def vertex_positions(self):
        """(res_v, res_u, 3) world positions of the map vertices."""
        ru, rv = self.resolution
        su = self.origin[0] + self.texel_size * np.arange(ru)
        sv = self.origin[1] + self.texel_size * np.arange(rv)
        return (self.centre + su[None, :, None] * self.u_axis
                + sv[:, None, None] * self.v_axis)

    # -- access ----------------------------------------------------------------
    def get(self, points):
        """Bilinear value at points (projected onto the plane). (N, C)."""
        st = self.plane_coordinates(points)
        r = np.rint(st)
        st = np.where(np.abs(st - r) <= SNAP, r, st)
        ru, rv = self.resolution
        s = np.clip(st[:, 0], 0.0, ru - 1.0)
        t = np.clip(st[:, 1], 0.0, rv - 1.0)
        i0 = np.minimum(np.floor(s).astype(np.int64), max(ru - 2, 0))
        j0 = np.minimum(np.floor(t).astype(np.int64), max(rv - 2, 0))
        i1 = np.minimum(i0 + 1, ru - 1)
        j1 = np.minimum(j0 + 1, rv - 1)
        fx = (s - i0)[:, None]
        fy = (t - j0)[:, None]
        V = self.values
        return ((V[j0, i0] * (1 - fx) + V[j0, i1] * fx) * (1 - fy)
                + (V[j1, i0] * (1 - fx) + V[j1, i1] * fx) * fy)

    def nearest_vertex(self, points):
        """(N, 2) int64 ``(i, j)`` of the map vertex nearest each point."""
        st = np.rint(self.plane_coordinates(points))
        ru, rv = self.resolution
        i = np.clip(st[:, 0], 0, ru - 1).astype(np.int64)
        j = np.clip(st[:, 1], 0, rv - 1).astype(np.int64)
        return np.stack([i, j], axis=1)

    def set(self, points, values):
        """Write values (N, C) to the nearest map vertices (last one wins)."""
        ij = self.nearest_vertex(points)
        vals = np.asarray(values, np.float64).reshape(len(ij), -1)
        ru = self.resolution[0]
        lin = ij[:, 1] * ru + ij[:, 0]
        _, first = np.unique(lin[::-1], return_index=True)
        keep = len(lin) - 1 - first                 # last occurrence of each
        self.values[ij[keep, 1], ij[keep, 0]] = vals[keep]

    # -- files -----------------------------------------------------------------
    def save(self, path):
        """Write an ``.npz`` with the frame and the values."""
        np.savez(path, format=np.array(_FORMAT), centre=self.centre,
                 u_axis=self.u_axis, v_axis=self.v_axis, normal=self.normal,
                 origin=self.origin, texel_size=np.array(self.texel_size),
                 values=self.values)

    @classmethod
    def load(cls, path):
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != _FORMAT:
                raise ValueError(f"{path}: not a {_FORMAT} file")
            return cls(z["centre"], z["u_axis"], z["v_axis"], z["origin"],
                       float(z["texel_size"]), z["values"], z["normal"])
