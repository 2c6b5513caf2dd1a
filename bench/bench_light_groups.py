"""Cost of light groups (core/light_groups.py) on the core test's room.

Times, in one process: the full bake (direct + inter-reflection), its direct pass and
factors alone, then the groups' bakes with the full bake's form factors shared
(`share_factors`) and without.  Prints seconds and the plain sum's decision noise.

Run: ``.venv/bin/python bench/bench_light_groups.py [--texel 0.1]``
"""
import argparse
import os
import sys
import time

import _path  # noqa: F401
from shadow_maps.core import bake, executors, indirect, light_groups, visibility

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests",
                                "core"))
from inputs import light_group_room  # noqa: E402


#: seconds per part of the groups' indirect passes (set-up, factors or the shared
#: factors with the group's split, solve, texel stage), summed
PARTS = {}


def _solve(bi, res, tracer, full=None):
    t = time.perf_counter()
    ind = indirect.Indirect(bi, res, tracer, threshold=0.01, lazy=True)
    for _ in ind.setup_steps():
        pass
    t1 = time.perf_counter()
    if full is not None:
        assert light_groups.share_factors(ind, full)
    for _ in ind.factor_steps():
        pass
    t2 = time.perf_counter()
    for _ in ind.steps():
        pass
    t3 = time.perf_counter()
    pages = ind.pages()
    t4 = time.perf_counter()
    key = "shared" if full is not None else "own"
    for name, dt in zip(("setup", "factors+split", "solve", "texels"),
                        (t1 - t, t2 - t1, t3 - t2, t4 - t3)):
        PARTS.setdefault(key, {}).setdefault(name, 0.0)
        PARTS[key][name] += dt
    return ind, pages, t2 - t1


def _groups(bi, res, eg, tg, ex, tracer, full):
    gen = light_groups.bake_groups(bi, res, eg, tg, lambda gi: bake.bake(gi, ex),
                                   lambda gi, r: _solve(gi, r, tracer, full)[1])
    t = time.perf_counter()
    try:
        while True:
            next(gen)
    except StopIteration as stop:
        return stop.value, time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--texel", type=float, default=0.1)
    a = ap.parse_args()
    bi, eg, tg = light_group_room(a.texel)
    tracer = visibility.build(bi.triangles)
    with executors.SerialExecutor() as ex:
        t = time.perf_counter()
        res = bake.bake(bi, ex)
        t_direct = time.perf_counter() - t
        ind, full, t_factors = _solve(bi, res, tracer)
        t_full = time.perf_counter() - t
        shared, t_shared = _groups(bi, res, eg, tg, ex, tracer, ind)
        own, t_own = _groups(bi, res, eg, tg, ex, tracer, None)
    labels = sorted(shared)
    _, stats = light_groups.normalize(full, [shared[g] for g in labels])
    print(f"{bi.n_texels()} texels, {len(labels)} groups: full bake {t_full:.2f} s "
          f"(direct {t_direct:.2f} s, factors {t_factors:.2f} s); groups with the full "
          f"bake's factors {t_shared:.2f} s, with their own {t_own:.2f} s; plain sum vs full "
          f"rms {100 * stats['rms_ratio_error']:.2f} %, max {100 * stats['max_ratio_error']:.1f} %")
    for key, parts in PARTS.items():
        print(key, ", ".join(f"{k} {v:.2f} s" for k, v in parts.items()))


if __name__ == "__main__":
    main()
