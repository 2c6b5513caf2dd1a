"""The report's ``.fac`` format: one viewing transformation per face (§7.3).

Line-oriented ASCII, one record a line, whitespace-separated::

    <face> rx ry rz vx vy vz ux uy uz focus resolution

``face`` and ``resolution`` are integers (fitting int64), the rest finite
decimal numbers (the HTF reader's number syntax), separated by blanks
(space, tab, CR, VT, FF); lines end at ``\\n`` (or ``\\r\\n``):
reference point ``r``, view point ``v``, view-up vector ``u``, focus. As
written here: floats in Python's shortest round-trip form (``-1.0``,
``0.0``, ``-0.0``, ``2.5e-05``), single spaces, ``\\n`` line ends, faces in
ascending order; ``resolution`` is ``max(res_u, res_v)`` of the face's map.
The reader also accepts blank lines and ``#`` comment lines (the report's
example has neither). See ``docs/formats.md``.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np

__all__ = ["FacError", "FacRecord", "read", "write", "loads", "dumps"]


class FacError(ValueError):
    """Malformed ``.fac`` input; the message names the file and line."""


@dataclass
class FacRecord:
    """The records of a ``.fac`` file, as arrays (K records).

    Attributes
    ----------
    index : (K,) int64
        Face index.
    reference : (K,3) float64
        Reference point (face centre), world units.
    view_point : (K,3) float64
        View point, world units.
    up : (K,3) float64
        View-up vector.
    focus : (K,) float64
    resolution : (K,) int64
        Map resolution (map vertices along the longer side).
    """

    index: np.ndarray
    reference: np.ndarray
    view_point: np.ndarray
    up: np.ndarray
    focus: np.ndarray
    resolution: np.ndarray

    def __len__(self):
        return int(self.index.size)


def _records_from(views, face_ids):
    """(index, reference, view_point, up, focus, resolution) from Views or FacRecord."""
    if hasattr(views, "reference"):               # FacRecord
        idx = views.index
        ref, vp, up = views.reference, views.view_point, views.up
        focus, res = views.focus, views.resolution
    else:                                         # Views
        ref, vp, up = views.centre, views.view_point, views.up
        focus = views.focus
        res = np.asarray(views.resolution).reshape(len(ref), -1).max(axis=1)
        idx = np.arange(len(ref))
    if face_ids is not None:
        idx = np.asarray(face_ids).ravel()
        if idx.size != len(ref):
            raise ValueError(f"face_ids must have {len(ref)} entries, got {idx.size}")
    return (np.asarray(idx).astype(np.int64), np.asarray(ref, np.float64),
            np.asarray(vp, np.float64), np.asarray(up, np.float64),
            np.asarray(focus, np.float64).ravel(),
            np.asarray(res).astype(np.int64).ravel())


def dumps(views, face_ids=None):
    """``.fac`` text of ``views``.

    Parameters
    ----------
    views : Views or FacRecord
        ``Views`` writes ``centre``, ``view_point``, ``up``, ``focus`` and
        ``max(resolution)`` per face.
    face_ids : (F,) int, optional
        Face index written per record (default ``0 .. F-1``).

    Returns
    -------
    str
    """
    idx, ref, vp, up, focus, res = _records_from(views, face_ids)
    for name, a in (("reference", ref), ("view point", vp), ("up", up),
                    ("focus", focus)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f".fac {name} values must be finite")
    out = []
    for k in range(idx.size):
        vals = (*ref[k], *vp[k], *up[k], focus[k])
        out.append(f"{int(idx[k])} " + " ".join(repr(float(x)) for x in vals)
                   + f" {int(res[k])}\n")
    return "".join(out)


def write(path, views, face_ids=None):
    """Write a ``.fac`` file.

    Parameters
    ----------
    path : str, os.PathLike or text file object
    views : Views or FacRecord
    face_ids : (F,) int, optional
        Face index per record (default ``0 .. F-1``).
    """
    text = dumps(views, face_ids)
    if hasattr(path, "write"):
        path.write(text)
        return
    from .safe_write import write_bytes          # whole, umask, never through a link
    write_bytes(path, text.encode("ascii"))


_INT_RE = re.compile(r"[+-]?[0-9]+")
_FLOAT_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_BLANKS = " \t\r\x0b\x0c"                # token separators (as in HTF files)
_SPLIT_RE = re.compile(f"[{_BLANKS}]+")
_INT64_MAX = (1 << 63) - 1


def _show(tok):
    return repr(tok if len(tok) <= 24 else tok[:21] + "...")


def _int(tok, what, where):
    if not _INT_RE.fullmatch(tok):
        raise FacError(f"{where}: {what} must be an integer, got {_show(tok)}")
    digits = tok.lstrip("+-").lstrip("0") or "0"     # leading zeros: no 4300-digit limit
    if len(digits) > 19:
        raise FacError(f"{where}: {what} {_show(tok)} is too large (at most 2**63 - 1)")
    v = -int(digits) if tok.startswith("-") else int(digits)
    if abs(v) > _INT64_MAX:
        raise FacError(f"{where}: {what} {_show(tok)} is too large (at most 2**63 - 1)")
    return v


def _float(tok, what, where):
    x = float(tok) if _FLOAT_RE.fullmatch(tok) else None
    if x is None or not np.isfinite(x):
        finite = tok.strip("+-").lower() in ("nan", "inf", "infinity") or x is not None
        raise FacError(f"{where}: {what} must be {'finite' if finite else 'a number'}, "
                       f"got {_show(tok)}")
    return x


_NAMES = ["rx", "ry", "rz", "vx", "vy", "vz", "ux", "uy", "uz", "focus"]


def _lines(text):
    """The lines of ``text`` (split at ``\\n``) one at a time (no list of them all)."""
    start = 0
    while True:
        end = text.find("\n", start)
        if end < 0:
            yield text[start:]
            return
        yield text[start:end]
        start = end + 1


def loads(text, filename="<string>"):
    """Parse ``.fac`` text.

    Parameters
    ----------
    text : str
    filename : str
        Used in error messages.

    Returns
    -------
    FacRecord

    Raises
    ------
    FacError
        Wrong number of fields, a value that is not a decimal number (or not
        finite, or an integer beyond int64), a negative face index or
        resolution < 1, or a repeated face index; the message is
        ``"<file>:<line>: ..."``, lines counted at ``\\n`` as an editor does.
    """
    idx, vals, res = [], [], []
    seen = {}
    for lineno, line in enumerate(_lines(text), 1):
        s = line.strip(_BLANKS)
        if not s or s.startswith("#"):
            continue
        where = f"{filename}:{lineno}"
        tok = _SPLIT_RE.split(s, maxsplit=12)       # a line of 10^7 fields: 13 strings
        if len(tok) != 12:
            got = len(tok) if len(tok) < 13 else "more"
            raise FacError(f"{where}: expected 12 fields (face, reference x y z, "
                           f"view point x y z, up x y z, focus, resolution), "
                           f"got {got}")
        f = _int(tok[0], "face index", where)
        if f < 0:
            raise FacError(f"{where}: face index must be >= 0, got {f}")
        if f in seen:
            raise FacError(f"{where}: face {f} repeated (first on line {seen[f]})")
        seen[f] = lineno
        row = [_float(t, n, where) for t, n in zip(tok[1:11], _NAMES)]
        r = _int(tok[11], "resolution", where)
        if r < 1:
            raise FacError(f"{where}: resolution must be >= 1, got {r}")
        idx.append(f)
        vals.append(row)
        res.append(r)
    v = np.array(vals, np.float64).reshape(-1, 10)
    return FacRecord(index=np.array(idx, np.int64), reference=v[:, 0:3].copy(),
                     view_point=v[:, 3:6].copy(), up=v[:, 6:9].copy(),
                     focus=v[:, 9].copy(), resolution=np.array(res, np.int64))


def read(path):
    """Read a ``.fac`` file.

    Parameters
    ----------
    path : str, os.PathLike or text file object

    Returns
    -------
    FacRecord

    Raises
    ------
    FacError
        Bad content (file name and line in the message), also for
        undecodable bytes.
    """
    if hasattr(path, "read"):
        name = getattr(path, "name", "<file>")
        data = path.read()
        if isinstance(data, bytes):
            data = _decode(data, name)
        return loads(data, str(name))
    name = os.fspath(path)
    with open(name, "rb") as fh:
        data = fh.read()
    return loads(_decode(data, name), str(name))


def _decode(data, name):
    try:
        return data.decode("ascii")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise FacError(f"{name}:{line}: not ASCII text") from None

