"""How the indirect pass scales with the texel count (Cornell box, core only).

    .venv/bin/python bench/bench_indirect.py [--texels 0.02,0.01,0.005,0.0025]

For each texel size: the direct bake (process pool), then ``indirect.Indirect``
with its defaults (elements ~4096, patches of 2 x 2 elements, occluded factors
over the same pool) to 1 % unshot light.  Printed per run: texels, elements,
patches, shots, seconds for set-up (texels, elements, burial), solve and the
texel stage (interpolation, near field, exact gathers), near-field pairs and
gathered texels, and the peak resident memory of this process so far.
"""
import argparse
import os
import resource
import time

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import _path  # noqa: E402,F401  (the checkout as package shadow_maps)
from bench_bake import cornell_input  # noqa: E402
from shadow_maps.core import bake, executors, indirect, visibility  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--texels", default="0.02,0.01,0.005,0.0025")
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    a = ap.parse_args()
    print(f"cpu_count {os.cpu_count()}, workers {a.workers}, load {os.getloadavg()[0]:.2f}")
    print(f"{'texel':>7} {'texels':>9} {'elem':>5} {'patch':>5} {'shots':>5} {'direct':>7} "
          f"{'setup':>6} {'solve':>6} {'texel':>6} {'pairs':>8} {'gather':>7} {'peak MB':>8}")
    with executors.ProcessExecutor(a.workers) as ex:
        for texel in (float(x) for x in a.texels.split(",")):
            bi, lay, irr, _ = cornell_input(texel, 10.0)
            t0 = time.perf_counter()
            res = bake.bake(bi, ex, irradiance=irr, texels_per_task=16384)
            t1 = time.perf_counter()
            ind = indirect.Indirect(bi, res, visibility.build(bi.triangles), executor=ex)
            t2 = time.perf_counter()
            for _ in ind.steps():
                pass
            t3 = time.perf_counter()
            ind.texel_irradiance()
            t4 = time.perf_counter()
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(f"{texel * 100:6.2f}c {len(ind.texels):9d} {len(ind.elements):5d} "
                  f"{ind.solver.n_patches:5d} {ind.solver.shots:5d} {t1 - t0:7.2f} "
                  f"{t2 - t1:6.2f} {t3 - t2:6.2f} {t4 - t3:6.2f} {ind.near_pairs:8d} "
                  f"{ind.refined:7d} {peak:8.0f}", flush=True)
            ind.close()


if __name__ == "__main__":
    main()
