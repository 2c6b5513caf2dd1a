"""How progressive-refinement radiosity on the maps scales with texel count.

A closed unit box (6 walls of n x n cell-centred map vertices, albedo 0.5,
no tracer: the box is convex), first-bounce radiance from a 0.4 x 0.4
ceiling light.  Solved to ``--threshold`` (1 % unshot) in two modes:

* ``fixed``: ``patch_texels=8`` at every resolution (patches ~ N / 64, so
  cost ~ N^2);
* ``bounded``: ``max_patches`` (patch count bounded, block size grows with
  resolution, cost ~ N).

A run whose estimated time exceeds ``--budget`` seconds is stopped early
(the generator is abandoned) and its total is extrapolated from the time per
shot and the shot count the bounded mode needed at the same patch count
(marked ``~``).  BLAS is pinned to one thread.

Run: ``.venv/bin/python bench/bench_radiosity.py [--sizes 41,71,129]``
"""
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import _path  # noqa: E402
from shadow_maps.core.formfactor import polygon_form_factors  # noqa: E402

sys.path.insert(0, str(_path.ROOT / "tests" / "core"))
from radiosity_blocks import BlockSolver, box_receivers  # noqa: E402  (the block patches)


def light_box(n, albedo=0.5):
    """The box, its first-bounce radiance from the ceiling light."""
    rc = box_receivers(n, albedo)
    light = np.array([[0.3, 0.3, 0.999], [0.3, 0.7, 0.999],
                      [0.7, 0.7, 0.999], [0.7, 0.3, 0.999]])   # faces down
    F = polygon_form_factors(rc.points, rc.normals, light[None])[:, 0]
    rc.radiance0 = np.repeat((albedo * 10.0 * F)[:, None], 3, 1)
    return rc


def run(rc, budget, **kw):
    s = BlockSolver(rc, **kw)
    t0 = time.perf_counter()
    stopped = False
    for _ in s.steps():
        el = time.perf_counter() - t0
        if el > budget:
            stopped = True
            break
    return s, time.perf_counter() - t0, stopped


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="41,71,129",
                    help="map vertices per wall side (N = 6 n^2)")
    ap.add_argument("--threshold", type=float, default=0.01)
    ap.add_argument("--max-patches", type=int, default=600)
    ap.add_argument("--budget", type=float, default=60.0)
    a = ap.parse_args()
    print(f"{'mode':8s} {'N':>8s} {'patches':>7s} {'p_tex':>5s} {'shots':>6s} "
          f"{'unshot':>7s} {'time s':>9s} {'us/shot/N':>10s}")
    shots_at = {}
    for mode in ("bounded", "fixed"):
        for n in map(int, a.sizes.split(",")):
            rc = light_box(n)
            kw = dict(threshold=a.threshold)
            if mode == "fixed":
                kw["patch_texels"] = 8
            else:
                kw.update(patch_texels=1, max_patches=a.max_patches)
            s, t, stopped = run(rc, a.budget, **kw)
            per = t / max(s.shots, 1)
            tot = f"{t:9.2f}"
            if stopped:
                # shots needed ~ proportional to the patch count (measured in
                # the bounded mode); extrapolate with the measured time/shot
                ref = min(shots_at.items(), key=lambda kv: abs(kv[0] - s.n_patches))
                need = ref[1] * s.n_patches / ref[0]
                tot = f"~{per * need:8.0f}"
            elif mode == "bounded":
                shots_at[s.n_patches] = s.shots
            print(f"{mode:8s} {len(rc):8d} {s.n_patches:7d} {s.patch_texels:5d} "
                  f"{s.shots:6d} {s.unshot_fraction:7.4f} {tot} "
                  f"{1e6 * per / len(rc):10.4f}", flush=True)


if __name__ == "__main__":
    main()
