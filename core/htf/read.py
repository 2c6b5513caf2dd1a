"""Reading HTF/HPF files: :func:`loads` and :func:`load`.

A vectorised reader runs first and declines (returns None) wherever it is not
sure; the checking reader (:func:`.check.parse_checked`) then gives the
soup or the error naming the line, as the line-by-line reference does. No
exception but :class:`.HTFError` (or OSError, TypeError, ValueError for the
arguments) escapes, whatever the bytes.
"""

from __future__ import annotations

import os

import numpy as np

from .check import (COMMENT_RE, INT64_MAX, NUMBER_CHARS, WS, fromstring_exact, int_token,
                        parse_checked)
from .soup import PolygonSoup, first_repeat

__all__ = ["loads", "load", "parse_fast"]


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
        soup = parse_fast(raw, tri)
    except Exception:   # pragma: no cover - the fast path only declines
        soup = None
    if soup is None:
        soup = parse_checked(raw, filename, tri)
    return soup


def parse_fast(raw, tri):
    """Vectorised reader of ``raw`` (bytes, no BOM; ``tri``: triangles): a soup, or
    None wherever it is not sure (never raises; :func:`loads` then parses each
    token with checks). Public for the tests that hold it to the reference reader."""
    if not raw.isascii():
        try:
            raw.decode("utf-8")
        except UnicodeDecodeError:
            return None
    data = COMMENT_RE.sub(b"", raw) if b"#" in raw else raw
    if not data or data.translate(None, WS + NUMBER_CHARS):
        return None
    buf = np.frombuffer(data, dtype=np.uint8)
    tokch = np.zeros(buf.size + 1, dtype=bool)       # token bytes (not blanks), after a blank
    np.greater(buf, 32, out=tokch[1:])
    rise = np.greater(tokch[1:], tokch[:-1])
    del tokch
    starts = np.flatnonzero(rise)
    del rise
    if buf.size < 2**31 - 1:                         # half the memory per token
        starts = starts.astype(np.int32)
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
    p, m = (int_token(t) for t in line_tokens(0))
    if p is None or m is None or p < 0 or m < 0:
        return None
    if sig.size < 1 + 2 * p or np.any(sc[1:1 + 2 * p] != 3):
        return None
    face_tok0 = int(first_tok[sig[1 + 2 * p]]) if sig.size > 1 + 2 * p else ntok
    if p:
        end = starts[face_tok0] if face_tok0 < ntok else len(data)
        values = fromstring_exact(data[starts[2]:end], np.float64, 6 * p)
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
        n_faces_decl = int_token(line_tokens(first)[0])
        if n_faces_decl is None or n_faces_decl < 0:
            return None
        fc = fc[1:]
        first += 1
    if fc.size == 0:
        if m != 0 or (n_faces_decl not in (None, 0)):
            return None
        return PolygonSoup(points, radiosity, np.zeros(1, np.int64), np.zeros(0, np.int64),
                          np.zeros(0, np.int64), np.zeros(0, np.int64))
    t0 = int(first_tok[sig[first]])
    region = data[starts[t0]:]
    # Digits and blanks only (signs, dots, exponents: the reference decides).
    # Tokens too long for int64 read as INT64_MAX and are caught below.
    if any(c in region for c in (b"+", b"-", b".", b"e", b"E")):
        return None
    ints = fromstring_exact(region, np.int64, ntok - t0)
    if ints is None:
        return None
    if ints.max() >= INT64_MAX:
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
    if first_repeat(offsets, indices, p) >= 0:
        return None
    poly_face = np.repeat(np.arange(hdr_lines.size, dtype=np.int64), found)
    return PolygonSoup(points, radiosity, offsets, indices, poly_face, material)
