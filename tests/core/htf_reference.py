"""The line-by-line reference HTF/HPF reader (tests only).

:func:`parse_reference` defines what the format accepts and which error comes
first; the product's readers (``core/htf/read.py``, ``core/htf/check.py``)
must give the same soup or the same error (line, message).
"""
import numpy as np

from shadow_maps.core.htf.check import (FACE_HEADER, SECTIONS, check_face_header, check_header,
                                        check_point, check_polygon, want_int)
from shadow_maps.core.htf.soup import HTFError, PolygonSoup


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


def parse_reference(raw, filename, tri):
    """Reference line-by-line reader: returns the soup or raises HTFError.

    The definition of what the format accepts and which error comes first;
    ``htf.check.parse_checked`` gives the same result faster (checked by the
    tests).
    """
    src = _Lines(raw, filename)
    header = src.next()
    if header is None:
        raise src.error(1, "empty file: expected header '<npoints> <npolygons>'")
    p, m = check_header(filename, *header)

    blocks = []
    for section, (label, _) in enumerate(SECTIONS):
        vals = []
        for k in range(p):
            got = src.next()
            if got is None:
                raise src.eof(f"{label} of point {k} ({k} of {p} read)")
            vals.extend(check_point(filename, *got, section, k))
        blocks.append(np.array(vals, dtype=np.float64).reshape(-1, 3))
    points, radiosity = blocks

    got = src.next()
    n_faces_decl = None
    count_line = None
    if got is not None and len(got[1]) == 1:
        count_line, toks = got
        n_faces_decl = want_int(filename, count_line, toks[0], "face count")
        got = src.next()
    elif got is not None and len(got[1]) != 2 and m > 0:
        raise src.error(got[0], f"expected face count '<nfaces>' or {FACE_HEADER}, "
                                f"got {len(got[1])} values")

    sizes, indices, poly_face, material = [], [], [], []
    read = 0
    face = 0
    while read < m:
        if got is None:
            raise src.eof(f"{FACE_HEADER} ({read} of {m} polygons read)")
        count, mat = check_face_header(filename, *got, face, read, m)
        material.append(mat)
        for _ in range(count):
            got = src.next()
            if got is None:
                raise src.eof(f"vertex indices of polygon {read} ({read} of {m} read)")
            poly = check_polygon(filename, *got, read, p, tri)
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
    return PolygonSoup(points, radiosity, offsets, np.array(indices, dtype=np.int64),
                      np.array(poly_face, dtype=np.int64), np.array(material, dtype=np.int64))


# ------------------------------------------------- local fallback (fast errors)
