"""The report's HTF/HPF scene files: reading, writing, errors, fuzzing."""
import collections
import pathlib
import pickle
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import htf_reference
from format_mutations import (HTF_SEPS, HTF_TOKENS, mutate_htf, random_soup, token_text,
                              valid_htf)
from shadow_maps.core import htf
from shadow_maps.core.htf import check as htf_check, float_format, read as htf_read

CUBE = pathlib.Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cube.htf"


@pytest.fixture(scope="module")
def cube_text():
    assert CUBE.is_file(), f"the report's cube is missing: {CUBE}"
    return CUBE.read_text()


@pytest.fixture(scope="module")
def cube(cube_text):
    return htf.loads(cube_text, "cube.htf")


# ------------------------------------------------------------------ the cube

def test_cube_reads_as_in_the_report(cube):
    assert (cube.n_points, cube.n_polygons, cube.n_faces) == (8, 12, 6)
    assert cube.is_triangles and cube.triangles().shape == (12, 3)
    assert np.bincount(cube.poly_face).tolist() == [2, 2, 2, 2, 2, 2]
    assert cube.face_material.tolist() == [1, 2, 3, 4, 5, 6]
    assert set(np.abs(cube.points).ravel().tolist()) == {1.0}
    assert not cube.radiosity.any()
    assert cube.triangles()[0].tolist() == [0, 5, 1]
    # Winding as stored: clockwise seen from outside, normals point inwards.
    p, t = cube.points, cube.triangles()
    normal = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    assert np.all(np.einsum("ij,ij->i", normal, p[t].mean(axis=1)) < 0)
    for name, arr, dtype in [("points", cube.points, np.float64),
                             ("radiosity", cube.radiosity, np.float64),
                             ("poly_offsets", cube.poly_offsets, np.int64),
                             ("poly_indices", cube.poly_indices, np.int64),
                             ("poly_face", cube.poly_face, np.int64),
                             ("face_material", cube.face_material, np.int64)]:
        assert arr.dtype == dtype, name


def test_cube_is_written_back_byte_for_byte(cube, cube_text):
    assert htf.dumps(cube) == cube_text
    assert htf.load(CUBE).equals(cube)


def _variants(text):
    lines = text.splitlines()
    no_count = [l for i, l in enumerate(lines) if i != 17]      # the "6" line
    assert lines[17] == "6"
    yield "no face-count line", "\n".join(no_count) + "\n"
    yield "CRLF", text.replace("\n", "\r\n")
    yield "blank lines", "\n\n".join(lines) + "\n\n\n"
    yield "whitespace-only lines", "\n \t \n".join(lines)
    yield "comments", ("# the report's cube\n"
                       + "\n".join(l + "   # line %d" % i for i, l in enumerate(lines))
                       + "\n#end")
    yield "tabs and runs of blanks", "\n".join("\t " + "\t\t  ".join(l.split()) + " \t"
                                               for l in lines)
    yield "vertical tab, form feed", "\n".join("\x0b".join(l.split()) + "\x0c" for l in lines)
    yield "no final newline", text.rstrip("\n")
    yield "byte order mark", "\ufeff" + text
    yield "everything", "\r\n\r\n".join("  " + "\t".join(l.split()) + " #c\u00e9"
                                        for l in no_count)


def test_variants_parse_identically(cube, cube_text):
    seen = 0
    for name, text in _variants(cube_text):
        for data in (text, text.encode("utf-8")):
            soup = htf.loads(data, "cube.htf")
            assert soup.equals(cube), name
            raw = data if isinstance(data, bytes) else data.encode("utf-8")
            raw = raw[3:] if raw.startswith(b"\xef\xbb\xbf") else raw
            assert htf_reference.parse_reference(raw, "cube.htf", True).equals(cube), name
            assert htf_read.parse_fast(raw, True) is not None, name   # no fallback needed
            seen += 1
    assert seen == 20


# ------------------------------------------------------------- round trips

@pytest.mark.parametrize("seed", range(6))
def test_round_trip_triangles_exact(seed):
    rng = np.random.default_rng(seed)
    soup = random_soup(rng, 200, 300, values="bits" if seed % 2 else "normal")
    text = htf.dumps(soup)
    assert text.splitlines()[0] == "200 300"
    back = htf.loads(text, "r.htf")
    assert back.equals(soup)          # every float64 bit, -0.0 included
    assert htf_reference.parse_reference(text.encode(), "r.htf", True).equals(soup)


@pytest.mark.parametrize("seed", range(4))
def test_round_trip_polygons_mixed_sizes(seed, tmp_path):
    rng = np.random.default_rng(100 + seed)
    soup = random_soup(rng, 60, 120, sizes=(3, 4, 5, 6, 9, 17))
    assert not soup.is_triangles
    assert len(set(soup.polygon_sizes().tolist())) > 3
    path = tmp_path / "mixed.hpf"
    htf.dump(soup, path)
    assert htf.load(path).equals(soup)
    assert htf.loads(htf.dumps(soup), "mixed.hpf").equals(soup)
    with pytest.raises(htf.HTFError, match="expected 3 vertex indices"):
        htf.loads(path.read_bytes(), "mixed.htf")      # .htf holds triangles only


def test_float_text_is_pythons_repr():
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2 ** 64, size=150_000, dtype=np.uint64).view(np.float64)
    special = [0.0, -0.0, 0.1, 1e16, 1e15, 9999999999999998.0, 1e-5, 1e-4, 1e22, 1e23,
               5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 1e-200, 1e200,
               9007199254740993.0, 0.30000000000000004, 2.0 ** -1022, 123456789012345678.0]
    values = np.concatenate([bits[np.isfinite(bits)], rng.random(50_000),
                             np.round(rng.standard_normal(50_000) * 100, 3),
                             10.0 ** np.arange(-300, 300),
                             np.nextafter(10.0 ** np.arange(-300, 300), 0),
                             2.0 ** np.arange(-1070, 1020), np.array(special)])
    text = float_format.format_floats(values, np.full(values.size, 32, np.uint8)).decode()
    words = text.split(" ")[:-1]
    mismatches = sum(a != repr(b) for a, b in zip(words, values.tolist()))
    assert len(words) == values.size and mismatches == 0
    # whole chunks of +0.0 take a shortcut; -0.0 must not
    zeros = np.zeros(200_000)
    zeros[150_000] = -0.0
    words = float_format.format_floats(zeros, np.full(zeros.size, 10, np.uint8)).decode().split()
    assert words == ["0.0"] * 150_000 + ["-0.0"] + ["0.0"] * 49_999


def test_int_text():
    rng = np.random.default_rng(8)
    for top in (1, 10, 1000, 10 ** 6, 10 ** 12, 2 ** 63 - 1):
        v = rng.integers(0, top, 5000, endpoint=True)
        v[:2] = (0, top)
        sep = rng.choice(np.array([32, 10], np.uint8), v.size)
        expected = "".join("%d%s" % (a, chr(c)) for a, c in zip(v.tolist(), sep.tolist()))
        assert float_format.format_ints(v, sep).decode() == expected


def test_writer_format_choice_and_grouping(tmp_path, cube):
    assert htf.dumps(cube, fmt="hpf") == htf.dumps(cube)    # same grammar
    quads = htf.PolygonSoup.from_polygons(
        cube.points, [[0, 1, 2, 3], [4, 7, 6, 5]], poly_face=[1, 0], face_material=[3, 4])
    text = htf.dumps(quads)                                 # default: hpf
    assert text.splitlines()[-5:] == ["2", "1 3", "4 7 6 5", "1 4", "0 1 2 3"]
    back = htf.loads(text, "q.hpf")
    assert back.poly_face.tolist() == [0, 1] and back.face_material.tolist() == [3, 4]
    with pytest.raises(htf.HTFError, match="polygon 0 has 4 vertices"):
        htf.dumps(quads, fmt="htf")
    with pytest.raises(htf.HTFError):
        htf.dump(quads, tmp_path / "q.htf")
    assert not (tmp_path / "q.htf").exists()
    empty_face = htf.PolygonSoup.from_triangles(cube.points, [[0, 1, 2]], poly_face=[1],
                                                face_material=[1, 2])
    with pytest.raises(htf.HTFError, match="face 0 has no polygons"):
        htf.dumps(empty_face)
    bad = htf.PolygonSoup.from_triangles(cube.points, [[0, 1, 1]])
    with pytest.raises(htf.HTFError, match="repeats a vertex"):
        htf.dumps(bad)
    nan = htf.PolygonSoup.from_triangles(np.full((3, 3), np.nan), [[0, 1, 2]])
    with pytest.raises(ValueError, match="NaN"):
        nan.validate()


def test_empty_scene():
    soup = htf.loads("0 0\n")
    assert (soup.n_points, soup.n_polygons, soup.n_faces) == (0, 0, 0)
    assert soup.points.shape == (0, 3) and soup.is_triangles
    assert htf.dumps(soup) == "0 0\n0\n"
    assert htf.loads("0 0\n0\n").equals(soup)
    points_only = htf.loads("1 0\n1 2 3\n0 0 0\n")
    assert points_only.points.tolist() == [[1.0, 2.0, 3.0]]


def test_soup_helpers(cube):
    assert cube.polygon_sizes().tolist() == [3] * 12
    quad = htf.PolygonSoup.from_polygons(cube.points, [[0, 1, 2, 3]])
    assert not quad.is_triangles and quad.n_faces == 1
    with pytest.raises(ValueError):
        quad.triangles()
    with pytest.raises(ValueError, match="shape"):
        htf.PolygonSoup.from_triangles(np.zeros((3, 4)), [[0, 1, 2]])
    assert not cube.equals(quad) and cube.equals(htf.loads(htf.dumps(cube)))


# ------------------------------------------------------------------ errors

def _cube_lines():
    return CUBE.read_text().split("\n")


def _edit(lineno, new):
    lines = _cube_lines()
    lines[lineno - 1] = new
    return "\n".join(lines)


def _cut(n_lines):
    return "\n".join(_cube_lines()[:n_lines]) + "\n"


BAD = [
    # (label, content, line, part of the message)
    ("empty", "", 1, "empty file"),
    ("only comments", "# nothing\n\n  # here\n", 1, "empty file"),
    ("header one value", _edit(1, "8"), 1, "expected header"),
    ("header three values", _edit(1, "8 12 6"), 1, "got 3 values"),
    ("header not a number", _edit(1, "8 x"), 1, "invalid polygon count 'x'"),
    ("header float", _edit(1, "8.0 12"), 1, "invalid point count '8.0'"),
    ("negative point count", _edit(1, "-8 12"), 1, "negative point count -8"),
    ("negative polygon count", _edit(1, "8 -12"), 1, "negative polygon count"),
    ("truncated in points", _cut(5), 6, "unexpected end of file"),
    ("two coordinates", _edit(4, "1.0 1.0"), 4, "expected 3 coordinates"),
    ("four coordinates", _edit(4, "1.0 1.0 1.0 1.0"), 4, "got 4"),
    ("garbage coordinate", _edit(5, "-1.0 abc 1.0"), 5, "invalid number 'abc'"),
    ("nan", _edit(5, "nan 1.0 1.0"), 5, "invalid number 'nan'"),
    ("inf", _edit(6, "1.0 -inf 1.0"), 6, "invalid number '-inf'"),
    ("overflow", _edit(7, "1.0 1e999 1.0"), 7, "out of range"),
    ("two numbers glued", _edit(7, "1.0 1-2 1.0"), 7, "invalid number '1-2'"),
    ("hex float", _edit(7, "1.0 0x1p3 1.0"), 7, "invalid number"),
    ("underscore", _edit(8, "1_0 1.0 1.0"), 8, "invalid number '1_0'"),
    ("radiosity short", _edit(12, "0.0 0.0"), 12, "expected 3 radiosity values"),
    ("radiosity garbage", _edit(17, "0.0 0.0 0.0.0"), 17, "invalid number '0.0.0'"),
    ("bad face count", _edit(18, "six"), 18, "invalid face count"),
    ("negative face count", _edit(18, "-6"), 18, "negative face count"),
    ("face count mismatch", _edit(18, "7"), 18, "declares 7 faces but the file has 6"),
    ("face line of 3 values", _edit(18, "6 1 1"), 18, "expected face count"),
    ("face header 3 values", _edit(22, "2 2 2"), 22, "expected face header"),
    ("face header negative count", _edit(19, "-2 1"), 19, "negative polygon count"),
    ("face header zero polygons", _edit(19, "0 1"), 19, "has 0 polygons"),
    ("face header past total", _edit(19, "13 1"), 19, "only 12 of the declared 12 remain"),
    ("face header past total later", _edit(34, "3 6"), 34, "only 2 of the declared 12"),
    ("negative material", _edit(19, "2 -1"), 19, "negative material index"),
    ("material not integer", _edit(19, "2 1.5"), 19, "invalid material index"),
    ("two indices", _edit(20, "0 5"), 20, "expected 3 vertex indices, got 2"),
    ("four indices in htf", _edit(21, "0 4 5 6"), 21, "expected 3 vertex indices, got 4"),
    ("index out of range", _edit(20, "0 5 8"), 20, "vertex index 8 of polygon 0 out of range"),
    ("negative index", _edit(20, "0 -5 1"), 20, "vertex index -5"),
    ("repeated index", _edit(20, "0 5 0"), 20, "degenerate polygon 0"),
    ("float index", _edit(23, "2 6.0 7"), 23, "invalid vertex index '6.0'"),
    ("huge index", _edit(23, "2 99999999999999999999999 7"), 23, "out of range"),
    ("header where polygon expected", _edit(19, "3 1"), 22, "expected 3 vertex indices, got 2"),
    ("truncated in faces", _cut(30), 31, "unexpected end of file"),
    ("truncated mid-line", CUBE.read_text()[:-4], 36, "expected 3 vertex indices, got 1"),
    ("trailing data", CUBE.read_text() + "1 2 3\n", 37, "extra data after the last polygon"),
    ("trailing face", CUBE.read_text() + "\n1 7\n0 1 2\n", 38, "extra data"),
    ("binary garbage", _edit(9, "\x00\x01\x02 1.0 1.0"), 9, "invalid number"),
    ("control character", _edit(30, "0 1\x1c 2"), 30, "invalid vertex index"),
    ("undecodable byte", _edit(26, "0 3 \xff7").encode("latin-1"), 26,
     "invalid UTF-8 byte 0xff"),
    ("undecodable in comment", _edit(25, "2 3 # \xff").encode("latin-1"), 25,
     "invalid UTF-8"),
    ("non-ascii token", _edit(3, "1.0 1.0 1,0\u00e9"), 3, "invalid number"),
    ("lone surrogate", _edit(5, "1.0 \ud800 1.0"), 5, "invalid UTF-8 byte 0xed"),
    ("old Mac line ends", CUBE.read_text().replace("\n", "\r"), 1, "expected header"),
]


@pytest.mark.parametrize("label,content,line,message", BAD, ids=[b[0] for b in BAD])
def test_bad_input_names_the_line(label, content, line, message):
    with pytest.raises(htf.HTFError) as info:
        htf.loads(content, "cube.htf")
    err = info.value
    assert isinstance(err, ValueError)
    assert (err.filename, err.line) == ("cube.htf", line), str(err)
    assert message in err.message, str(err)
    assert str(err) == f"cube.htf:{line}: {err.message}"


def test_report_style_message_and_pickling():
    with pytest.raises(htf.HTFError) as info:
        htf.loads(_edit(20, "0 5"), "cube.htf")
    assert str(info.value) == "cube.htf:20: expected 3 vertex indices, got 2"
    copy = pickle.loads(pickle.dumps(info.value))
    assert (copy.filename, copy.line, copy.message, str(copy)) == (
        "cube.htf", 20, "expected 3 vertex indices, got 2", str(info.value))
    assert str(htf.HTFError("x.htf", None, "oops")) == "x.htf: oops"


def test_format_from_name_and_argument(tmp_path):
    text = "4 1\n" + "0 0 0\n1 0 0\n1 1 0\n0 1 0\n" + "0 0 0\n" * 4 + "1 0\n0 1 2 3\n"
    assert htf.loads(text).polygon_sizes().tolist() == [4]            # "<string>": any
    assert htf.loads(text, "quad.hpf").n_polygons == 1
    with pytest.raises(htf.HTFError, match="quad.htf:11: expected 3 vertex indices, got 4"):
        htf.loads(text, "quad.htf")
    with pytest.raises(htf.HTFError, match="got 4"):
        htf.loads(text, "quad.txt", fmt="htf")
    path = tmp_path / "quad.htf"
    path.write_text(text)
    with pytest.raises(htf.HTFError) as info:
        htf.load(path)
    assert info.value.filename == str(path) and info.value.line == 11
    assert htf.load(path, fmt="hpf").n_polygons == 1
    with pytest.raises(htf.HTFError, match="at least 3 vertex indices, got 2"):
        htf.loads(text.replace("0 1 2 3", "0 1"), "quad.hpf")
    with pytest.raises(OSError):
        htf.load(tmp_path / "missing.htf")


def test_large_valid_file_takes_the_vectorised_path():
    rng = np.random.default_rng(3)
    soup = random_soup(rng, 3000, 20000, n_faces=50)
    raw = htf.dumps(soup).encode().replace(b"\n", b" # c\r\n")
    fast = htf_read.parse_fast(raw, True)
    assert fast is not None and fast.equals(soup)


# ------------------------------------------------------------------ fuzzing

@st.composite
def fuzz_inputs(draw):
    kind = draw(st.sampled_from(["bytes", "tokens", "mutant", "mutant", "mutant", "valid"]))
    tri = draw(st.booleans())
    if kind == "bytes":
        return draw(st.binary(max_size=120)), tri
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    if kind == "tokens":
        text = token_text(rng, HTF_TOKENS, HTF_SEPS)
        if rng.random() < 0.5:
            text = str(rng.choice(["3 1\n", "4 2\n", "0 0\n", "1 0\n"])) + text
        return text.encode("utf-8", "surrogatepass"), tri
    data, all_tri = valid_htf(rng)
    if kind == "valid":
        return data, all_tri
    return mutate_htf(rng, data), tri


@pytest.mark.slow
def test_fuzz_only_htferror_escapes(record_property, capsys):
    counts = collections.Counter()

    @settings(max_examples=10_000, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(fuzz_inputs())
    def run(case):
        data, tri = case
        name = "fuzz.htf" if tri else "fuzz.hpf"
        counts["inputs"] += 1
        try:
            fast = htf_read.parse_fast(data[3:] if data.startswith(b"\xef\xbb\xbf") else data, tri)
        except Exception:
            counts["fast path raised"] += 1
            raise
        try:
            soup = htf.loads(data, name)
        except htf.HTFError as err:
            counts["rejected"] += 1
            assert fast is None
            assert err.filename == name and str(err).startswith(name + ":")
            assert err.line is None or 1 <= err.line <= data.count(b"\n") + 2
            return
        except Exception:
            counts["other exceptions"] += 1
            raise
        counts["parsed"] += 1
        if fast is not None:
            counts["parsed by the vectorised path"] += 1
            assert fast.equals(soup)
        assert htf.loads(htf.dumps(soup), name).equals(soup)

    run()
    summary = (f"htf fuzz: {counts['inputs']} inputs, {counts['rejected']} rejected with "
               f"HTFError, {counts['parsed']} parsed "
               f"({counts['parsed by the vectorised path']} by the vectorised path), "
               f"{counts['other exceptions'] + counts['fast path raised']} other exceptions")
    record_property("htf_fuzz", summary)
    with capsys.disabled():
        print("\n" + summary, file=sys.stderr)
    assert counts["other exceptions"] == 0 and counts["fast path raised"] == 0
    assert counts["inputs"] >= 10_000
    assert counts["rejected"] > 1000 and counts["parsed"] > 1000


def _outcome(parse, data, tri):
    try:
        return parse(data, "fuzz.htf", tri)
    except htf.HTFError as err:
        return (err.line, err.message)


def test_fuzz_local_fallback_matches_the_reference(monkeypatch):
    """The fallback reader gives the reference's soup or its exact error (line, message).

    Blocks of 3 tokens make every file cross block edges.
    """
    monkeypatch.setattr(htf_check, "TOKEN_CHUNK", 3)
    counts = collections.Counter()

    @settings(max_examples=3000, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(fuzz_inputs())
    def run(case):
        data, tri = case
        data = data[3:] if data.startswith(b"\xef\xbb\xbf") else data
        ref, got = _outcome(htf_reference.parse_reference, data, tri), _outcome(htf_check.parse_checked, data, tri)
        if isinstance(ref, tuple) or isinstance(got, tuple):
            assert got == ref
            counts["rejected"] += 1
        else:
            assert got.equals(ref)
            counts["accepted"] += 1

    run()
    assert counts["rejected"] > 500 and counts["accepted"] > 300


def test_error_at_the_end_of_a_large_file_and_odd_tokens():
    """Issue 17 item 6: one odd token no longer sends the whole file line by line."""
    rng = np.random.default_rng(8)
    soup = random_soup(rng, 3000, 60000, n_faces=40, values="normal")
    text = htf.dumps(soup).encode()
    body, last = text[:-1].rsplit(b"\n", 1)
    n = text.count(b"\n")
    a, b, c = last.split()
    with pytest.raises(htf.HTFError) as info:
        htf.loads(body + b"\n%s %s 3000\n" % (a, b), "big.htf")
    assert (info.value.line, info.value.message) == (
        n, "vertex index 3000 of polygon 59999 out of range [0, 3000)")
    plus = body + b"\n%s +%s %s\n" % (a, b, c)          # valid, off the vectorised path
    assert htf_read.parse_fast(plus, True) is None
    assert htf.loads(plus, "big.htf").equals(soup)
    lines = text.split(b"\n")
    lines[2] = b" ".join(t if t.startswith(b"-") else b"+" + t for t in lines[2].split())
    assert htf.loads(b"\n".join(lines), "big.htf").equals(soup)


@pytest.mark.parametrize("sep", ["\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x85", "\r",
                                 "\u2028"])
def test_lines_are_counted_at_newlines_only(sep, cube_text):
    """As in .fac files: only LF ends a line (VT, FF, CR are blanks, the rest token bytes)."""
    text = "# a" + sep + "b\n" + cube_text.replace("0 5 1\n", "0 5 9\n", 1)
    with pytest.raises(htf.HTFError) as info:
        htf.loads(text, "cube.htf")
    assert info.value.line == 21, str(info.value)


def test_source_lines(cube_text):
    text = "# comment\n" + cube_text.replace("\n6\n", "\n\n6\n", 1)
    lines = htf.source_lines(text)
    assert lines["header"] == 2
    assert lines["point"].tolist() == list(range(3, 11))
    assert lines["radiosity"].tolist() == list(range(11, 19))
    assert lines["face"].tolist() == [21, 24, 27, 30, 33, 36]
    assert lines["polygon"].tolist() == [22, 23, 25, 26, 28, 29, 31, 32, 34, 35, 37, 38]
    no_count = htf.source_lines(cube_text.replace("\n6\n", "\n", 1))
    assert no_count["face"].tolist()[:2] == [18, 21]
