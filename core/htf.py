"""The report's HTF (triangles) and HPF (polygons) scene files.

Grammar (Jacob 1993, appendix 7.1; our reading is in ``docs/formats.md``)::

    <npoints> <npolygons>
    x y z                      npoints lines: vertex coordinates
    r g b                      npoints lines: vertex radiosities
    [<nfaces>]                 optional face-count line
    <polygons in face> <material index>      face header
    i j k [...]                one line per polygon: vertex indices

Faces follow each other until ``npolygons`` polygons have been read. Reading
accepts any ASCII whitespace, blank lines, CRLF line ends and ``#`` comments
(to the end of the line); writing produces the canonical form: single spaces,
LF line ends, the face-count line, floats in Python's shortest round-trip
notation (``repr``), so ``loads(dumps(soup))`` reproduces every float64 bit.

Both directions run on whole numpy arrays. Reading tries a vectorised parser
first; when it meets anything it does not accept, a second reader walks the
file as the line-by-line reference parser does, jumping over the runs of lines
it has checked in bulk and running the reference's own checks only on the
lines that fail them. It raises :class:`HTFError` naming the line (the same
error as the reference), no other exception escapes, whatever the bytes, and
an error at the end of a large file costs about as much as reading it.
"""

from __future__ import annotations

import functools
import os
import re
import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["HTFError", "PolygonSoup", "loads", "load", "dumps", "dump", "source_lines"]

_INT64_MAX = (1 << 63) - 1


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


# --------------------------------------------------------------------- the soup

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
        problem = _soup_problem(self)
        if problem:
            raise ValueError(problem)


def _as_xyz(a, name):
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.size == 0:
        return a.reshape(0, 3)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (P, 3), got {a.shape}")
    return a


def _soup_problem(soup):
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
    if m and _first_repeat(off, idx, p) >= 0:
        return f"polygon {_first_repeat(off, idx, p)} repeats a vertex index"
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


def _first_repeat(offsets, indices, n_points):
    """Index of the first polygon that repeats a vertex index, or -1.

    Parameters
    ----------
    offsets : (M + 1,) int64, sizes >= 1
    indices : (offsets[-1],) int64 in [0, n_points)
    """
    sizes = np.diff(offsets)
    m = sizes.size
    if m == 0:
        return -1
    if np.all(sizes == 3):
        t = indices.reshape(-1, 3)
        bad = (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 0] == t[:, 2])
    else:
        poly = np.repeat(np.arange(m, dtype=np.int64), sizes)
        key = np.sort(poly * max(int(n_points), 1) + indices)
        dup = key[1:] == key[:-1]
        bad = np.zeros(m, dtype=bool)
        bad[key[1:][dup] // max(int(n_points), 1)] = True
    hits = np.flatnonzero(bad)
    return int(hits[0]) if hits.size else -1


# ------------------------------------------------------------- number tables

_WS = b" \t\n\r\x0b\x0c"
_NUMBER_CHARS = b"0123456789+-.eE"
_INT_RE = re.compile(rb"[+-]?[0-9]+")
_FLOAT_RE = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_COMMENT_RE = re.compile(rb"#[^\n]*")
_CHUNK = 1 << 16          # numbers per vectorised block
_SMALL = 512              # fewer numbers than this are formatted by Python
_P10_MIN, _P10_MAX = -300, 300
_SPLIT = 134217729.0      # 2**27 + 1, Dekker's splitter


@functools.lru_cache(maxsize=None)
def _pow10():
    """Double-double powers of ten 10**e, e in [-300, 300].

    Returns
    -------
    hi, lo, hi_head, hi_tail : (601,) float64
        ``hi + lo`` is 10**e to about 2**-106 relative; ``hi_head + hi_tail``
        is Dekker's split of ``hi``.
    """
    from fractions import Fraction
    n = _P10_MAX - _P10_MIN + 1
    hi = np.empty(n)
    lo = np.empty(n)
    for i, e in enumerate(range(_P10_MIN, _P10_MAX + 1)):
        exact = Fraction(10) ** e
        h = float(exact)
        hi[i] = h
        lo[i] = float(exact - Fraction(h))
    t = hi * _SPLIT
    head = t - (t - hi)
    return hi, lo, head, hi - head


@functools.lru_cache(maxsize=None)
def _lut4():
    """ASCII digits of 0 .. 9999, zero padded: (10000, 4) uint8."""
    v = np.arange(10000)
    cols = [v // 1000, v // 100 % 10, v // 10 % 10, v % 10]
    return (np.stack(cols, axis=1) + 48).astype(np.uint8)


@functools.lru_cache(maxsize=None)
def _tz4():
    """Trailing zeros of 0 .. 9999 written with 4 digits: (10000,) uint8."""
    v = np.arange(10000)
    tz = np.zeros(10000, dtype=np.uint8)
    for p in (10, 100, 1000, 10000):
        tz += (v % p == 0)
    return tz


def _mul_dd(a, i):
    """a * 10**e as a normalised double-double (hi, lo); `i` = e - _P10_MIN."""
    hi, lo, head, tail = _pow10()
    b, bl, bh, bt = hi[i], lo[i], head[i], tail[i]
    p = a * b
    t = a * _SPLIT
    ah = t - (t - a)
    al = a - ah
    err = ((ah * bh - p) + ah * bt + al * bh) + al * bt
    err = err + a * bl
    s = p + err
    return s, err - (s - p)


# ------------------------------------------------------------- float writing

# Source columns of the per-number byte table used by the float templates.
_SRC_DIG, _SRC_EXP, _SRC_DOT, _SRC_ZERO, _SRC_MINUS, _SRC_E, _SRC_PLUS, _SRC_SEP, _SRC_NUL = (
    0, 17, 20, 21, 22, 23, 24, 25, 26)
_FLOAT_W = 25             # longest repr (24 chars) + separator


@functools.lru_cache(maxsize=None)
def _float_templates():
    """Gather templates: (n_combos, 25) intp columns into the source table.

    Combo ids: positional ``((k + 4) * 17 + n - 1) * 2 + neg`` for decimal
    exponent k in [-4, 15] and n significant digits; exponential
    ``680 + ((expneg * 2 + explen - 2) * 17 + n - 1) * 2 + neg``.
    """
    rows = []
    for k in range(-4, 16):
        for n in range(1, 18):
            for neg in (0, 1):
                t = [_SRC_MINUS] if neg else []
                if k >= 0:
                    t += list(range(k + 1)) + [_SRC_DOT]
                    t += list(range(k + 1, n)) if n > k + 1 else [_SRC_ZERO]
                else:
                    t += [_SRC_ZERO, _SRC_DOT] + [_SRC_ZERO] * (-k - 1) + list(range(n))
                rows.append(t + [_SRC_SEP])
    for expneg in (0, 1):
        for explen in (2, 3):
            for n in range(1, 18):
                for neg in (0, 1):
                    t = [_SRC_MINUS] if neg else []
                    t += [0] + ([_SRC_DOT] + list(range(1, n)) if n > 1 else [])
                    t += [_SRC_E, _SRC_MINUS if expneg else _SRC_PLUS]
                    t += list(range(_SRC_EXP + 3 - explen, _SRC_EXP + 3))
                    rows.append(t + [_SRC_SEP])
    table = np.full((len(rows), _FLOAT_W), _SRC_NUL, dtype=np.intp)
    for i, t in enumerate(rows):
        table[i, :len(t)] = t
    return table


def _format_floats(x, sep):
    """Text of finite floats, each followed by its separator byte.

    Parameters
    ----------
    x : (n,) float64, finite
    sep : (n,) uint8
        Byte written after each number (space or newline).

    Returns
    -------
    bytes
        The numbers exactly as Python's ``repr`` writes them (shortest string
        that reads back to the same float64).
    """
    if x.size <= _SMALL:     # numpy's per-call overhead would dominate
        return "".join(map("%r%c".__mod__, zip(x.tolist(), sep.tolist()))).encode("ascii")
    out = []
    for c0 in range(0, x.size, _CHUNK):
        xc, sc = x[c0:c0 + _CHUNK], sep[c0:c0 + _CHUNK]
        if not xc.view(np.uint64).any():          # all +0.0 (radiosity before a bake)
            text = np.empty((xc.size, 4), dtype=np.uint8)
            text[:, :3] = np.frombuffer(b"0.0", dtype=np.uint8)
            text[:, 3] = sc
            out.append(text.tobytes())
        else:
            out.append(_format_float_chunk(xc, sc))
    return b"".join(out)


def _format_float_chunk(x, sep):
    """`_format_floats` for at most _CHUNK numbers.

    For |x| in [1e-200, 1e200]: y = |x| * 10**(16 - k), k the decimal
    exponent, is computed in double-double arithmetic (error ~1e-15 on
    y ~ 1e16), giving the 17-digit rounding and the 16- and 15-digit
    candidates; a candidate is used when it lies inside the interval of
    reals that read back as x (half the gaps to the neighbouring doubles),
    the shortest one winning, as in ``repr``. Numbers too close to an
    interval edge or a rounding tie to decide safely, and magnitudes outside
    the range, are written by ``repr`` itself. Bytes are then gathered
    through one template per (layout, exponent, digit count, sign).
    """
    n = x.size
    a = np.abs(x)
    neg = np.signbit(x)
    zero = a == 0.0
    fast = (a >= 1e-200) & (a <= 1e200)
    slow = ~zero & ~fast
    av = np.where(fast, a, 1.0)
    k = np.floor(np.log10(av)).astype(np.int64)

    # y = a * 10**(16 - k) must lie in [1e16, 1e17): fix k where log10 was off
    # (|l| below 1e-6 is rounding noise of an exact power of ten).
    h, l = _mul_dd(av, 16 - k - _P10_MIN)
    rows = np.arange(n)
    for _ in range(4):
        hh, ll = h[rows], l[rows]
        le = np.where(np.abs(ll) < 1e-6, 0.0, ll)
        low = (hh < 1e16) | ((hh == 1e16) & (le < 0))
        high = (hh > 1e17) | ((hh == 1e17) & (le >= 0))
        bad = low | high
        if not bad.any():
            break
        rows = rows[bad]
        k[rows] += high[bad].astype(np.int64) - low[bad]
        h[rows], l[rows] = _mul_dd(av[rows], 16 - k[rows] - _P10_MIN)
    else:  # pragma: no cover - does not happen for finite doubles
        slow[rows] = True
    hi_tab = _pow10()[0]
    fl = np.floor(l)
    yi = h.astype(np.int64) + fl.astype(np.int64)   # y = yi + frac, 0 <= frac < 1
    frac = l - fl
    # Half the gaps to the neighbouring doubles, in units of y; the gap below
    # a power of two is half as wide.
    hw = np.spacing(av) * hi_tab[16 - k - _P10_MIN] * 0.5
    pow2 = (av.view(np.uint64) & np.uint64((1 << 52) - 1)) == 0
    hw_dn = np.where(pow2, hw * 0.5, hw)
    tol = 1e-9

    def candidate(div):
        """Nearest round-tripping multiple of div (15 or 16 digits)."""
        q = yi // div
        dn = (yi - q * div) + frac      # distance down to div * q
        up = div - dn                   # distance up to div * (q + 1)
        ok_dn = dn < hw_dn * (1 - tol)
        ok_up = up < hw * (1 - tol)
        near = (np.abs(dn - hw_dn) <= tol * hw_dn) | (np.abs(up - hw) <= tol * hw)
        near |= ok_dn & ok_up & (np.abs(dn - up) <= tol * div)
        take_up = ok_up & ~(ok_dn & (dn < up))
        return q + take_up, ok_dn | ok_up, near

    d15, ok15, near15 = candidate(100)
    d16, ok16, near16 = candidate(10)
    d17 = yi + (frac >= 0.5)
    tie17 = np.abs(frac - 0.5) < 1e-6
    slow |= fast & (near15 | (~ok15 & near16) | (~ok15 & ~ok16 & tie17))
    d = np.where(ok15, d15 * 100, np.where(ok16, d16 * 10, d17))
    top = d >= 10 ** 17
    d = np.where(top, 10 ** 16, d)
    k = k + top
    keep = fast & ~slow
    d = np.where(keep, d, 0)
    k = np.where(keep, k, 0)

    # 17 digits of d (< 10**17) in 4-digit groups.
    lut = _lut4()
    hi9 = d // 10 ** 9
    lo9 = (d - hi9 * 10 ** 9).astype(np.uint32)
    hi9 = hi9.astype(np.uint32)
    g0 = hi9 // np.uint32(10000)
    g1 = hi9 - g0 * np.uint32(10000)
    g2 = lo9 // np.uint32(100000)
    r5 = lo9 - g2 * np.uint32(100000)
    g3 = r5 // np.uint32(10)
    g4 = r5 - g3 * np.uint32(10)
    src = np.empty((n, 27), dtype=np.uint8)
    src[:, 0:4] = np.take(lut, g0, axis=0)
    src[:, 4:8] = np.take(lut, g1, axis=0)
    src[:, 8:12] = np.take(lut, g2, axis=0)
    src[:, 12:16] = np.take(lut, g3, axis=0)
    src[:, 16] = g4 + 48
    src[:, 17:20] = np.take(lut, np.minimum(np.abs(k), 9999), axis=0)[:, 1:4]
    src[:, 20:25] = np.frombuffer(b".0-e+", dtype=np.uint8)
    src[:, 25] = sep
    src[:, 26] = 0
    # significant digits: 17 minus trailing zeros (zero rows: one digit '0')
    tz4 = _tz4()
    t = np.take(tz4, g0)
    t = np.where(g1 != 0, np.take(tz4, g1), t + 4)
    t = np.where(g2 != 0, np.take(tz4, g2), t + 4)
    t = np.where(g3 != 0, np.take(tz4, g3), t + 4)
    nsig = 17 - np.where(g4 != 0, 0, t + 1).astype(np.int64)
    nsig[d == 0] = 1
    expo = (k < -4) | (k >= 16)
    pos_id = ((np.clip(k, -4, 15) + 4) * 17 + nsig - 1) * 2 + neg
    exp_id = 680 + (((k < 0) * 2 + (np.abs(k) >= 100)) * 17 + nsig - 1) * 2 + neg
    combo = np.where(expo, exp_id, pos_id).astype(np.int16)

    # Gather each number's bytes through its template, one template at a time.
    table = _float_templates()
    order = np.argsort(combo, kind="stable")
    sorted_combo = combo[order]
    src = np.take(src, order, axis=0)
    text = np.empty((n, _FLOAT_W), dtype=np.uint8)
    cuts = np.flatnonzero(sorted_combo[1:] != sorted_combo[:-1]) + 1
    bounds = [0] + cuts.tolist() + [n]
    for b0, b1 in zip(bounds[:-1], bounds[1:]):
        text[b0:b1] = np.take(src[b0:b1], table[sorted_combo[b0]], axis=1)
    inverse = np.empty(n, dtype=np.intp)
    inverse[order] = np.arange(n)
    text = np.take(text, inverse, axis=0)
    for i in np.flatnonzero(slow).tolist():
        s = repr(float(x[i])).encode("ascii") + bytes([int(sep[i])])
        text[i] = 0
        text[i, :len(s)] = np.frombuffer(s, dtype=np.uint8)
    return text[text != 0].tobytes()


def _format_ints(v, sep):
    """Text of non-negative integers, each followed by its separator byte.

    Parameters
    ----------
    v : (n,) int64, >= 0
    sep : (n,) uint8

    Returns
    -------
    bytes
    """
    if v.size <= _SMALL:
        return "".join(map("%d%c".__mod__, zip(v.tolist(), sep.tolist()))).encode("ascii")
    width = len(str(int(v.max())))
    small = width <= 9
    ten = np.uint32(10) if small else np.int64(10)
    zero = np.uint8(48)
    out = []
    for c0 in range(0, v.size, _CHUNK):
        vv = v[c0:c0 + _CHUNK]
        if small:
            vv = vv.astype(np.uint32)
        cols = np.empty((width + 1, vv.size), dtype=np.uint8)    # one row per digit
        rest = vv
        for c in range(width - 1, -1, -1):
            q = rest // ten
            np.add(rest - q * ten, zero, out=cols[c], casting="unsafe")
            rest = q
        for c in range(width - 1):                  # leading zeros -> dropped
            cols[c] *= vv >= 10 ** (width - 1 - c)
        cols[width] = sep[c0:c0 + _CHUNK]
        text = np.ascontiguousarray(cols.T)
        out.append(text[text != 0].tobytes())
    return b"".join(out)


def _fromstring(region, dtype, count):
    """Numbers of a whitespace-separated ASCII region, or None.

    Parameters
    ----------
    region : bytes
        Only digits, whitespace and (for floats) ``+-.eE``; `count` >= 1
        whitespace-separated tokens.
    dtype : numpy dtype
    count : int
        Number of tokens in `region`.

    Returns
    -------
    (count,) array of `dtype`, or None

    Notes
    -----
    ``np.fromstring`` reads the longest number at each place and matches
    zero or more blanks between numbers, so "1-2" would give two numbers;
    it warns and stops where nothing more can be read. Requiring exactly
    `count` numbers and no early stop means that every token was one whole
    number (each token gives at least one number unless parsing stops).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            values = np.fromstring(region, dtype=dtype, sep=" ")
        except (DeprecationWarning, ValueError):
            return None
    return values if values.size == count else None


def _float_token(tok):
    """float of a token, or None unless it is a finite decimal number."""
    if not _FLOAT_RE.fullmatch(tok):
        return None
    v = float(tok)
    return v if np.isfinite(v) else None


def _int_token(tok):
    """int of a token, or None unless it is an integer that fits int64."""
    if not _INT_RE.fullmatch(tok):
        return None
    digits = tok.lstrip(b"+-").lstrip(b"0") or b"0"
    if len(digits) > 19:
        return None
    v = int(tok)
    return v if -_INT64_MAX - 1 <= v <= _INT64_MAX else None


def _detect_triangles(filename, fmt):
    if fmt is None:
        ext = os.path.splitext(str(filename))[1].lower()
        fmt = ext[1:] if ext in (".htf", ".hpf") else "any"
    fmt = str(fmt).lower()
    if fmt not in ("htf", "hpf", "any"):
        raise ValueError(f"unknown format {fmt!r}: expected 'htf', 'hpf' or None")
    return fmt == "htf"


def loads(data, filename="<string>", fmt=None):
    """Parse HTF/HPF text.

    Parameters
    ----------
    data : str or bytes
        The file's content.
    filename : str
        Name used in error messages; its extension picks the format when
        `fmt` is None.
    fmt : {"htf", "hpf", None}
        "htf": every polygon must be a triangle; "hpf": any polygon with at
        least 3 vertices. None: "htf" for a ``.htf`` name, otherwise polygons
        of any size are accepted.

    Returns
    -------
    PolygonSoup

    Raises
    ------
    HTFError
        For any malformed input, naming the line.
    """
    tri = _detect_triangles(filename, fmt)
    if isinstance(data, str):
        raw = data.encode("utf-8", "surrogatepass")
    elif isinstance(data, (bytes, bytearray, memoryview)):
        raw = bytes(data)
    else:
        raise TypeError(f"loads() takes str or bytes, not {type(data).__name__}")
    return _parse(raw, str(filename), tri)


def load(path, fmt=None):
    """Read an HTF/HPF file.

    Parameters
    ----------
    path : str or os.PathLike
    fmt : {"htf", "hpf", None}
        As in :func:`loads`; None picks it from the extension.

    Returns
    -------
    PolygonSoup

    Raises
    ------
    HTFError
        Malformed content (message starts with the path and line).
    OSError
        The file cannot be read.
    """
    with open(path, "rb") as fh:
        raw = fh.read()
    name = os.fspath(path)
    if isinstance(name, bytes):
        name = os.fsdecode(name)
    return _parse(raw, name, _detect_triangles(name, fmt))


def _parse(raw, filename, tri):
    if raw.startswith(b"\xef\xbb\xbf"):         # UTF-8 byte order mark
        raw = raw[3:]
    try:
        soup = _parse_fast(raw, tri)
    except Exception:   # pragma: no cover - the fast path only declines
        soup = None
    if soup is None:
        soup = _parse_local(raw, filename, tri)
    return soup


def _parse_fast(raw, tri):
    """Vectorised reader; returns None wherever it is not sure (never raises)."""
    if not raw.isascii():
        try:
            raw.decode("utf-8")
        except UnicodeDecodeError:
            return None
    data = _COMMENT_RE.sub(b"", raw) if b"#" in raw else raw
    if not data or data.translate(None, _WS + _NUMBER_CHARS):
        return None
    buf = np.frombuffer(data, dtype=np.uint8)
    tokch = buf > 32                                 # token bytes (not blanks)
    starts = np.flatnonzero(tokch[1:] > tokch[:-1]) + 1
    if tokch[0]:
        starts = np.concatenate(([0], starts))
    del tokch
    ntok = starts.size
    if ntok < 2:
        return None
    newlines = np.flatnonzero(buf == 10)
    line_starts = np.concatenate(([0], newlines + 1, [len(data) + 1]))
    first_tok = np.searchsorted(starts, line_starts)          # per line (+ end)
    counts = np.diff(first_tok)
    sig = np.flatnonzero(counts)                             # non-blank lines
    sc = counts[sig]

    def line_tokens(k):
        """Tokens of the k-th non-blank line."""
        return data[line_starts[sig[k]]:line_starts[sig[k] + 1]].split()

    if sc[0] != 2:
        return None
    p, m = (_int_token(t) for t in line_tokens(0))
    if p is None or m is None or p < 0 or m < 0:
        return None
    if sig.size < 1 + 2 * p or np.any(sc[1:1 + 2 * p] != 3):
        return None
    face_tok0 = int(first_tok[sig[1 + 2 * p]]) if sig.size > 1 + 2 * p else ntok
    if p:
        end = starts[face_tok0] if face_tok0 < ntok else len(data)
        values = _fromstring(data[starts[2]:end], np.float64, 6 * p)
        if values is None or not np.isfinite(values).all():
            return None
    else:
        values = np.zeros(0)
    points = values[:3 * p].reshape(-1, 3)
    radiosity = values[3 * p:].reshape(-1, 3)

    fc = sc[1 + 2 * p:]
    first = 1 + 2 * p                                # non-blank line index
    n_faces_decl = None
    if fc.size and fc[0] == 1:
        n_faces_decl = _int_token(line_tokens(first)[0])
        if n_faces_decl is None or n_faces_decl < 0:
            return None
        fc = fc[1:]
        first += 1
    if fc.size == 0:
        if m != 0 or (n_faces_decl not in (None, 0)):
            return None
        return _make_soup(points, radiosity, np.zeros(1, np.int64), np.zeros(0, np.int64),
                          np.zeros(0, np.int64), np.zeros(0, np.int64))
    t0 = int(first_tok[sig[first]])
    region = data[starts[t0]:]
    # Digits and blanks only (signs, dots, exponents: the reference decides).
    # Tokens too long for int64 read as INT64_MAX and are caught below.
    if any(c in region for c in (b"+", b"-", b".", b"e", b"E")):
        return None
    ints = _fromstring(region, np.int64, ntok - t0)
    if ints is None:
        return None
    if ints.max() >= _INT64_MAX:
        return None
    is_hdr = fc == 2
    if np.any(fc < 2) or (tri and np.any(fc[~is_hdr] != 3)):
        return None
    hdr_lines = np.flatnonzero(is_hdr)
    if hdr_lines.size == 0 or hdr_lines[0] != 0:
        return None
    line_tok = np.zeros(fc.size, dtype=np.int64)
    np.cumsum(fc[:-1], out=line_tok[1:])
    n_in_face = ints[line_tok[hdr_lines]]
    material = ints[line_tok[hdr_lines] + 1]
    found = np.diff(np.concatenate((hdr_lines, [fc.size]))) - 1
    if np.any(n_in_face != found) or np.any(n_in_face < 1) or int(found.sum()) != m:
        return None
    if n_faces_decl is not None and n_faces_decl != hdr_lines.size:
        return None
    sizes = fc[~is_hdr].astype(np.int64)
    offsets = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    is_poly_tok = np.repeat(~is_hdr, fc)
    indices = ints[is_poly_tok]
    if indices.size and indices.max() >= p:
        return None
    if _first_repeat(offsets, indices, p) >= 0:
        return None
    poly_face = np.repeat(np.arange(hdr_lines.size, dtype=np.int64), found)
    return _make_soup(points, radiosity, offsets, indices, poly_face, material)


def _make_soup(points, radiosity, offsets, indices, poly_face, material):
    return PolygonSoup(points=points, radiosity=radiosity, poly_offsets=offsets,
                       poly_indices=indices, poly_face=poly_face, face_material=material)


def _show(tok):
    text = tok.decode("utf-8", "backslashreplace")
    if len(text) > 24:
        text = text[:21] + "..."
    return repr(text)


class _Lines:
    """Significant lines (comment-free, non-blank) with their 1-based numbers."""

    def __init__(self, raw, filename):
        self.lines = raw.split(b"\n")
        self.n_lines = len(self.lines) - (1 if self.lines and self.lines[-1] == b"" else 0)
        self.filename = filename
        self.ascii = raw.isascii()
        self.i = 0

    def next(self):
        """(line number, tokens) of the next significant line, or None at EOF."""
        lines = self.lines
        while self.i < len(lines):
            line = lines[self.i]
            self.i += 1
            if not self.ascii:
                try:
                    line.decode("utf-8")
                except UnicodeDecodeError as exc:
                    raise self.error(self.i, f"invalid UTF-8 byte 0x{line[exc.start]:02x} "
                                             f"(the file must be ASCII text; UTF-8 is "
                                             f"allowed in comments)") from None
            if b"#" in line:
                line = line[:line.index(b"#")]
            toks = line.split()
            if toks:
                return self.i, toks
        return None

    def error(self, line, message):
        return HTFError(self.filename, line, message)

    def eof(self, expected):
        return HTFError(self.filename, self.n_lines + 1,
                        f"unexpected end of file: expected {expected}")


_FACE_HEADER = "face header '<polygons in face> <material index>'"
_SECTIONS = (("coordinates 'x y z'", "coordinates"),
             ("radiosity values 'r g b'", "radiosity"))


def _want_int(filename, line, tok, what, where=""):
    """Non-negative int of a token, or HTFError naming `line`."""
    v = _int_token(tok)
    if v is None:
        if _INT_RE.fullmatch(tok):
            raise HTFError(filename, line, f"{what} {_show(tok)}{where} is too large")
        raise HTFError(filename, line, f"invalid {what} {_show(tok)}{where}: "
                                       f"expected an integer")
    if v < 0:
        raise HTFError(filename, line, f"negative {what} {v}{where}")
    return v


def _want_float(filename, line, tok, what):
    """float of a token, or HTFError naming `line`."""
    if not _FLOAT_RE.fullmatch(tok):
        raise HTFError(filename, line, f"invalid number {_show(tok)} in {what}: "
                                       f"expected a finite decimal number")
    v = float(tok)
    if not np.isfinite(v):
        raise HTFError(filename, line, f"number {_show(tok)} in {what} is out of "
                                       f"range for float64")
    return v


def _check_header(filename, line, toks):
    """(P, M) of the header line's tokens."""
    if len(toks) != 2:
        raise HTFError(filename, line, f"expected header '<npoints> <npolygons>', "
                                       f"got {len(toks)} values")
    return (_want_int(filename, line, toks[0], "point count"),
            _want_int(filename, line, toks[1], "polygon count"))


def _check_point(filename, line, toks, section, k):
    """The 3 floats of point k's line in `section` (0: coordinates, 1: radiosity)."""
    label, what = _SECTIONS[section]
    if len(toks) != 3:
        raise HTFError(filename, line, f"expected 3 {label} for point {k}, "
                                       f"got {len(toks)}")
    return [_want_float(filename, line, t, f"{what} of point {k}") for t in toks]


def _check_face_header(filename, line, toks, face, read, m):
    """(polygon count, material) of face `face`'s header; `read` polygons so far."""
    if len(toks) != 2:
        raise HTFError(filename, line, f"expected {_FACE_HEADER}, got {len(toks)} values")
    count = _want_int(filename, line, toks[0], "polygon count", f" for face {face}")
    mat = _want_int(filename, line, toks[1], "material index", f" for face {face}")
    if count == 0:
        raise HTFError(filename, line, f"face {face} has 0 polygons; a face needs at least 1")
    if count > m - read:
        raise HTFError(filename, line, f"face {face} declares {count} polygons but only "
                                       f"{m - read} of the declared {m} remain")
    return count, mat


def _check_polygon(filename, line, toks, read, p, tri):
    """Vertex indices (list of int) of polygon `read`."""
    if tri and len(toks) != 3:
        raise HTFError(filename, line, f"expected 3 vertex indices, got {len(toks)}")
    if len(toks) < 3:
        raise HTFError(filename, line, f"expected at least 3 vertex indices, "
                                       f"got {len(toks)}")
    poly = []
    seen = set()
    for t in toks:
        v = int(t) if t.isdigit() and len(t) < 19 else _int_token(t)
        if v is None:
            if _INT_RE.fullmatch(t):
                raise HTFError(filename, line, f"vertex index {_show(t)} of polygon {read} "
                                               f"out of range [0, {p})")
            raise HTFError(filename, line, f"invalid vertex index {_show(t)} in polygon "
                                           f"{read}: expected an integer")
        if not 0 <= v < p:
            raise HTFError(filename, line, f"vertex index {v} of polygon {read} out of "
                                           f"range [0, {p})")
        if v in seen:
            raise HTFError(filename, line, f"degenerate polygon {read}: vertex index "
                                           f"{v} repeated")
        seen.add(v)
        poly.append(v)
    return poly


def _parse_slow(raw, filename, tri):
    """Reference line-by-line reader: returns the soup or raises HTFError.

    The definition of what the format accepts and which error comes first;
    :func:`_parse_local` gives the same result faster (checked by the tests).
    """
    src = _Lines(raw, filename)
    header = src.next()
    if header is None:
        raise src.error(1, "empty file: expected header '<npoints> <npolygons>'")
    p, m = _check_header(filename, *header)

    blocks = []
    for section, (label, _) in enumerate(_SECTIONS):
        vals = []
        for k in range(p):
            got = src.next()
            if got is None:
                raise src.eof(f"{label} of point {k} ({k} of {p} read)")
            vals.extend(_check_point(filename, *got, section, k))
        blocks.append(np.array(vals, dtype=np.float64).reshape(-1, 3))
    points, radiosity = blocks

    got = src.next()
    n_faces_decl = None
    count_line = None
    if got is not None and len(got[1]) == 1:
        count_line, toks = got
        n_faces_decl = _want_int(filename, count_line, toks[0], "face count")
        got = src.next()
    elif got is not None and len(got[1]) != 2 and m > 0:
        raise src.error(got[0], f"expected face count '<nfaces>' or {_FACE_HEADER}, "
                                f"got {len(got[1])} values")

    sizes, indices, poly_face, material = [], [], [], []
    read = 0
    face = 0
    while read < m:
        if got is None:
            raise src.eof(f"{_FACE_HEADER} ({read} of {m} polygons read)")
        count, mat = _check_face_header(filename, *got, face, read, m)
        material.append(mat)
        for _ in range(count):
            got = src.next()
            if got is None:
                raise src.eof(f"vertex indices of polygon {read} ({read} of {m} read)")
            poly = _check_polygon(filename, *got, read, p, tri)
            sizes.append(len(poly))
            indices.extend(poly)
            poly_face.append(face)
            read += 1
        face += 1
        got = src.next()
    if got is not None:
        raise src.error(got[0], f"extra data after the last polygon "
                                f"({m} polygons declared)")
    if n_faces_decl is not None and n_faces_decl != face:
        raise src.error(count_line, f"face-count line declares {n_faces_decl} faces "
                                    f"but the file has {face}")
    offsets = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(np.array(sizes, dtype=np.int64), out=offsets[1:])
    return _make_soup(points, radiosity, offsets, np.array(indices, dtype=np.int64),
                      np.array(poly_face, dtype=np.int64), np.array(material, dtype=np.int64))


# ------------------------------------------------- local fallback (fast errors)

_IS_WS = np.zeros(256, dtype=bool)
_IS_WS[list(_WS)] = True
_DIGITS = b"0123456789"
_PRINTABLE = bytes(range(33, 256))
_TOKEN_CHUNK = 1 << 15    # tokens per vectorised block of the local reader


def _token_values(data, starts, ends, t0, t1, as_float):
    """Values of tokens t0 .. t1-1 and whether each is a valid number.

    Blocks of _TOKEN_CHUNK tokens are read by ``np.fromstring``; a block it
    does not fully accept is read token by token (``_float_token`` /
    ``_int_token``), so an odd token costs one block, not the file.

    Returns
    -------
    values : (t1 - t0,) float64 or int64
        Garbage where `ok` is False.
    ok : (t1 - t0,) bool
        Finite decimal number (floats) / integer that fits int64 (ints).
    """
    n = max(t1 - t0, 0)
    dtype = np.float64 if as_float else np.int64
    values = np.zeros(n, dtype=dtype)
    ok = np.zeros(n, dtype=bool)
    allowed = _WS + (_NUMBER_CHARS if as_float else _DIGITS)
    parse_token = _float_token if as_float else _int_token
    for c0 in range(t0, t1, _TOKEN_CHUNK):
        c1 = min(t1, c0 + _TOKEN_CHUNK)
        region = data[starts[c0]:ends[c1 - 1]]
        got = None
        if not region.translate(None, allowed):
            got = _fromstring(region, dtype, c1 - c0)
            if got is not None and (not np.isfinite(got).all() if as_float
                                    else got.max() >= _INT64_MAX):
                got = None
        if got is not None:
            values[c0 - t0:c1 - t0] = got
            ok[c0 - t0:c1 - t0] = True
            continue
        for t in range(c0, c1):
            v = parse_token(data[starts[t]:ends[t]])
            if v is not None:
                values[t - t0] = v
                ok[t - t0] = True
    return values, ok


def _next_bad(clean):
    """For each position, the first position >= it whose `clean` is False (n if none)."""
    n = clean.size
    pos = np.where(clean, n, np.arange(n))
    return np.minimum.accumulate(pos[::-1])[::-1]


def _repeat_mask(offsets, indices, n_points):
    """Per polygon: does it repeat a vertex index? indices in [0, n_points)."""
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


def _line_table(raw):
    """Tokens and non-blank lines of a file's bytes (comments removed).

    Returns
    -------
    data : bytes
        `raw` without comments (line ends kept).
    starts, ends : (T,) int64
        Byte range of each token in `data`.
    first : (N,) int64
        First token of each non-blank line.
    sig_line : (N,) int64
        1-based line numbers (counted at LF) of the non-blank lines.
    sig_count : (N,) int64
        Tokens per non-blank line.
    """
    data = _COMMENT_RE.sub(b"", raw) if b"#" in raw else raw
    buf = np.frombuffer(data, dtype=np.uint8)
    # token bytes: not blanks (bytes.split); other control bytes are token bytes too
    tokch = ~_IS_WS[buf] if data.translate(None, _WS + _PRINTABLE) else buf > 32
    edge = np.flatnonzero(tokch[1:] != tokch[:-1]) + 1
    if tokch.size and tokch[0]:
        edge = np.concatenate(([0], edge))
    if tokch.size and tokch[-1]:
        edge = np.concatenate((edge, [tokch.size]))
    starts, ends = edge[0::2], edge[1::2]
    del tokch, edge
    line_start = np.concatenate(([0], np.flatnonzero(buf == 10) + 1, [len(data) + 1]))
    line_tok = np.searchsorted(starts, line_start)   # first token of each line (+ end)
    sig_line = np.flatnonzero(np.diff(line_tok))     # non-blank lines, 0-based
    first = line_tok[sig_line]
    sig_count = line_tok[sig_line + 1] - first
    return data, starts, ends, first, sig_line + 1, sig_count


def source_lines(data):
    """Line numbers of the records of a valid HTF/HPF file.

    Parameters
    ----------
    data : bytes or str
        A file's content that :func:`loads` accepts.

    Returns
    -------
    dict
        ``header`` int; ``point``, ``radiosity`` (P,) int64: lines of each
        point's coordinates and radiosity; ``face`` (F,) int64: face header
        lines; ``polygon`` (M,) int64: polygon lines. 1-based, counted at LF.
    """
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else bytes(data)
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    text, starts, ends, _, line, count = _line_table(raw)
    p = int(text[starts[0]:ends[0]]) if line.size else 0
    rest, rest_count = line[1 + 2 * p:], count[1 + 2 * p:]
    if rest_count.size and rest_count[0] == 1:            # the face-count line
        rest, rest_count = rest[1:], rest_count[1:]
    return dict(header=int(line[0]) if line.size else 1, point=line[1:1 + p],
                radiosity=line[1 + p:1 + 2 * p], face=rest[rest_count == 2],
                polygon=rest[rest_count != 2])


def _parse_local(raw, filename, tri):
    """The reference reader's result and errors, vectorised where the input is clean.

    Tokens are read in blocks (:func:`_token_values`); the reference's walk
    over the file (header, 2P point lines, face headers, polygons) then jumps
    over every run of lines known to be valid and runs the reference's own
    line checks only on the lines that are not, so an error on the last line
    of a large file, or one token the vectorised path declines, costs about
    one block. Returns the soup or raises HTFError exactly as
    :func:`_parse_slow` does.
    """
    n_lines = raw.count(b"\n") + (0 if raw.endswith(b"\n") or not raw else 1)
    poison = None
    if not raw.isascii():
        try:
            raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = raw.count(b"\n", 0, exc.start) + 1
            poison = HTFError(filename, line, f"invalid UTF-8 byte 0x{raw[exc.start]:02x} "
                                              f"(the file must be ASCII text; UTF-8 is "
                                              f"allowed in comments)")
            raw = raw[:raw.rfind(b"\n", 0, exc.start) + 1]    # the lines before it
    data, starts, ends, first, sig_line, sig_count = _line_table(raw)
    nsig = sig_line.size

    def get(g):
        """(line number, tokens) of non-blank line g, or None at the end."""
        if g < nsig:
            t = int(first[g])
            return int(sig_line[g]), [data[s:e] for s, e in
                                      zip(starts[t:t + sig_count[g]].tolist(),
                                          ends[t:t + sig_count[g]].tolist())]
        if poison is not None:
            raise poison
        return None

    def eof(expected):
        return HTFError(filename, n_lines + 1, f"unexpected end of file: expected {expected}")

    header = get(0)
    if header is None:
        raise HTFError(filename, 1, "empty file: expected header '<npoints> <npolygons>'")
    p, m = _check_header(filename, *header)

    # Point lines: non-blank lines 1 .. 2P.
    n_pt = min(2 * p, nsig - 1)
    t0 = int(first[1]) if n_pt else 0
    t1 = int(first[1 + n_pt]) if 1 + n_pt < nsig else starts.size
    fvals, fok = _token_values(data, starts, ends, t0, t1 if n_pt else t0, True)
    cnt = sig_count[1:1 + n_pt]
    bad_cum = np.concatenate(([0], np.cumsum(~fok)))
    loc = first[1:1 + n_pt] - t0
    pt_clean = (cnt == 3) & (bad_cum[loc + cnt] == bad_cum[loc])
    pt_next = _next_bad(pt_clean)
    for section, (label, _) in enumerate(_SECTIONS):
        k = 0
        while k < p:
            q = section * p + k                      # point line q is non-blank line q + 1
            if q >= n_pt:
                get(q + 1)                           # the poison, if any
                raise eof(f"{label} of point {k} ({k} of {p} read)")
            if pt_clean[q]:
                k += min(p - k, int(pt_next[q]) - q)
                continue
            vals = _check_point(filename, *get(q + 1), section, k)
            fvals[loc[q]:loc[q] + 3] = vals          # (not reached: unclean lines raise)
            k += 1
    values = fvals.reshape(-1, 3) if p else np.zeros((0, 3))
    points, radiosity = values[:p], values[p:]

    # The face-count line, then face headers and polygons.
    g = 1 + 2 * p
    got = get(g)
    n_faces_decl = count_line = None
    if got is not None and len(got[1]) == 1:
        count_line = got[0]
        n_faces_decl = _want_int(filename, count_line, got[1][0], "face count")
        g += 1
    elif got is not None and len(got[1]) != 2 and m > 0:
        raise HTFError(filename, got[0], f"expected face count '<nfaces>' or "
                                         f"{_FACE_HEADER}, got {len(got[1])} values")
    s = g                                            # the face section: lines s .. nsig-1
    n = max(nsig - s, 0)
    fc = sig_count[s:]
    ft = first[s:]
    t0 = int(ft[0]) if n else starts.size
    ivals, iok = _token_values(data, starts, ends, t0, starts.size, False)
    ft = ft - t0
    is_hdr = fc == 2
    good = iok & (ivals >= 0) & (ivals < p)
    bad_cum = np.concatenate(([0], np.cumsum(~good)))
    size_ok = (fc == 3) if tri else (fc >= 3)
    p_clean = ~is_hdr & size_ok & (bad_cum[ft + fc] == bad_cum[ft])
    cand = np.flatnonzero(p_clean)
    if cand.size:
        offs = np.concatenate(([0], np.cumsum(fc[cand])))
        tok = np.repeat(ft[cand] - offs[:-1], fc[cand]) + np.arange(int(offs[-1]))
        p_clean[cand[_repeat_mask(offs, ivals[tok], p)]] = False
    p_next = _next_bad(p_clean)
    hdr = np.flatnonzero(is_hdr)
    h_tok = ft[hdr]
    count = ivals[h_tok] if hdr.size else np.zeros(0, dtype=np.int64)
    mat = ivals[h_tok + 1] if hdr.size else np.zeros(0, dtype=np.int64)
    gap = np.diff(np.concatenate((hdr, [n]))) - 1
    h_ok = iok[h_tok] & iok[h_tok + 1] & (count >= 1) & (mat >= 0) & (count == gap)
    c_eff = np.where(h_ok, count, 0)
    read_before = np.concatenate(([0], np.cumsum(c_eff)))
    h_ok &= read_before[1:] <= m
    unclean_cum = np.concatenate(([0], np.cumsum(~p_clean & ~is_hdr)))
    h_ok &= unclean_cum[hdr + 1 + gap] == unclean_cum[hdr + 1]   # its polygons clean
    if hdr.size == 0 or hdr[0] != 0:
        j = 0
    else:
        j = int(np.argmin(h_ok)) if not h_ok.all() else hdr.size
    face, read = j, int(read_before[j])
    if j:
        g = s + (int(hdr[j]) if j < hdr.size else n)
    while read < m:                                  # the reference's loop
        got = get(g)
        if got is None:
            raise eof(f"{_FACE_HEADER} ({read} of {m} polygons read)")
        c, _ = _check_face_header(filename, *got, face, read, m)
        g += 1
        while c:
            q = g - s
            if q < n and p_clean[q]:
                run = min(c, int(p_next[q]) - q)
                g, read, c = g + run, read + run, c - run
                continue
            got = get(g)
            if got is None:
                raise eof(f"vertex indices of polygon {read} ({read} of {m} read)")
            poly = _check_polygon(filename, *got, read, p, tri)
            ivals[ft[q]:ft[q] + len(poly)] = poly     # (not reached: unclean lines raise)
            g, read, c = g + 1, read + 1, c - 1
        face += 1
    got = get(g)
    if got is not None:
        raise HTFError(filename, got[0], f"extra data after the last polygon "
                                         f"({m} polygons declared)")
    if n_faces_decl is not None and n_faces_decl != face:
        raise HTFError(filename, count_line, f"face-count line declares {n_faces_decl} "
                                             f"faces but the file has {face}")
    # Valid: every 2-token line is a face header, every other line a polygon.
    polys = np.flatnonzero(~is_hdr)
    sizes = fc[polys].astype(np.int64)
    offsets = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    tok = np.repeat(ft[polys] - offsets[:-1], sizes) + np.arange(int(offsets[-1]))
    counts = np.diff(np.concatenate((hdr, [n]))) - 1
    poly_face = np.repeat(np.arange(hdr.size, dtype=np.int64), counts)
    return _make_soup(points.copy(), radiosity.copy(), offsets, ivals[tok].copy(),
                      poly_face, mat.copy())


# ------------------------------------------------------------------ writing

def _dump_bytes(soup, fmt, filename):
    if not isinstance(soup, PolygonSoup):
        raise TypeError(f"expected a PolygonSoup, not {type(soup).__name__}")
    problem = _soup_problem(soup)
    if problem:
        raise HTFError(filename, None, f"cannot write the soup: {problem}")
    tri = soup.is_triangles
    if fmt is None:
        fmt = "htf" if tri else "hpf"
    fmt = str(fmt).lower()
    if fmt not in ("htf", "hpf"):
        raise ValueError(f"unknown format {fmt!r}: expected 'htf' or 'hpf'")
    if fmt == "htf" and not tri:
        sizes = soup.polygon_sizes()
        bad = int(np.flatnonzero(sizes != 3)[0])
        raise HTFError(filename, None, f"cannot write HTF: polygon {bad} has "
                                       f"{int(sizes[bad])} vertices (HTF holds "
                                       f"triangles only; write HPF)")
    p, m, f = soup.n_points, soup.n_polygons, soup.n_faces
    sizes = soup.polygon_sizes()
    offsets, indices, face = soup.poly_offsets, soup.poly_indices, soup.poly_face
    if m and np.any(face[1:] < face[:-1]):       # group polygons by face
        order = np.argsort(face, kind="stable")
        sizes = sizes[order]
        new_off = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(sizes, out=new_off[1:])
        gather = np.repeat(offsets[:-1][order] - new_off[:-1], sizes) + np.arange(new_off[-1])
        indices = indices[gather]
        face = face[order]
    per_face = np.bincount(face, minlength=f) if m else np.zeros(f, dtype=np.int64)

    parts = [b"%d %d\n" % (p, m)]
    seps = np.tile(np.array([32, 32, 10], dtype=np.uint8), p)
    parts.append(_format_floats(soup.points.ravel(), seps))
    parts.append(_format_floats(soup.radiosity.ravel(), seps))
    parts.append(b"%d\n" % f)
    if m:
        # Lines: face f's header sits before its polygons.
        first_poly = np.zeros(f, dtype=np.int64)
        np.cumsum(per_face[:-1], out=first_poly[1:])
        n_lines = f + m
        line_size = np.empty(n_lines, dtype=np.int64)
        hdr_line = first_poly + np.arange(f)
        poly_line = np.arange(m) + face + 1
        line_size[hdr_line] = 2
        line_size[poly_line] = sizes
        start = np.zeros(n_lines + 1, dtype=np.int64)
        np.cumsum(line_size, out=start[1:])
        vals = np.empty(int(start[-1]), dtype=np.int64)
        vals[start[hdr_line]] = per_face
        vals[start[hdr_line] + 1] = soup.face_material
        poly_new_off = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(sizes, out=poly_new_off[1:])
        dest = np.repeat(start[poly_line] - poly_new_off[:-1], sizes) + np.arange(indices.size)
        vals[dest] = indices
        sep = np.full(vals.size, 32, dtype=np.uint8)
        sep[start[1:] - 1] = 10
        parts.append(_format_ints(vals, sep))
    return b"".join(parts)


def dumps(soup, fmt=None):
    """Write a soup as HTF/HPF text.

    Parameters
    ----------
    soup : PolygonSoup
    fmt : {"htf", "hpf", None}
        None: "htf" when every polygon is a triangle, else "hpf".

    Returns
    -------
    str
        Canonical text: single spaces, LF line ends, the face-count line,
        polygons grouped by face (faces in index order, polygons of a face in
        their order in the soup), floats as Python's ``repr``.

    Raises
    ------
    HTFError
        If the soup is invalid (see :meth:`PolygonSoup.validate`), has a face
        without polygons, or `fmt` is "htf" and some polygon is not a triangle.
    """
    return _dump_bytes(soup, fmt, "<soup>").decode("ascii")


def dump(soup, path, fmt=None):
    """Write a soup to an HTF/HPF file.

    Parameters
    ----------
    soup : PolygonSoup
    path : str or os.PathLike
    fmt : {"htf", "hpf", None}
        None: from the extension (``.htf`` / ``.hpf``), else as in
        :func:`dumps`.

    Raises
    ------
    HTFError
        As :func:`dumps` (nothing is written then).
    OSError
        The file cannot be written.
    """
    name = os.fspath(path)
    if isinstance(name, bytes):
        name = os.fsdecode(name)
    if fmt is None:
        ext = os.path.splitext(name)[1].lower()
        if ext in (".htf", ".hpf"):
            fmt = ext[1:]
    data = _dump_bytes(soup, fmt, name)
    with open(path, "wb") as fh:
        fh.write(data)
