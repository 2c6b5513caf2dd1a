"""The .fac format: reading the report's example, round trips, errors, fuzzing."""
import collections
import io
import pathlib
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from format_mutations import FAC_SEPS, FAC_TOKENS, check_fac_case, mutate_fac, token_text, valid_fac
from shadow_maps.core import cluster, fac, htf, views

DATA = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data"


def cube_views():
    s = htf.load(DATA / "cube.htf")
    r = cluster.cluster_polygons(s.points, s.poly_offsets, s.poly_indices, 10, 1e-6)
    return views.compute_views(s.points, s.poly_offsets, s.poly_indices, r.face,
                               2 / 121, winding="auto")


def test_reads_the_report_example():
    rec = fac.read(DATA / "cube.fac")
    assert len(rec) == 6
    np.testing.assert_array_equal(rec.index, np.arange(6))
    np.testing.assert_array_equal(rec.reference[2], [0, -1, 0])
    np.testing.assert_array_equal(rec.view_point[3], [0, 0, 3])
    np.testing.assert_array_equal(rec.up[5], [0, 0, 1])
    assert np.signbit(rec.up[5, 0])                  # "-0.0" is kept
    assert np.all(rec.focus == 0.95) and np.all(rec.resolution == 122)


def test_writing_the_cube_reproduces_cube_fac_values(tmp_path):
    path = tmp_path / "cube.fac"
    fac.write(path, cube_views())
    ours = fac.read(path)
    ref = fac.read(DATA / "cube.fac")
    for k in ("index", "reference", "view_point", "up", "focus", "resolution"):
        assert np.all(getattr(ours, k) == getattr(ref, k)), k
    # the text differs at most in the signs of zeros
    a = path.read_text().replace("-0.0", "0.0")
    b = (DATA / "cube.fac").read_text().replace("-0.0", "0.0")
    assert a.split() == b.split()


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(5)
    K = 50
    rec = fac.FacRecord(index=rng.permutation(200)[:K],
                        reference=rng.normal(size=(K, 3)) * 1e3,
                        view_point=rng.normal(size=(K, 3)) / 7,
                        up=rng.normal(size=(K, 3)),
                        focus=rng.random(K), resolution=rng.integers(1, 5000, K))
    rec.reference[0] = [-0.0, 1e-300, 5e300]
    buf = io.StringIO()
    fac.write(buf, rec)
    back = fac.loads(buf.getvalue())
    for k in ("index", "reference", "view_point", "up", "focus", "resolution"):
        np.testing.assert_array_equal(getattr(back, k), getattr(rec, k))
    assert np.signbit(back.reference[0, 0])
    fac.write(tmp_path / "x.fac", back)
    again = fac.read(tmp_path / "x.fac")
    np.testing.assert_array_equal(again.view_point, rec.view_point)
    with open(tmp_path / "x.fac") as fh:                 # file objects too
        assert len(fac.read(fh)) == K


def test_views_round_trip_and_face_ids():
    v = cube_views()
    text = fac.dumps(v, face_ids=np.arange(6) + 10)
    rec = fac.loads(text)
    np.testing.assert_array_equal(rec.index, np.arange(6) + 10)
    np.testing.assert_array_equal(rec.reference, v.centre)
    np.testing.assert_array_equal(rec.resolution, v.resolution.max(axis=1))
    assert text.count("\n") == 6 and len(text.splitlines()[0].split()) == 12


def test_blank_and_comment_lines_are_skipped():
    rec = fac.loads("# a comment\n\n0 0 0 0 0 0 2 0 1 0 0.95 10\n   \n")
    assert len(rec) == 1 and rec.resolution[0] == 10
    assert len(fac.loads("")) == 0


@pytest.mark.parametrize("line,msg", [
    ("0 0 0 0 0 0 2 0 1 0 0.95", "expected 12 fields"),
    ("0 0 0 0 0 0 2 0 1 0 0.95 12 2", "expected 12 fields"),
    ("x 0 0 0 0 0 2 0 1 0 0.95 10", "face index must be an integer"),
    ("0 0 0 zero 0 0 2 0 1 0 0.95 10", "rz must be a number"),
    ("0 0 0 0 0 0 2 0 nan 0 0.95 10", "uy must be finite"),
    ("0 0 0 0 0 0 2 0 1 0 0.95 12.5", "resolution must be an integer"),
    ("0 0 0 0 0 0 2 0 1 0 0.95 0", "resolution must be >= 1"),
    ("-1 0 0 0 0 0 2 0 1 0 0.95 3", "face index must be >= 0"),
])
def test_bad_lines_name_file_and_line(tmp_path, line, msg):
    p = tmp_path / "bad.fac"
    p.write_text("0 0 0 0 0 0 2 0 1 0 0.95 10\n".replace("0 0 0 0", "5 0 0 0", 1)
                 + "\n" + line + "\n")
    with pytest.raises(fac.FacError) as e:
        fac.read(p)
    assert str(e.value).startswith(f"{p}:3: ")
    assert msg in str(e.value)
    assert isinstance(e.value, ValueError)


def test_repeated_face_and_binary_garbage(tmp_path):
    with pytest.raises(fac.FacError, match=r"<string>:2: face 0 repeated \(first on line 1\)"):
        fac.loads("0 0 0 0 0 0 2 0 1 0 0.95 10\n0 0 0 0 0 0 2 0 1 0 0.95 10\n")
    p = tmp_path / "bin.fac"
    p.write_bytes(b"0 0 0 0 0 0 2 0 1 0 0.95 10\n\xff\xfe\n")
    with pytest.raises(fac.FacError, match=r"bin.fac:2: not ASCII"):
        fac.read(p)


def test_writer_rejects_non_finite():
    v = cube_views()
    v.view_point[0, 0] = np.inf
    with pytest.raises(ValueError):
        fac.dumps(v)


GOOD = "0 0 0 0 0 0 2 0 1 0 0.95 10"


@pytest.mark.parametrize("line,msg", [
    (f"{2 ** 63} 0 0 0 0 0 2 0 1 0 0.95 10", "face index '9223372036854775808' is too large"),
    (f"1 0 0 0 0 0 2 0 1 0 0.95 {2 ** 63}", "resolution '9223372036854775808' is too large"),
    (f"1 0 0 0 0 0 2 0 1 0 0.95 {-2 ** 70}", "resolution '-1180591620717411303424' is "),
    ("1 0 0 0 0 0 2 0 1 0 0.95 1_0", "resolution must be an integer"),
    ("1 0 0 0 0 0 2 0 1 0 1_0 10", "focus must be a number"),
    ("1 0 0 0 0 0 2 0 1 0 infinity 10", "focus must be finite"),
    ("1 0 0 0 0 0 2 0 1e999 0 0.95 10", "uy must be finite"),
    ("\u0661 0 0 0 0 0 2 0 1 0 0.95 10", "face index must be an integer"),
])
def test_out_of_range_and_odd_numbers_are_fac_errors(line, msg):
    """Item 5 of issue 17: 2**63 let OverflowError escape; int()/float() extras."""
    with pytest.raises(fac.FacError) as e:
        fac.loads(GOOD + "\n" + line + "\n", "big.fac")
    assert str(e.value).startswith("big.fac:2: ") and msg in str(e.value), str(e.value)
    assert len(str(e.value).splitlines()) == 1


@pytest.mark.parametrize("sep", ["\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x85", "\r",
                                 "\u2028"])
def test_lines_are_counted_at_newlines_only(sep):
    """Item 5: str.splitlines counted VT, FF, FS, GS, RS, NEL, a lone CR as line ends."""
    text = "# a" + sep + "b\n" + GOOD + sep * (sep in " \r\x0b\x0c") + "\n\nx\n"
    with pytest.raises(fac.FacError) as e:
        fac.loads(text, "sep.fac")
    assert str(e.value).startswith("sep.fac:4: "), str(e.value)


def test_crlf_and_blank_separators():
    rec = fac.loads(GOOD + "\r\n" + GOOD.replace("0", "3", 1).replace(" ", "\t\x0b ")
                    + "\r\n")
    assert rec.index.tolist() == [0, 3] and rec.resolution.tolist() == [10, 10]
    with pytest.raises(fac.FacError, match=r"<string>:2: expected 12 fields"):
        fac.loads(GOOD + "\n1 0 0 0 0 0 2 0 1 0\r0.95 10\n" .replace("\r", "\x1c"))


# ------------------------------------------------------------------ fuzzing

@st.composite
def fac_inputs(draw):
    kind = draw(st.sampled_from(["bytes", "tokens", "mutant", "mutant", "valid"]))
    if kind == "bytes":
        return draw(st.binary(max_size=120))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    if kind == "tokens":
        return token_text(rng, FAC_TOKENS, FAC_SEPS).encode()
    text = valid_fac(rng)
    return (text if kind == "valid" else mutate_fac(rng, text)).encode("utf-8")


def test_fuzz_only_facerror_escapes(capsys):
    counts = collections.Counter()

    @settings(max_examples=4000, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(fac_inputs())
    def run(data):
        counts["inputs"] += 1
        counts[check_fac_case(data)] += 1

    run()
    with capsys.disabled():
        print(f"\nfac fuzz: {dict(counts)}", file=sys.stderr)
    assert counts["inputs"] >= 4000
    assert counts["rejected"] > 500 and counts["accepted"] > 500
