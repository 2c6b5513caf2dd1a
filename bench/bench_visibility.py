"""Benchmark shadow-ray throughput of the visibility backends.

Scenes: the furnished room (sample_blends/scenes.py, ~111k triangles) and the Cornell
box (38 triangles).  Rays: receivers at area-uniform random points of every
surface except the light, each to a random point of the ceiling light
(``shadow_segments`` offsets, as the bake traces them).  Per scene and
backend it prints the build time and shadow rays per second of
``Tracer.occluded`` (best of ``--repeat``, everything inside the call counted:
the float64 -> float32 conversion for Embree included), and their agreement.

* ``numpy``: this package's BVH (core/bvh.py);
* ``embree``: Embree 4 via ``embreex``;
* ``mathutils``: Blender's ``mathutils.bvhtree.BVHTree.ray_cast``, one Python
  call per ray, on a subset (its tuples are prepared before timing, which
  flatters it a little).

Then the default backend with 1 and 2 worker processes ('spawn'; each worker
receives the pickled tracer and the rays once, untimed, then traces its share
of the rays; the figure is rays / wall time of the parallel map, best of
``--repeat``).  Also printed: the rate the busiest worker's CPU time implies
and the load average, because on a shared machine a second process only
helps when a second core is idle.

Run: ``.venv/bin/python bench/bench_visibility.py [--rays 2000000]``
"""
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import multiprocessing as mp  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import _path  # noqa: E402,F401
from shadow_maps.core import visibility  # noqa: E402

import scenes  # noqa: E402


def shadow_rays(scene, light, n, seed=0):
    keep = [i for i, name in enumerate(scene.names) if name != "light"]
    P, N, _ = scenes.sample_surface_points(scene.triangles, n, seed=seed,
                                           groups=scene.groups, keep=keep)
    rng = np.random.default_rng(seed + 1)
    a, b = rng.random(n), rng.random(n)
    Y = light[0] + a[:, None] * (light[1] - light[0]) + b[:, None] * (light[3] - light[0])
    n_e = np.cross(light[1] - light[0], light[2] - light[0])
    n_e /= np.linalg.norm(n_e)
    # receivers whose front faces the light sample: the rays a bake traces
    front = np.einsum("ij,ij->i", N, Y - P) > 0
    return P[front], N[front], Y[front], n_e


def best_time(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


# -- worker processes ---------------------------------------------------------
_W = {}


def _init(tracer, O, E, eps):
    _W.update(tracer=tracer, O=O, E=E, eps=eps)


def _trace(span):
    a, b = span
    c = time.process_time()
    r = _W["tracer"].occluded(_W["O"][a:b], _W["E"][a:b], _W["eps"])
    return r, time.process_time() - c


def parallel_rate(tracer, O, E, eps, procs, repeat):
    ctx = mp.get_context("spawn")
    R = len(O)
    spans = [(R * k // procs, R * (k + 1) // procs) for k in range(procs)]
    with ctx.Pool(procs, initializer=_init, initargs=(tracer, O, E, eps)) as pool:
        pool.map(_trace, [(0, 1000)] * procs)          # warm up every worker
        best, res = np.inf, None
        for _ in range(repeat):
            t = time.perf_counter()
            res = pool.map(_trace, spans, chunksize=1)
            best = min(best, time.perf_counter() - t)
    occ = np.concatenate([r for r, _ in res])
    cpu = max(t for _, t in res)              # CPU seconds of the busiest worker
    return R / best, R / cpu, occ


def mathutils_rate(scene, O, E, eps, n):
    import bpy  # noqa: F401  (mathutils is importable only after bpy)
    from mathutils.bvhtree import BVHTree
    tris = scene.triangles
    t = time.perf_counter()
    verts = [tuple(v) for v in tris.reshape(-1, 3)]
    polys = [(3 * i, 3 * i + 1, 3 * i + 2) for i in range(len(tris))]
    tree = BVHTree.FromPolygons(verts, polys, all_triangles=True)
    build = time.perf_counter() - t
    O, E = O[:n], E[:n]
    D = E - O
    L = np.linalg.norm(D, axis=1)
    U = D / L[:, None]
    e0, e1 = eps
    start = [tuple(x) for x in O + U * e0]
    dirs = [tuple(x) for x in U]
    dist = (L - e0 - e1).tolist()
    t = time.perf_counter()
    hits = [tree.ray_cast(o, d, s)[2] is not None for o, d, s in zip(start, dirs, dist)]
    dt = time.perf_counter() - t
    return build, n / dt, np.array(hits)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rays", type=int, default=2_000_000)
    ap.add_argument("--numpy-rays", type=int, default=200_000)
    ap.add_argument("--mathutils-rays", type=int, default=50_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-mathutils", action="store_true")
    args = ap.parse_args()

    backends = visibility.available_backends()
    default = visibility.default_backend()
    print(f"backends: {backends}; default ('auto'): {default}")
    cases = [("furnished room", scenes.furnished_room(), "ceiling_panel"),
             ("Cornell box", scenes.cornell_box(), "light")]
    summary = {}
    for name, scene, light_name in cases:
        light = scene.lights[light_name]
        P, N, Y, n_e = shadow_rays(scene, light, int(args.rays * 1.25))
        P, N, Y = P[:args.rays], N[:args.rays], Y[:args.rays]
        print(f"\n== {name}: {len(scene.triangles)} triangles, {len(P)} shadow rays")
        results = {}
        tracers = {}
        for be in backends:
            tb, tr = best_time(lambda: visibility.build(scene.triangles, be), 2)
            tracers[be] = tr
            O, E, eps = visibility.shadow_segments(P, N, Y, tr.scale,
                                                   end_normals=np.broadcast_to(n_e, Y.shape))
            n = len(O) if be == "embree" else min(len(O), args.numpy_rays)
            dt, occ = best_time(lambda: tr.occluded(O[:n], E[:n], eps), args.repeat)
            results[be] = (tb, n / dt, occ)
            print(f"  {be:9s} build {tb:7.3f} s   {n / dt / 1e6:8.3f} Mrays/s (1 core, "
                  f"{n} rays)   occluded {occ.mean():.4f}")
        if not args.no_mathutils:
            try:
                tb, rate, hits = mathutils_rate(scene, O, E, eps, args.mathutils_rays)
                results["mathutils"] = (tb, rate, hits)
                print(f"  {'mathutils':9s} build {tb:7.3f} s   {rate / 1e6:8.3f} Mrays/s (1 core, "
                      f"{len(hits)} rays, one Python call each)   occluded {hits.mean():.4f}")
            except ImportError as exc:
                print(f"  mathutils unavailable: {exc}")
        ref = results["numpy"][2]
        for be, (_, _, occ) in results.items():
            if be != "numpy":
                k = min(len(occ), len(ref))
                print(f"  agreement {be} vs numpy on {k} rays: "
                      f"{(occ[:k] == ref[:k]).mean():.6f}")
        # default backend, 1 and 2 worker processes
        tr = tracers[default]
        O, E, eps = visibility.shadow_segments(P, N, Y, tr.scale,
                                               end_normals=np.broadcast_to(n_e, Y.shape))
        n = len(O) if default == "embree" else min(len(O), args.numpy_rays * 2)
        rates, cpu_rates = {}, {}
        for procs in (1, 2):
            load = os.getloadavg()[0]
            rate, inner, occ = parallel_rate(tr, O[:n], E[:n], eps, procs, args.repeat)
            rates[procs] = rate
            cpu_rates[procs] = inner
            assert np.array_equal(occ, tr.occluded(O[:n], E[:n], eps))
            print(f"  {default}, {procs} worker process(es): {rate / 1e6:.3f} Mrays/s "
                  f"(from worker CPU time {inner / 1e6:.3f}; load average before "
                  f"{load:.2f} on {os.cpu_count()} CPUs)")
        print(f"  speed-up 1 -> 2 processes: {rates[2] / rates[1]:.2f}x")
        emb = results.get("embree", (None, np.nan))[1]
        print(f"  default / embree (1 core): {results[default][1] / emb:.3f}")
        summary[name] = (rates[2], cpu_rates[2], results)
    room_rate, room_cpu, _ = summary["furnished room"]
    print(f"\nTARGET (default backend, 2 processes, room): >= 5 Mrays/s -> "
          f"{room_rate / 1e6:.2f} Mrays/s wall: {'met' if room_rate >= 5e6 else 'NOT met'} "
          f"({room_cpu / 1e6:.2f} Mrays/s from the workers' CPU time, i.e. with two "
          f"idle cores)")


if __name__ == "__main__":
    main()
