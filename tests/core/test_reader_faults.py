"""The readers under the audit's inputs (issue 32, finding 6): integers of more than
4,300 digits (leading zeros), and a file on one line. Each reader raises only its
own error, naming the file and the line, in memory within 10x the file's size."""
import tracemalloc

import pytest

from shadow_maps.core import fac, htf

ZEROS = "0" * 5000


@pytest.mark.parametrize("text,line", [
    (ZEROS + "9 0\n", 2),                                   # point count 9: 0 of 9 read
    ("3 1\n0 0 0\n1 0 0\n0 1 0\n0 0 0\n0 0 0\n0 0 0\n" + ZEROS + "1 0\n0 1 2\n", None),
    ("3 1\n0 0 0\n1 0 0\n0 1 0\n0 0 0\n0 0 0\n0 0 0\n1 " + ZEROS + "7\n0 1 2\n", None),
    ("3 1\n0 0 0\n1 0 0\n0 1 0\n0 0 0\n0 0 0\n0 0 0\n1 0\n0 1 " + ZEROS + "3\n", 9),
    ("1 0\n" + "1" + ZEROS + " 0 0\n0 0 0\n", None),         # a huge finite coordinate
    (ZEROS + "1" * 20 + " 0\n", 1),                          # too large for int64
])
@pytest.mark.parametrize("name", ["f.htf", "f.hpf"])
def test_long_integers_read_or_raise_htferror_with_the_line(text, line, name):
    try:
        soup = htf.loads(text, name)
    except htf.HTFError as err:
        assert type(err) is htf.HTFError and str(err).startswith(name + ":")
        if line is not None:
            assert err.line == line, str(err)
    except Exception as err:                              # noqa: BLE001 - the finding
        pytest.fail(f"{type(err).__name__} escaped: {err}")
    else:
        assert line is None, "accepted a file the reader should refuse"
        assert len(soup.points) >= 1


@pytest.mark.parametrize("text,ok", [
    (ZEROS + "1 0 0 0 0 0 2 0 1 0 0.95 12\n", True),
    ("0 0 0 0 0 0 2 0 1 0 0.95 " + ZEROS + "12\n", True),
    ("0 0 0 0 0 0 2 0 1 0 0.95 " + ZEROS + "9" * 20 + "\n", False),
])
def test_long_integers_in_a_fac_file(text, ok):
    try:
        rec = fac.loads(text, "f.fac")
    except fac.FacError as err:
        assert not ok and type(err) is fac.FacError and str(err).startswith("f.fac:1:")
    except Exception as err:                              # noqa: BLE001 - the finding
        pytest.fail(f"{type(err).__name__} escaped: {err}")
    else:
        assert ok and int(rec.resolution[0]) == 12


def peak_of(fn):
    tracemalloc.start()
    try:
        fn()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak


@pytest.mark.parametrize("name", ["one.htf", "one.hpf", "one.fac"])
def test_a_file_on_one_line_is_refused_in_linear_memory(name):
    """A 10 MB file on one line: one error naming line 2 (HTF, HPF: the first point)
    or 1 (.fac), peak traced memory under 10x the file (was 53x for HTF)."""
    n = 5_000_000
    if name.endswith(".fac"):
        data = "0 " * n
        reader, error = (lambda: fac.loads(data, name)), fac.FacError
    else:
        data = b"1 0\n" + b"1 " * n
        reader, error = (lambda: htf.loads(data, name)), htf.HTFError
    caught = []

    def run():
        try:
            reader()
        except error as err:
            caught.append(err)
    peak = peak_of(run)
    assert caught and str(caught[0]).startswith(name + (":1:" if name.endswith(".fac")
                                                        else ":2:"))
    assert peak < 10 * len(data), peak / len(data)
