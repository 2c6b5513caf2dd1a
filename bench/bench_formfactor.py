"""Benchmark the analytic form-factor kernel on one core.

Prints receiver-edge evaluations per second: N receivers x M quads x 4 edges
divided by the wall time of ``polygon_form_factors`` (best of ``--repeat``).
BLAS is pinned to one thread so the figure is per core.

Cases: a ceiling (all emitters above every receiver: no clipping), a room
(receivers on the floor, emitters all around: some quads straddle the
tangent planes and take the clip path) and random receivers with random
normals among random quads (more clipping).  Rates are given by wall time
and by process CPU time; on a shared machine the CPU-time figure is the
per-core rate.

Run: ``.venv/bin/python bench/bench_formfactor.py [--n 2000] [--m 500]``
"""
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import _path  # noqa: E402,F401
from shadow_maps.core import formfactor as ff  # noqa: E402
from shadow_maps.core.polygon_arrays import pad_polygons  # noqa: E402
from shadow_maps.core.vectors import tangent_frames  # noqa: E402


def random_quads(rng, m, centre, spread, size):
    """(m, 4, 3) planar quads, random orientation, side ~ size."""
    c = centre + rng.uniform(-spread, spread, (m, 3))
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    t, b = tangent_frames(n)
    s = size * rng.uniform(0.5, 1.5, (m, 1, 1))
    uv = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    return c[:, None] + s * (uv[None, :, :1] * t[:, None] + uv[None, :, 1:] * b[:, None])


def case_room(rng, n, m):
    P = np.c_[rng.uniform(-5, 5, (n, 2)), np.zeros(n)]
    N = np.tile([0.0, 0.0, 1.0], (n, 1))
    Q = random_quads(rng, m, np.array([0.0, 0.0, 2.0]), 5.0, 0.3)
    return P, N, Q, True


def case_ceiling(rng, n, m):
    P = np.c_[rng.uniform(-5, 5, (n, 2)), np.zeros(n)]
    N = np.tile([0.0, 0.0, 1.0], (n, 1))
    Q = np.empty((m, 4, 3))
    c = np.c_[rng.uniform(-5, 5, (m, 2)), np.full(m, 3.0)]
    uv = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]], float) * 0.2
    Q[:, :, :2] = c[:, None, :2] + uv[None]
    Q[:, :, 2] = 3.0
    return P, N, Q, False


def case_random(rng, n, m):
    """Random receivers and normals among random quads: many pairs clip."""
    P = rng.uniform(-3, 3, (n, 3))
    N = rng.normal(size=(n, 3))
    N /= np.linalg.norm(N, axis=1)[:, None]
    Q = random_quads(rng, m, np.zeros(3), 3.0, 0.3)
    return P, N, Q, True


def run(name, maker, n, m, repeat, rng):
    P, N, Q, two = maker(rng, n, m)
    ff.polygon_form_factors(P[:10], N[:10], Q, two_sided=two)      # warm up
    wall = cpu = np.inf
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        F = ff.polygon_form_factors(P, N, Q, two_sided=two)
        wall = min(wall, time.perf_counter() - t)
        cpu = min(cpu, time.process_time() - c)
    polys, _ = pad_polygons(Q)
    d = np.einsum("mkj,nj->nmk", polys, N) - np.einsum("nj,nj->n", P, N)[:, None, None]
    clip = np.mean((d.min(2) < 0) & (d.max(2) > 0))
    evals = n * m * 4
    print(f"{name:8s} N={n} M={m} (straddling {clip:5.1%}): "
          f"wall {wall * 1e3:7.1f} ms = {evals / wall / 1e6:5.1f} M/s, "
          f"cpu {cpu * 1e3:7.1f} ms = {evals / cpu / 1e6:5.1f} M receiver-edges/s/core")
    return evals / cpu


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="receivers")
    ap.add_argument("--m", type=int, default=500, help="quads")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    rates = [run("ceiling", case_ceiling, a.n, a.m, a.repeat, rng),
             run("room", case_room, a.n, a.m, a.repeat, rng),
             run("random", case_random, a.n, a.m, a.repeat, rng)]
    print(f"min {min(rates) / 1e6:.1f} M receiver-edges/s/core by CPU time (target 25); "
          f"wall-clock figures drop when other processes share the core")


if __name__ == "__main__":
    main()
