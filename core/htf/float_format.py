"""Decimal text of float64 and integer arrays, vectorised with numpy.

:func:`format_floats` writes each float exactly as Python's ``repr`` does
(the shortest text that reads back to the same float64), :func:`format_ints`
writes non-negative integers; each number is followed by a given separator
byte. Used by the HTF/HPF writer (:mod:`.write`); the method (double-double
digits, ``repr`` for the hard cases) is described in ``docs/formats.md``.
"""

from __future__ import annotations

import functools
from fractions import Fraction

import numpy as np

__all__ = ["format_floats", "format_ints"]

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


def format_floats(x, sep):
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
    """`format_floats` for at most _CHUNK numbers.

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


def format_ints(v, sep):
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
