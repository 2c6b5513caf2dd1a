"""Writing HTF/HPF files: :func:`dumps` and :func:`dump`.

The canonical form: single spaces, LF line ends, the face-count line,
polygons grouped by face, floats as Python's ``repr`` (so reading the text
back reproduces every float64 bit), integers in decimal.
"""

from __future__ import annotations

import os

import numpy as np

from .float_format import format_floats, format_ints
from .soup import HTFError, PolygonSoup, soup_problem

__all__ = ["dumps", "dump"]


def _dump_bytes(soup, fmt, filename):
    if not isinstance(soup, PolygonSoup):
        raise TypeError(f"expected a PolygonSoup, not {type(soup).__name__}")
    problem = soup_problem(soup)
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
    parts.append(format_floats(soup.points.ravel(), seps))
    parts.append(format_floats(soup.radiosity.ravel(), seps))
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
        parts.append(format_ints(vals, sep))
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
    from ..safe_write import write_bytes          # whole, umask, never through a link
    write_bytes(path, data)
