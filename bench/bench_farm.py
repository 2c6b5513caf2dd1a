"""Benchmark Bake on Farm (core/farm.py) against the local process pool.

Scene: the Cornell box of bench_bake.py (``--texel``, default 1 cm).  Printed:

* bake time with the local ``ProcessExecutor`` (2 workers, warm pool) and on
  a Dask ``LocalCluster`` on loopback with 1 and 2 worker processes (one
  thread each; warm: core uploaded, scene and tracer on the workers; the
  disk cache off), all checked bit-identical to the serial bake;
* the farm's per-task overhead: a submit/result round trip of an empty task,
  and the bake's own per-task cost (the same bake split into ~8x more tasks);
* the task size chosen from those figures: the smallest ``texels_per_task``
  whose overhead stays under 5 % of the task's compute time (at the
  measured texels/s), rounded to a power of two, at least 1024.

Run: ``.venv/bin/python bench/bench_farm.py [--texel 0.01] [--repeat 2]``
"""
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import _path  # noqa: E402,F401
from bench_bake import cornell_input  # noqa: E402
from shadow_maps.core import bake, executors, farm  # noqa: E402


def timed(bi, ex, irr, tpt, repeat):
    best, res = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        res = bake.bake(bi, ex, irradiance=irr, texels_per_task=tpt)
        best = min(best, time.perf_counter() - t)
    return best, res


def same(a, b):
    return all(x.tobytes() == y.tobytes() for x, y in zip(a.pages, b.pages))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--texel", type=float, default=0.01)
    ap.add_argument("--tasks", type=int, default=4096, help="texels per task")
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    from distributed import LocalCluster

    bi, lay, irr, which = cornell_input(a.texel, 10.0)
    print(f"Cornell box, texel {a.texel * 100:g} cm: {bi.n_faces} faces, {lay.n_texels} map "
          f"vertices; irradiance {which}; cpu_count {os.cpu_count()}, "
          f"load {os.getloadavg()[0]:.2f}")
    t = time.perf_counter()
    ref = bake.bake(bi, executors.SerialExecutor(), irradiance=irr, texels_per_task=a.tasks)
    print(f"serial: {time.perf_counter() - t:.3f} s, {ref.n_tasks} tasks of ~{a.tasks} texels")
    ok = True
    with executors.ProcessExecutor(2) as ex:
        timed(bi, ex, irr, a.tasks, 1)                       # pool start, tracer build
        t_pool, res = timed(bi, ex, irr, a.tasks, a.repeat)
    ok &= same(res, ref)
    print(f"local pool, 2 workers (warm): {t_pool:.3f} s "
          f"({ref.texels / t_pool / 1e3:.1f} ktexels/s)")

    figures = {}
    for n in (1, 2):
        t0 = time.perf_counter()
        with LocalCluster(n_workers=n, processes=True, threads_per_worker=1,
                          host="127.0.0.1", dashboard_address=None) as cl:
            t_cluster = time.perf_counter() - t0
            t0 = time.perf_counter()
            ex = farm.DaskExecutor(cl.scheduler_address, cache=None)
            t_connect = time.perf_counter() - t0
            try:
                t_first, res = timed(bi, ex, irr, a.tasks, 1)
                t_warm, res2 = timed(bi, ex, irr, a.tasks, a.repeat)
                ok &= same(res, ref) and same(res2, ref)
                small = max(128, a.tasks // 8)
                t_small, res3 = timed(bi, ex, irr, small, a.repeat)
                ok &= same(res3, ref)
                t0 = time.perf_counter()
                k = 50
                for _ in range(k):
                    ex.submit(executors.probe).result()
                rt = (time.perf_counter() - t0) / k
            finally:
                ex.shutdown()
        per_task = (t_small - t_warm) * n / max(res3.n_tasks - res2.n_tasks, 1)
        figures[n] = (t_warm, per_task, rt)
        print(f"farm, {n} worker(s): cluster start {t_cluster:.2f} s, connect (core upload, "
              f"version check) {t_connect:.2f} s, first bake {t_first:.3f} s, warm "
              f"{t_warm:.3f} s ({ref.texels / t_warm / 1e3:.1f} ktexels/s); empty-task "
              f"round trip {rt * 1e3:.2f} ms; per-task cost {per_task * 1e3:.2f} ms "
              f"({res3.n_tasks} tasks of ~{small}: {t_small:.3f} s)")

    t_warm, per_task, rt = figures[1]
    rate = ref.texels / t_warm                               # texels/s of one worker
    overhead = max(per_task, rt)
    need = overhead / 0.05 * rate                            # texels: overhead <= 5 %
    chosen = max(1024, 2 ** math.ceil(math.log2(max(need, 1.0))))
    print(f"per-task overhead {overhead * 1e3:.2f} ms at {rate / 1e3:.1f} ktexels/s per "
          f"worker -> task size {chosen} texels (overhead <= 5 % of a task; "
          f"bake default {a.tasks})")
    print(f"all runs bit-identical to the serial bake: {ok}")


if __name__ == "__main__":
    main()
