"""Long fuzz run over the HTF, HPF and .fac readers (issue 17).

Usage::

    nice -n 19 .venv/bin/python bench/fuzz_formats.py [--inputs 1000000] [--seed 0]

Inputs are the test suite's generators (``tests/core/format_mutations.py``,
also used by ``test_htf.py`` and ``test_fac.py``): valid files, mutated valid
files (line, token and byte edits), token soups and random bytes. Each HTF/HPF input is read as
``.htf`` and as ``.hpf``; the reader's result (soup, or HTFError line and
message) must equal the line-by-line reference parser's, an accepted soup must
round-trip, an error must be one line naming the file and a line of the input.
For .fac see ``check_fac_case``. One input in eight has a token padded with
4,300 to 6,000 leading zeros (Python's limit on int() digits: issue 32, finding
6). Counts are printed at the end: inputs, accepted, rejected with a correct
error, anything else (with examples), and the peak memory (the process's peak
RSS; ``--big MB``: the peak traced memory of reading a one-line file of that
size, against its size).
"""
import argparse
import collections
import pathlib
import re
import resource
import sys
import time
import tracemalloc
import traceback

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests" / "core"))
import _path  # noqa: E402,F401  (registers the package ``shadow_maps``)

import numpy as np  # noqa: E402

import format_mutations as fm  # noqa: E402
import htf_reference  # noqa: E402
from shadow_maps.core import fac, htf  # noqa: E402
from shadow_maps.core.htf import check as htf_check  # noqa: E402


def long_digits(rng, data):
    """``data`` with one of its integer tokens padded with 4300-6000 leading zeros."""
    spans = [m.span() for m in re.finditer(rb"(?<![0-9.eE+-])[0-9]+(?![0-9.eE])", data)]
    if not spans:
        return data + b"0" * int(rng.integers(4300, 6000)) + b"1"
    a, _ = spans[int(rng.integers(0, len(spans)))]
    return data[:a] + b"0" * int(rng.integers(4300, 6000)) + data[a:]


def htf_input(rng):
    if rng.random() < 0.125:
        data, _ = fm.valid_htf(rng)
        return long_digits(rng, data)
    kind = rng.integers(0, 6)
    if kind == 0:
        return bytes(rng.integers(0, 256, int(rng.integers(0, 120)), dtype=np.uint8))
    if kind == 1:
        text = fm.token_text(rng, fm.HTF_TOKENS, fm.HTF_SEPS)
        if rng.random() < 0.5:
            text = str(rng.choice(["3 1\n", "4 2\n", "0 0\n", "1 0\n"])) + text
        return text.encode("utf-8", "surrogatepass")
    data, _ = fm.valid_htf(rng)
    return data if kind == 5 else fm.mutate_htf(rng, data)


def fac_input(rng):
    if rng.random() < 0.125:
        return long_digits(rng, fm.valid_fac(rng).encode("utf-8"))
    kind = rng.integers(0, 5)
    if kind == 0:
        return bytes(rng.integers(0, 256, int(rng.integers(0, 120)), dtype=np.uint8))
    if kind == 1:
        return fm.token_text(rng, fm.FAC_TOKENS, fm.FAC_SEPS).encode()
    text = fm.valid_fac(rng)
    return (text if kind == 4 else fm.mutate_fac(rng, text)).encode("utf-8")


def check_htf_case(data, name):
    """'accepted' or 'rejected' for one input read as `name`, else AssertionError."""
    tri = name.endswith(".htf")
    raw = data[3:] if data.startswith(b"\xef\xbb\xbf") else data
    try:
        ref = htf_reference.parse_reference(raw, name, tri)
    except htf.HTFError as err:
        ref = err
    try:
        soup = htf.loads(data, name)
    except htf.HTFError as err:
        assert isinstance(ref, htf.HTFError), f"reference accepted, reader: {err}"
        assert (err.line, err.message) == (ref.line, ref.message), f"{err} != {ref}"
        msg = str(err)
        assert msg.startswith(name + ":") and "\n" not in msg, msg
        assert err.line is not None and 1 <= err.line <= data.count(b"\n") + 2, msg
        return "rejected"
    assert not isinstance(ref, htf.HTFError), f"reader accepted, reference: {ref}"
    assert soup.equals(ref), "reader and reference differ"
    assert htf.loads(htf.dumps(soup), name).equals(soup), "no round trip"
    return "accepted"


def big_file(mb):
    """Peak memory of reading a one-line HTF of ``mb`` MB (the audit's case): the
    header and one line of 'x y z ...' numbers; printed against the file's size."""
    n = int(mb * 1e6) // 2
    data = b"1 0\n" + b"1 " * n
    for name in ("big.htf", "big.hpf"):
        _one_line(name, data, htf.loads, htf.HTFError)
    _one_line("big.fac", "0 " * n, fac.loads, fac.FacError)


def _one_line(name, data, read, error):
    """Read one big one-line file ``data`` with ``read``; print its time and peak memory."""
    tracemalloc.start()
    t = time.perf_counter()
    try:
        read(data, name)
        what = "accepted"
    except error as err:
        what = f"rejected: {err}"
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"{name}: {len(data) / 1e6:.0f} MB on one line, {time.perf_counter() - t:.1f} s, "
          f"peak {peak / 1e6:.0f} MB ({peak / len(data):.1f}x the file), {what[:90]}",
          flush=True)

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=1_000_000, help="inputs per format")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk", type=int, default=0,
                    help="tokens per vectorised block of the HTF fallback (0: default; "
                         "small values exercise block edges)")
    ap.add_argument("--big", type=float, default=0,
                    help="also read a one-line HTF of this many MB and report its peak memory")
    args = ap.parse_args(argv)
    if args.big:
        big_file(args.big)
    if args.chunk:
        htf_check.TOKEN_CHUNK = args.chunk
    rng = np.random.default_rng(args.seed)
    counts = {f: collections.Counter() for f in ("htf", "hpf", "fac")}
    examples = []
    t0 = time.perf_counter()
    for i in range(args.inputs):
        data = htf_input(rng)
        for fmt in ("htf", "hpf"):
            c = counts[fmt]
            c["inputs"] += 1
            try:
                c[check_htf_case(data, f"fuzz.{fmt}")] += 1
            except Exception:
                c["anything else"] += 1
                if len(examples) < 10:
                    examples.append((fmt, data, traceback.format_exc(limit=2)))
        data = fac_input(rng)
        c = counts["fac"]
        c["inputs"] += 1
        try:
            c[fm.check_fac_case(data)] += 1
        except Exception:
            c["anything else"] += 1
            if len(examples) < 10:
                examples.append(("fac", data, traceback.format_exc(limit=2)))
        if (i + 1) % 50_000 == 0:
            print(f"{i + 1} inputs per format, {time.perf_counter() - t0:.0f} s: " + "; ".join(
                f"{fmt} {c['rejected']} rejected, {c['anything else']} anything else"
                for fmt, c in counts.items()), flush=True)
    for fmt, c in counts.items():
        print(f"{fmt}: {c['inputs']} inputs, {c['accepted']} accepted, {c['rejected']} "
              f"rejected with a correct error, {c['anything else']} anything else")
    for fmt, data, tb in examples:
        print(f"--- {fmt} {data!r}\n{tb}")
    print(f"{time.perf_counter() - t0:.0f} s, peak RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    return 1 if any(c["anything else"] for c in counts.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
