"""Time reading a large HTF file that is valid, broken on its last line, or odd.

Usage::

    nice -n 19 .venv/bin/python bench/bench_htf_errors.py [--triangles 1000000]

Cases (one grid of --triangles, as ``bench_htf.py`` writes it): the valid
file; an index out of range on the last line; a ``+1`` token on the last line
(valid, but off the vectorised path); ``+1`` on the first polygon line; a bad
coordinate on the last point line; a non-UTF-8 byte on the last line. Prints
seconds per case (one run each) and the error message.
"""
import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _path  # noqa: E402,F401  (registers the package ``shadow_maps``)

from bench_htf import grid_soup  # noqa: E402
from shadow_maps.core import htf  # noqa: E402


def cases(text):
    """(label, bytes) variants of a valid HTF text."""
    raw = text.encode()
    body, last = raw[:-1].rsplit(b"\n", 1)
    a, b, c = last.split()
    p = int(raw.split(b"\n", 1)[0].split()[0])
    lines = raw.split(b"\n")
    first_poly = 1 + 2 * p + 2
    pt = lines[p].split()
    yield "valid", raw
    yield "index out of range, last line", body + b"\n%s %s %d\n" % (a, b, p)
    yield "'+1' token, last line", body + b"\n%s %s +%s\n" % (a, b, c)
    yield "'+1' token, first polygon", b"\n".join(
        lines[:first_poly] + [b" ".join([b"+" + t for t in lines[first_poly].split()])]
        + lines[first_poly + 1:])
    yield "bad coordinate, last point line", b"\n".join(
        lines[:p] + [b" ".join(pt[:2] + [b"1.0x"])] + lines[p + 1:])
    yield "non-UTF-8 byte, last line", body + b"\n%s %s %s\xff\n" % (a, b, c)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--triangles", type=int, default=1_000_000)
    args = ap.parse_args(argv)
    soup = grid_soup(args.triangles, "random", "rows")
    text = htf.dumps(soup)
    print(f"grid: {soup.n_points} points, {soup.n_polygons} triangles, "
          f"{len(text) / 1e6:.1f} MB")
    for label, data in cases(text):
        t0 = time.perf_counter()
        try:
            htf.loads(data, "bench.htf")
            outcome = "accepted"
        except htf.HTFError as error:
            outcome = str(error)
        print(f"{time.perf_counter() - t0:7.2f} s  {label}: {outcome}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
