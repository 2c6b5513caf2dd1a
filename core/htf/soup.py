"""The content of an HTF/HPF file: :class:`PolygonSoup`, and :class:`HTFError`.

A soup is points with RGB radiosities and ragged polygons (CSR offsets and
indices), each polygon in a face, each face with a material index. The
readers (:mod:`.read`) return one, the writer (:mod:`.write`) takes
one; :func:`soup_problem` says what makes a soup unwritable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HTFError", "PolygonSoup", "soup_problem", "repeat_mask", "first_repeat"]


class HTFError(ValueError):
    """Malformed HTF/HPF data (or a soup that cannot be written).

    Parameters
    ----------
    filename : str
        File name shown in the message (``"<string>"`` for :func:`loads`).
    line : int or None
        1-based line number the problem was found on, None when it is not
        tied to a line (for example a soup that cannot be written).
    message : str
        What was wrong / what was expected.

    Notes
    -----
    ``str(error)`` is ``"filename:line: message"`` (``"filename: message"``
    without a line), e.g. ``cube.htf:20: expected 3 vertex indices, got 2``.
    """

    def __init__(self, filename, line, message):
        super().__init__(filename, line, message)
        self.filename = filename
        self.line = line
        self.message = message

    def __str__(self):
        if self.line is None:
            return f"{self.filename}: {self.message}"
        return f"{self.filename}:{self.line}: {self.message}"


@dataclass(eq=False)
class PolygonSoup:
    """Points, ragged polygons (CSR), their faces and the faces' materials.

    Attributes
    ----------
    points : (P, 3) float64
        Vertex coordinates.
    radiosity : (P, 3) float64
        Vertex RGB radiosities.
    poly_offsets : (M + 1,) int64
        Polygon ``m`` uses ``poly_indices[poly_offsets[m]:poly_offsets[m + 1]]``;
        ``poly_offsets[0] == 0``.
    poly_indices : (poly_offsets[-1],) int64
        Vertex indices of all polygons, in order (winding as in the file).
    poly_face : (M,) int64
        Face index (0 .. F-1, faces numbered in file order) of each polygon.
    face_material : (F,) int64
        Material index of each face, as written in the file (the report's
        cube uses 1 .. 6).

    Notes
    -----
    Arrays are converted to the dtypes above on construction (index arrays
    are flattened; points and radiosity must be (P, 3), empty input becomes
    (0, 3)); :meth:`validate` checks the rest.
    """

    points: np.ndarray
    radiosity: np.ndarray
    poly_offsets: np.ndarray
    poly_indices: np.ndarray
    poly_face: np.ndarray
    face_material: np.ndarray

    def __post_init__(self):
        self.points = _as_xyz(self.points, "points")
        self.radiosity = _as_xyz(self.radiosity, "radiosity")
        self.poly_offsets = np.ascontiguousarray(self.poly_offsets, dtype=np.int64).reshape(-1)
        self.poly_indices = np.ascontiguousarray(self.poly_indices, dtype=np.int64).reshape(-1)
        self.poly_face = np.ascontiguousarray(self.poly_face, dtype=np.int64).reshape(-1)
        self.face_material = np.ascontiguousarray(self.face_material, dtype=np.int64).reshape(-1)

    # ------------------------------------------------------------ constructors
    @classmethod
    def from_triangles(cls, points, triangles, radiosity=None, poly_face=None,
                       face_material=None):
        """Build a soup of triangles.

        Parameters
        ----------
        points : (P, 3) float
        triangles : (M, 3) int
        radiosity : (P, 3) float, optional
            Zeros by default.
        poly_face : (M,) int, optional
            Default: one face per triangle.
        face_material : (F,) int, optional
            Default: all zeros.

        Returns
        -------
        PolygonSoup
        """
        tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        offsets = np.arange(len(tri) + 1, dtype=np.int64) * 3
        return cls._from_parts(points, offsets, tri.ravel(), radiosity, poly_face,
                               face_material)

    @classmethod
    def from_polygons(cls, points, polygons, radiosity=None, poly_face=None,
                      face_material=None):
        """Build a soup from a sequence of polygons (each a sequence of indices).

        Parameters
        ----------
        points : (P, 3) float
        polygons : sequence of sequences of int
        radiosity, poly_face, face_material
            As in :meth:`from_triangles`.

        Returns
        -------
        PolygonSoup
        """
        sizes = np.array([len(p) for p in polygons], dtype=np.int64)
        offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
        np.cumsum(sizes, out=offsets[1:])
        flat = (np.concatenate([np.asarray(p, dtype=np.int64).reshape(-1) for p in polygons])
                if len(polygons) else np.zeros(0, dtype=np.int64))
        return cls._from_parts(points, offsets, flat, radiosity, poly_face, face_material)

    @classmethod
    def grouped(cls, points, poly_offsets, poly_indices, poly_group, poly_material,
                radiosity=None):
        """Build a soup whose faces are the polygons' groups, split by material.

        HTF faces are runs of consecutive polygons with one material each, so
        polygons are reordered by (group, material), keeping their order inside
        a run, and a group whose polygons use several materials becomes one
        face per material.

        Parameters
        ----------
        points : (P, 3) float
        poly_offsets : (M+1,) int
        poly_indices : (L,) int
        poly_group : (M,) int
            Face grouping per polygon (e.g. a clustering result).
        poly_material : (M,) int
            Material index per polygon.
        radiosity : (P, 3) float, optional

        Returns
        -------
        PolygonSoup
        """
        offsets = np.asarray(poly_offsets, dtype=np.int64)
        indices = np.asarray(poly_indices, dtype=np.int64)
        keys = np.stack([np.asarray(poly_group, np.int64).reshape(-1),
                         np.asarray(poly_material, np.int64).reshape(-1)], axis=1)
        order = np.lexsort((np.arange(len(keys)), keys[:, 1], keys[:, 0]))
        sizes = np.diff(offsets)[order]
        new_offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
        np.cumsum(sizes, out=new_offsets[1:])
        gather = np.repeat(offsets[:-1][order] - new_offsets[:-1], sizes) + np.arange(
            new_offsets[-1], dtype=np.int64)
        keys = keys[order]
        new_face = np.ones(len(keys), dtype=bool)
        new_face[1:] = np.any(keys[1:] != keys[:-1], axis=1)
        return cls._from_parts(points, new_offsets, indices[gather], radiosity,
                               np.cumsum(new_face) - 1, keys[new_face, 1])

    @classmethod
    def _from_parts(cls, points, offsets, indices, radiosity, poly_face, face_material):
        points = np.asarray(points, dtype=np.float64)
        m = len(offsets) - 1
        if radiosity is None:
            radiosity = np.zeros_like(points)
        if poly_face is None:
            poly_face = np.arange(m, dtype=np.int64)
        poly_face = np.asarray(poly_face, dtype=np.int64).reshape(-1)
        if face_material is None:
            n_faces = int(poly_face.max()) + 1 if poly_face.size else 0
            face_material = np.zeros(n_faces, dtype=np.int64)
        return cls(points=points, radiosity=radiosity, poly_offsets=offsets,
                   poly_indices=indices, poly_face=poly_face, face_material=face_material)

    # ------------------------------------------------------------------ sizes
    @property
    def n_points(self):
        """int: number of points P."""
        return len(self.points)

    @property
    def n_polygons(self):
        """int: number of polygons M."""
        return len(self.poly_offsets) - 1

    @property
    def n_faces(self):
        """int: number of faces F."""
        return len(self.face_material)

    def polygon_sizes(self):
        """Vertex count of each polygon.

        Returns
        -------
        (M,) int64
        """
        return np.diff(self.poly_offsets)

    @property
    def is_triangles(self):
        """bool: every polygon has exactly 3 vertices (true for no polygons)."""
        return bool(np.all(self.polygon_sizes() == 3))

    def triangles(self):
        """The polygons as a triangle array.

        Returns
        -------
        (M, 3) int64

        Raises
        ------
        ValueError
            If some polygon is not a triangle.
        """
        if not self.is_triangles:
            raise ValueError("the soup has polygons that are not triangles")
        return self.poly_indices[:3 * self.n_polygons].reshape(-1, 3)

    def equals(self, other):
        """Bitwise equality of all arrays (``-0.0 != 0.0``).

        Returns
        -------
        bool
        """
        if not isinstance(other, PolygonSoup):
            return False
        pairs = [(self.points, other.points), (self.radiosity, other.radiosity),
                 (self.poly_offsets, other.poly_offsets),
                 (self.poly_indices, other.poly_indices),
                 (self.poly_face, other.poly_face),
                 (self.face_material, other.face_material)]
        for a, b in pairs:
            if a.shape != b.shape or a.dtype != b.dtype:
                return False
            if a.tobytes() != b.tobytes():
                return False
        return True

    def validate(self):
        """Check that the soup can be written as an HPF file.

        Raises
        ------
        ValueError
            Naming the first problem found: shapes, non-finite values, offsets,
            polygons with fewer than 3 or repeated vertices, indices out of
            range, face indices, negative materials, faces without polygons.
        """
        problem = soup_problem(self)
        if problem:
            raise ValueError(problem)


def _as_xyz(a, name):
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.size == 0:
        return a.reshape(0, 3)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (P, 3), got {a.shape}")
    return a


def soup_problem(soup):
    """Return a description of the first problem of `soup`, or ''."""
    p, m = soup.n_points, soup.n_polygons
    if soup.radiosity.shape != soup.points.shape:
        return (f"radiosity has shape {soup.radiosity.shape}, points "
                f"{soup.points.shape}")
    if not np.isfinite(soup.points).all():
        return "points contain NaN or infinity"
    if not np.isfinite(soup.radiosity).all():
        return "radiosity contains NaN or infinity"
    off = soup.poly_offsets
    if off.size == 0 or off[0] != 0:
        return "poly_offsets must start with 0"
    sizes = np.diff(off)
    if m and sizes.min() < 3:
        bad = int(np.flatnonzero(sizes < 3)[0])
        return f"polygon {bad} has {int(sizes[bad])} vertices; at least 3 needed"
    if off[-1] != soup.poly_indices.size:
        return (f"poly_offsets ends at {int(off[-1])} but there are "
                f"{soup.poly_indices.size} indices")
    idx = soup.poly_indices
    if idx.size and (idx.min() < 0 or idx.max() >= p):
        return f"vertex index out of range for {p} points"
    if m and first_repeat(off, idx, p) >= 0:
        return f"polygon {first_repeat(off, idx, p)} repeats a vertex index"
    face = soup.poly_face
    if face.shape != (m,):
        return f"poly_face has shape {face.shape}, expected ({m},)"
    f = soup.n_faces
    if m and (face.min() < 0 or face.max() >= f):
        return f"poly_face out of range for {f} faces"
    if f and soup.face_material.min() < 0:
        return "face_material contains a negative material index"
    if f and np.bincount(face, minlength=f).min() == 0:
        empty = int(np.flatnonzero(np.bincount(face, minlength=f) == 0)[0])
        return f"face {empty} has no polygons (an HTF face needs at least one)"
    return ""


def repeat_mask(offsets, indices, n_points):
    """Per polygon: does it repeat a vertex index?

    Parameters
    ----------
    offsets : (M + 1,) int64, sizes >= 1
    indices : (offsets[-1],) int64 in [0, n_points)
    n_points : int

    Returns
    -------
    (M,) bool
    """
    sizes = np.diff(offsets)
    m = sizes.size
    if m == 0:
        return np.zeros(0, dtype=bool)
    if np.all(sizes == 3):
        t = indices.reshape(-1, 3)
        return (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 0] == t[:, 2])
    scale = max(int(n_points), 1)
    poly = np.repeat(np.arange(m, dtype=np.int64), sizes)
    key = np.sort(poly * scale + indices)
    bad = np.zeros(m, dtype=bool)
    bad[key[1:][key[1:] == key[:-1]] // scale] = True
    return bad


def first_repeat(offsets, indices, n_points):
    """Index of the first polygon that repeats a vertex index, or -1.

    Parameters as :func:`repeat_mask`.
    """
    hits = np.flatnonzero(repeat_mask(offsets, indices, n_points))
    return int(hits[0]) if hits.size else -1
