"""Inputs for the HTF/HPF and .fac readers' fuzzing: valid files, their
mutations (line, token and byte edits) and token soups.

Shared by the tests (``test_htf.py``, ``test_fac.py``) and the long fuzz run
(``bench/fuzz_formats.py``): the same generators, drawn from a numpy ``rng``.
"""
import io

import numpy as np

from shadow_maps.core import fac, htf

__all__ = ["random_soup", "HTF_TOKENS", "HTF_SEPS", "valid_htf", "mutate_htf",
           "token_text", "FAC_TOKENS", "FAC_SEPS", "valid_fac", "mutate_fac",
           "check_fac_case"]


def random_soup(rng, n_points, n_polys, sizes=(3,), n_faces=None, values="bits"):
    """A valid soup with random values; `sizes` are the polygon sizes to draw."""
    if values == "bits":
        # any finite float64: random bit patterns (subnormals, huge, -0.0 ...)
        raw = rng.integers(0, 2 ** 63, size=(2, n_points, 3), dtype=np.int64)
        raw |= rng.integers(0, 2, size=raw.shape, dtype=np.int64) << 63
        vals = raw.view(np.float64)
        vals[~np.isfinite(vals)] = -0.0
    else:
        scale = 10.0 ** rng.integers(-5, 5, (2, n_points, 3))
        vals = rng.standard_normal((2, n_points, 3)) * scale
    k = np.minimum(rng.choice(np.asarray(sizes), n_polys), n_points)
    if n_points <= 64:                      # random permutations, first k of each
        perm = np.argsort(rng.random((n_polys, n_points)), axis=1)
    else:                                   # redraw rows with repeated indices
        perm = rng.integers(0, n_points, (n_polys, int(k.max())))
        while True:
            srt = np.sort(perm, axis=1)
            dup = (srt[:, 1:] == srt[:, :-1]).any(axis=1)
            if not dup.any():
                break
            perm[dup] = rng.integers(0, n_points, (int(dup.sum()), perm.shape[1]))
    polys = [perm[i, :k[i]] for i in range(n_polys)]
    n_faces = n_faces or max(1, n_polys // 3)
    face = np.sort(np.concatenate([np.arange(min(n_faces, n_polys)),
                                   rng.integers(0, min(n_faces, n_polys),
                                                max(0, n_polys - n_faces))]))
    n_f = int(face.max()) + 1 if n_polys else 0
    return htf.PolygonSoup.from_polygons(vals[0], polys, radiosity=vals[1], poly_face=face,
                                         face_material=rng.integers(0, 50, n_f))


# -------------------------------------------------------------- HTF / HPF

HTF_TOKENS = ["0", "1", "2", "3", "7", "8", "12", "-1", "+2", "1.0", "-0.0", "0.5e-3", "1e",
           "nan", "inf", "1e999", "99999999999999999999", "0x10", "1-2", ".", "#", "# c",
           "abc", "\u00e9", "\x00", "\xff", "1.5.2", "", "00", "1_0"]
HTF_SEPS = [" ", "  ", "\t", "\n", "\r\n", "\n\n", " \n", "\x0b", "\r", "\n#x\n"]


def valid_htf(rng):
    """A small valid HTF/HPF text and whether all its polygons are triangles."""
    n_points = int(rng.integers(3, 7))
    sizes = (3,) if rng.random() < 0.6 else (3, 4, 5)
    n_polys = int(rng.integers(1, 6))
    soup = random_soup(rng, n_points, n_polys, sizes=sizes,
                       n_faces=int(rng.integers(1, n_polys + 1)),
                       values="bits" if rng.random() < 0.3 else "normal")
    text = htf.dumps(soup)
    if rng.random() < 0.3:                 # the variant without a face-count line
        lines = text.split("\n")
        del lines[1 + 2 * n_points]
        text = "\n".join(lines)
    return text.encode(), soup.is_triangles


def mutate_htf(rng, data):
    """Up to 3 line / token / byte edits of an HTF/HPF text (bytes)."""
    lines = data.split(b"\n")
    for _ in range(int(rng.integers(1, 4))):
        op = int(rng.integers(0, 9))
        i = int(rng.integers(0, len(lines)))
        if op == 0 and len(lines) > 1:
            del lines[i]
        elif op == 1:
            lines.insert(i, lines[i])
        elif op == 2:
            j = int(rng.integers(0, len(lines)))
            lines[i], lines[j] = lines[j], lines[i]
        elif op in (3, 4, 5):
            toks = lines[i].split(b" ")
            k = int(rng.integers(0, len(toks)))
            toks[k] = rng.choice(HTF_TOKENS).encode("utf-8", "surrogatepass") if op != 5 else \
                str(int(rng.integers(-3, 10))).encode()
            lines[i] = b" ".join(toks)
        elif op == 6:
            flat = b"\n".join(lines)
            lines = flat[:int(rng.integers(0, len(flat) + 1))].split(b"\n")
        elif op == 7:
            flat = b"\n".join(lines)
            k = int(rng.integers(0, len(flat) + 1))
            junk = bytes(rng.integers(0, 256, int(rng.integers(1, 4)), dtype=np.uint8))
            lines = (flat[:k] + junk + flat[k:]).split(b"\n")
        else:
            lines[i] = lines[i] + rng.choice(HTF_SEPS).encode()
    return b"\n".join(lines)


def token_text(rng, tokens, seps):
    """Up to 39 tokens drawn from ``tokens``, each followed by one of ``seps`` (str)."""
    n = int(rng.integers(0, 40))
    return "".join(str(t) + str(s) for t, s in zip(rng.choice(tokens, n),
                                                  rng.choice(seps, n)))


def _named(data, name):
    """``data`` (bytes) as a file object called ``name`` (what readers name in errors)."""
    f = io.BytesIO(data)
    f.name = name
    return f


# ------------------------------------------------------------------- .fac

FAC_TOKENS = ["0", "1", "-1", "+2", "1.0", "-0.0", "2.5e-05", "1e", "nan", "inf", "1e999",
              str(2 ** 63), str(-2 ** 63), "99999999999999999999", "0x10", "1_0", ".", "#",
              "abc", "\u00e9", "\x00", "\x1c", "\x85", "1.5.2", "", "00", "0.95", "122"]
FAC_SEPS = [" ", "  ", "\t", "\n", "\r\n", "\n\n", "\x0b", "\x0c", "\r", "\x1c", "\x85",
            "\n# c\n"]


def valid_fac(rng):
    """A small valid .fac text (random records)."""
    k = int(rng.integers(0, 5))
    rec = fac.FacRecord(index=rng.permutation(20)[:k],
                        reference=rng.normal(size=(k, 3)) * 10.0 ** rng.integers(-5, 5),
                        view_point=rng.normal(size=(k, 3)), up=rng.normal(size=(k, 3)),
                        focus=rng.random(k), resolution=rng.integers(1, 5000, k))
    return fac.dumps(rec)


def mutate_fac(rng, text):
    """Up to 3 line / token / byte edits of a .fac text."""
    lines = text.split("\n")
    for _ in range(int(rng.integers(1, 4))):
        op = int(rng.integers(0, 7))
        i = int(rng.integers(0, len(lines)))
        if op == 0 and len(lines) > 1:
            del lines[i]
        elif op == 1:
            lines.insert(i, lines[i])
        elif op in (2, 3):
            toks = lines[i].split(" ")
            toks[int(rng.integers(0, len(toks)))] = str(rng.choice(FAC_TOKENS))
            lines[i] = " ".join(toks)
        elif op == 4:
            flat = "\n".join(lines)
            lines = flat[:int(rng.integers(0, len(flat) + 1))].split("\n")
        elif op == 5:
            flat = "\n".join(lines)
            k = int(rng.integers(0, len(flat) + 1))
            junk = "".join(chr(int(c)) for c in rng.integers(0, 256, int(rng.integers(1, 4))))
            lines = (flat[:k] + junk + flat[k:]).split("\n")
        else:
            lines[i] += str(rng.choice(FAC_SEPS))
    return "\n".join(lines)


def check_fac_case(data, name="fuzz.fac"):
    """Read `data` (bytes) as a file would be; 'accepted' or 'rejected', else raise.

    Accepted records must write and read back exactly; a FacError must be one
    line, start with the name and a line number of `data` (counted at b'\\n')
    holding something that is not blank or a comment (or the non-ASCII byte).
    """
    try:
        rec = fac.read(_named(data, name))
    except fac.FacError as err:
        msg = str(err)
        assert msg.startswith(name + ":") and "\n" not in msg, msg
        line = int(msg[len(name) + 1:].split(":", 1)[0])
        lines = data.split(b"\n")
        assert 1 <= line <= len(lines), msg
        text = lines[line - 1]
        if "not ASCII" in msg:
            assert not text.isascii(), msg
        else:
            assert text.strip(b" \t\r\x0b\x0c") and not text.strip(
                b" \t\r\x0b\x0c").startswith(b"#"), msg
        return "rejected"
    back = fac.loads(fac.dumps(rec))
    for k in ("index", "reference", "view_point", "up", "focus", "resolution"):
        assert getattr(back, k).tobytes() == getattr(rec, k).tobytes(), k
    return "accepted"
