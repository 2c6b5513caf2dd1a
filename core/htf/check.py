"""The checking HTF/HPF reader: the first error of a file, naming its line.

:func:`parse_checked` returns the soup of valid bytes, or raises the
:class:`.HTFError` (line and message) that the line-by-line reference reader
(``tests/core/htf_reference.py``) raises, whatever the bytes; no other
exception escapes. It is vectorised: tokens are read in blocks, runs of lines
that pass the checks in bulk are skipped, and only a failing line goes
through the reference's own line checks (:func:`check_header`,
:func:`check_point`, :func:`check_face_header`, :func:`check_polygon`),
which raise the error. :func:`source_lines` gives the line of each record of
a valid file. Measurements: ``docs/formats.md``.
"""

from __future__ import annotations

import re
import warnings

import numpy as np

from .soup import HTFError, PolygonSoup, repeat_mask

__all__ = ["parse_checked", "source_lines", "check_header", "check_point",
           "check_face_header", "check_polygon", "want_int", "int_token", "float_token",
           "fromstring_exact", "FACE_HEADER", "SECTIONS", "TOKEN_CHUNK", "INT64_MAX",
           "WS", "NUMBER_CHARS", "COMMENT_RE"]

INT64_MAX = (1 << 63) - 1
WS = b" \t\n\r\x0b\x0c"
NUMBER_CHARS = b"0123456789+-.eE"
COMMENT_RE = re.compile(rb"#[^\n]*")
_INT_RE = re.compile(rb"[+-]?[0-9]+")
_FLOAT_RE = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


# ------------------------------------------------------------------ tokens

def fromstring_exact(region, dtype, count):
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


def float_token(tok):
    """float of a token, or None unless it is a finite decimal number."""
    if not _FLOAT_RE.fullmatch(tok):
        return None
    v = float(tok)
    return v if np.isfinite(v) else None


def int_token(tok):
    """int of a token, or None unless it is an integer that fits int64."""
    if not _INT_RE.fullmatch(tok):
        return None
    digits = tok.lstrip(b"+-").lstrip(b"0") or b"0"
    if len(digits) > 19:
        return None
    v = -int(digits) if tok.startswith(b"-") else int(digits)   # no 4300-digit limit
    return v if -INT64_MAX - 1 <= v <= INT64_MAX else None


# ------------------------------------------------------------- line checks

def _show(tok):
    text = tok.decode("utf-8", "backslashreplace")
    if len(text) > 24:
        text = text[:21] + "..."
    return repr(text)


FACE_HEADER = "face header '<polygons in face> <material index>'"
SECTIONS = (("coordinates 'x y z'", "coordinates"),
             ("radiosity values 'r g b'", "radiosity"))


def want_int(filename, line, tok, what, where=""):
    """Non-negative int of a token, or HTFError naming `line`."""
    v = int_token(tok)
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


def check_header(filename, line, toks):
    """(P, M) of the header line's tokens."""
    if len(toks) != 2:
        raise HTFError(filename, line, f"expected header '<npoints> <npolygons>', "
                                       f"got {len(toks)} values")
    return (want_int(filename, line, toks[0], "point count"),
            want_int(filename, line, toks[1], "polygon count"))


def check_point(filename, line, toks, section, k):
    """The 3 floats of point k's line in `section` (0: coordinates, 1: radiosity)."""
    label, what = SECTIONS[section]
    if len(toks) != 3:
        raise HTFError(filename, line, f"expected 3 {label} for point {k}, "
                                       f"got {len(toks)}")
    return [_want_float(filename, line, t, f"{what} of point {k}") for t in toks]


def check_face_header(filename, line, toks, face, read, m):
    """(polygon count, material) of face `face`'s header; `read` polygons so far."""
    if len(toks) != 2:
        raise HTFError(filename, line, f"expected {FACE_HEADER}, got {len(toks)} values")
    count = want_int(filename, line, toks[0], "polygon count", f" for face {face}")
    mat = want_int(filename, line, toks[1], "material index", f" for face {face}")
    if count == 0:
        raise HTFError(filename, line, f"face {face} has 0 polygons; a face needs at least 1")
    if count > m - read:
        raise HTFError(filename, line, f"face {face} declares {count} polygons but only "
                                       f"{m - read} of the declared {m} remain")
    return count, mat


def check_polygon(filename, line, toks, read, p, tri):
    """Vertex indices (list of int) of polygon `read`."""
    if tri and len(toks) != 3:
        raise HTFError(filename, line, f"expected 3 vertex indices, got {len(toks)}")
    if len(toks) < 3:
        raise HTFError(filename, line, f"expected at least 3 vertex indices, "
                                       f"got {len(toks)}")
    poly = []
    seen = set()
    for t in toks:
        v = int(t) if t.isdigit() and len(t) < 19 else int_token(t)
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


# ---------------------------------------------------------- the reader

_IS_WS = np.zeros(256, dtype=bool)
_IS_WS[list(WS)] = True
_DIGITS = b"0123456789"
_PRINTABLE = bytes(range(33, 256))
TOKEN_CHUNK = 1 << 15    # tokens per vectorised block


def _token_values(data, starts, ends, t0, t1, as_float):
    """Values of tokens t0 .. t1-1 and whether each is a valid number.

    Blocks of TOKEN_CHUNK tokens are read by ``np.fromstring``; a block it
    does not fully accept is read token by token (``float_token`` /
    ``int_token``), so an odd token costs one block, not the file.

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
    allowed = WS + (NUMBER_CHARS if as_float else _DIGITS)
    parse_token = float_token if as_float else int_token
    for c0 in range(t0, t1, TOKEN_CHUNK):
        c1 = min(t1, c0 + TOKEN_CHUNK)
        region = data[starts[c0]:ends[c1 - 1]]
        got = None
        if not region.translate(None, allowed):
            got = fromstring_exact(region, dtype, c1 - c0)
            if got is not None and (not np.isfinite(got).all() if as_float
                                    else got.max() >= INT64_MAX):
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


def _positions(mask, small):
    """``np.flatnonzero(mask)``, as int32 when ``small``."""
    out = np.flatnonzero(mask)
    del mask
    return out.astype(np.int32) if small else out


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
    data = COMMENT_RE.sub(b"", raw) if b"#" in raw else raw
    buf = np.frombuffer(data, dtype=np.uint8)
    # token bytes: not blanks (bytes.split); other control bytes are token bytes too
    tokch = np.zeros(buf.size + 2, dtype=bool)          # blank-padded: no concatenation
    if data.translate(None, WS + _PRINTABLE):
        np.logical_not(_IS_WS[buf], out=tokch[1:-1])
    else:
        np.greater(buf, 32, out=tokch[1:-1])
    small = buf.size < 2**31 - 1                        # int32 offsets: half the memory
    starts = _positions(np.greater(tokch[1:], tokch[:-1]), small)   # blank -> token
    ends = _positions(np.less(tokch[1:], tokch[:-1]), small)        # token -> blank
    del tokch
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


class _Tokens:
    """The tokens of one line, made as they are read: a line of 10^7 tokens costs
    nothing until a check reads them (its count alone refuses a point line)."""

    __slots__ = ("data", "starts", "ends", "t", "n")

    def __init__(self, data, starts, ends, t, n):
        self.data, self.starts, self.ends, self.t, self.n = data, starts, ends, t, n

    def __len__(self):
        return self.n

    def __getitem__(self, k):
        if not -self.n <= k < self.n:
            raise IndexError(k)
        k = self.t + (k % self.n)
        return self.data[int(self.starts[k]):int(self.ends[k])]

    def __iter__(self):
        for k in range(self.t, self.t + self.n, 4096):
            stop = min(k + 4096, self.t + self.n)
            for a, b in zip(self.starts[k:stop].tolist(), self.ends[k:stop].tolist()):
                yield self.data[a:b]


def parse_checked(raw, filename, tri):
    """The reference reader's result and errors, vectorised where the input is clean.

    Tokens are read in blocks (:func:`_token_values`); the reference's walk
    over the file (header, 2P point lines, face headers, polygons) then jumps
    over every run of lines known to be valid and runs the reference's own
    line checks only on the lines that are not, so an error on the last line
    of a large file, or one token the vectorised path declines, costs about
    one block.

    Parameters
    ----------
    raw : bytes
        The file's content, without a UTF-8 byte order mark.
    filename : str
        Name used in error messages.
    tri : bool
        Every polygon must be a triangle (HTF).

    Returns
    -------
    PolygonSoup

    Raises
    ------
    HTFError
        Exactly as the reference reader (``tests/core/htf_reference.py``).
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
            return int(sig_line[g]), _Tokens(data, starts, ends, t, int(sig_count[g]))
        if poison is not None:
            raise poison
        return None

    def eof(expected):
        return HTFError(filename, n_lines + 1, f"unexpected end of file: expected {expected}")

    header = get(0)
    if header is None:
        raise HTFError(filename, 1, "empty file: expected header '<npoints> <npolygons>'")
    p, m = check_header(filename, *header)

    # Point lines: non-blank lines 1 .. 2P.
    n_pt = min(2 * p, nsig - 1)
    t0 = int(first[1]) if n_pt else 0
    t1 = int(first[1 + n_pt]) if 1 + n_pt < nsig else starts.size
    cnt = sig_count[1:1 + n_pt]
    # values only up to the first point line without 3 tokens (the walk stops there):
    # a line of 10^7 tokens costs no 10^7 floats
    wrong = np.flatnonzero(cnt != 3)
    stop = int(wrong[0]) if wrong.size else n_pt
    t_end = int(first[1 + stop]) if stop < n_pt else (t1 if n_pt else t0)
    fvals, fok = _token_values(data, starts, ends, t0, t_end, True)
    bad_cum = np.concatenate(([0], np.cumsum(~fok)))
    loc = first[1:1 + n_pt] - t0
    pt_clean = np.zeros(n_pt, dtype=bool)
    pt_clean[:stop] = bad_cum[loc[:stop] + 3] == bad_cum[loc[:stop]]
    pt_next = _next_bad(pt_clean)
    for section, (label, _) in enumerate(SECTIONS):
        k = 0
        while k < p:
            q = section * p + k                      # point line q is non-blank line q + 1
            if q >= n_pt:
                get(q + 1)                           # the poison, if any
                raise eof(f"{label} of point {k} ({k} of {p} read)")
            if pt_clean[q]:
                k += min(p - k, int(pt_next[q]) - q)
                continue
            vals = check_point(filename, *get(q + 1), section, k)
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
        n_faces_decl = want_int(filename, count_line, got[1][0], "face count")
        g += 1
    elif got is not None and len(got[1]) != 2 and m > 0:
        raise HTFError(filename, got[0], f"expected face count '<nfaces>' or "
                                         f"{FACE_HEADER}, got {len(got[1])} values")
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
        p_clean[cand[repeat_mask(offs, ivals[tok], p)]] = False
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
            raise eof(f"{FACE_HEADER} ({read} of {m} polygons read)")
        c, _ = check_face_header(filename, *got, face, read, m)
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
            poly = check_polygon(filename, *got, read, p, tri)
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
    return PolygonSoup(points.copy(), radiosity.copy(), offsets, ivals[tok].copy(),
                      poly_face, mat.copy())


# ------------------------------------------------------------------ writing
