"""The bake's input: :class:`BakeInput`, everything a bake needs as plain arrays.

Its plain form (:meth:`BakeInput.save`, an ``.npz`` without pickles; see
:mod:`.plain`) is what worker processes and farm workers load.

Nothing here imports Blender.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .. import plain as plain_mod

__all__ = ["BakeInput"]


@dataclass
class BakeInput:
    """Everything a bake needs, as plain arrays.

    Attributes
    ----------
    triangles : (T, 3, 3) float64
        All scene triangles, world units (visibility uses all of them).
    tri_face : (T,) int64
        Face (index into ``views`` / ``atlas``) of each triangle, -1 for
        triangles that get no map (objects not being baked).
    tri_albedo : (T, 3) float64
        Diffuse albedo, linear RGB.
    tri_emission : (T, 3) float64
        Emitted radiance, linear RGB (both sides).
    views : views.Views
        Views of the faces being baked (F faces).
    atlas : atlas.Atlas
        Their atlas placement.
    emitters : list
        Passed to the irradiance function unchanged (``emitters.Emitter``
        records for the default).  Emissive triangles are not turned into
        emitters here: add ``emitters.mesh_emitters(...)`` for them;
        ``tri_emission`` only adds their own glow to their maps.
    tri_texture : (T,) int64, optional
        Albedo texture index per triangle (-1: none).  A textured
        triangle's albedo is ``tri_albedo * texture(uv)``.
    tri_uv : (T, 3, 2) float64, optional
        The object's own UVs per corner, for the textures.
    textures : list of (h, w, 3) float32
        Albedo textures; row ``y`` grows with V (Blender's ``Image.pixels``
        order), bilinear lookup with repeat wrap, texel centres at
        ``(x + 0.5) / w``.
    tri_normals : (T, 3, 3) float64, optional
        Shading normals per corner (smooth shading); default the geometric
        normal.
    supersample : int
        1: a map vertex holds the radiance at its surface point. k > 1: the
        mean of k × k points: the cell centres of a k × k grid over the
        central half of its texel (offsets ±1/8 texel for k = 2), about the
        footprint a Cycles bake averages;
        smooths aliasing of sharp shadows at k² the cost.
    edge_samples : int
        k > 1: where the light jumps within about a texel
        (:func:`abrupt_texels`: an object standing on the face, a hard shadow
        edge) a map vertex holds the mean of the k × k points that
        ``supersample=k`` would use, which is what a Cycles bake stores there
        (measured on the Cornell box: that grid over the central half matches
        Cycles better than one over the whole texel); elsewhere the point
        value, which equals that mean where the light varies smoothly.
        Used where larger than ``supersample``; 1: point values everywhere.
    face_group : (F,) int64, optional
        Group of each face (its object): tasks never mix groups, so the
        tasks of an object are the same whatever else is baked with it.
    tri_back : (T,) int64, optional
        Back face of each triangle (`two_sided`): the face ``F + b`` that holds the
        map of its face's other side (the same view, baked on side 1), -1 for
        triangles of one-sided faces; None: every face is one-sided.  Left out of
        the plain form when None.
    directional : bool
        Also bake the direct light's light vectors (`directional`; lighting
        maps only).  Left out of the plain form when off, so the input of a
        bake without it keeps its content hash.
    """

    triangles: np.ndarray
    tri_face: np.ndarray
    tri_albedo: np.ndarray
    tri_emission: np.ndarray
    views: object
    atlas: object
    emitters: list = field(default_factory=list)
    tri_texture: np.ndarray = None
    tri_uv: np.ndarray = None
    textures: list = field(default_factory=list)
    tri_normals: np.ndarray = None
    supersample: int = 1
    edge_samples: int = 3
    face_group: np.ndarray = None
    directional: bool = False
    tri_back: np.ndarray = None

    def __post_init__(self):
        self.triangles = np.ascontiguousarray(self.triangles, np.float64).reshape(-1, 3, 3)
        T = len(self.triangles)
        self.tri_face = np.asarray(self.tri_face, np.int64).reshape(T)
        self.tri_albedo = np.broadcast_to(
            np.asarray(self.tri_albedo, np.float64), (T, 3)).copy()
        self.tri_emission = np.broadcast_to(
            np.asarray(self.tri_emission, np.float64), (T, 3)).copy()
        if self.tri_texture is not None:
            self.tri_texture = np.asarray(self.tri_texture, np.int64).reshape(T)
            if self.tri_uv is None:
                raise ValueError("tri_texture needs tri_uv")
            self.tri_uv = np.asarray(self.tri_uv, np.float64).reshape(T, 3, 2)
            if len(self.tri_texture) and self.tri_texture.max() >= len(self.textures):
                raise ValueError("tri_texture refers to a missing texture")
        self.textures = [np.asarray(t, np.float32) for t in (self.textures or [])]
        if self.tri_normals is not None:
            self.tri_normals = np.asarray(self.tri_normals, np.float64).reshape(T, 3, 3)
        F = self.views.n_faces
        if T and self.tri_face.max() >= F:
            raise ValueError(f"tri_face refers to face {self.tri_face.max()} >= {F}")
        self.emitters = list(self.emitters or [])
        self.supersample = max(1, int(self.supersample))
        self.edge_samples = max(1, int(self.edge_samples))
        if self.face_group is not None:
            self.face_group = np.asarray(self.face_group, np.int64).reshape(F)
        self.directional = bool(self.directional)
        if self.tri_back is not None:
            self.tri_back = np.asarray(self.tri_back, np.int64).reshape(T)
            if T and self.tri_back.max() >= F:
                raise ValueError(f"tri_back refers to face {self.tri_back.max()} >= {F}")

    @property
    def n_faces(self):
        return self.views.n_faces

    def n_texels(self):
        """Map vertices of the faces that have triangles."""
        res = np.asarray(self.views.resolution)
        has = np.zeros(self.n_faces, bool)
        has[self.tri_face[self.tri_face >= 0]] = True
        if self.tri_back is not None:
            has[self.tri_back[self.tri_back >= 0]] = True
        return int(np.prod(res[has], axis=1).sum())

    # -- plain form ------------------------------------------------------
    def to_plain(self):
        """Builtins and numpy arrays only (no project classes): see
        :func:`.plain.to_plain`."""
        return plain_mod.to_plain({f.name: getattr(self, f.name)
                                   for f in dataclasses.fields(self)
                                   if (f.name != "directional" or self.directional)
                                   and (f.name != "tri_back" or self.tri_back is not None)})

    @classmethod
    def from_plain(cls, plain):
        return cls(**plain_mod.from_plain(plain))

    def content_hash(self):
        """SHA-1 (hex) of the plain form."""
        return plain_mod.hash_plain(self.to_plain())

    def save(self, path):
        """Write as ``.npz``: arrays as entries, the structure as JSON
        (loads with ``allow_pickle=False``)."""
        plain_mod.save_plain(path, self.to_plain())

    @classmethod
    def load(cls, path):
        return cls.from_plain(plain_mod.load_plain(path))
