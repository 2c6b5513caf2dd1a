"""Rays per second by phase of a bake of the atrium, against Embree's own rate.

    .venv/bin/python bench/bench_rays.py [--texel 0.23] [--albedo rho] [--profile FILE]

One bake of the procedural atrium (``sample_blends/atrium.py``) at texel size
``--texel``, run in this process (a serial executor: no worker pool), with every
`visibility.Tracer` query counted and timed.  Per phase (layout, direct,
indirect set-up, solve, texel stage) it prints the phase's seconds, the rays it
traced (occlusion segments and closest-hit rays), the seconds spent inside the
tracer's queries, and two rates: rays per second of the phase (what the bake
gets) and rays per second inside the tracer (what Embree gives on these
queries).  The gap between them is the Python and numpy work between ray
batches.  Last, Embree's rate on the same scene for one large batch of random
shadow segments, the machine's ceiling for one core.

Rates are per process: a bake on a pool of N workers traces about N times as
many rays per second in its direct pass.
"""
import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "sample_blends"))

PHASES = ('LAYOUT', 'DIRECT', 'PREPARE', 'INDIRECT', 'GATHER')


class _Counts:
    """Rays and seconds inside `Tracer.occluded` / `Tracer.intersect`, per phase."""

    def __init__(self, visibility):
        self.phase = 'LAYOUT'
        self.rays = dict.fromkeys(PHASES, 0)
        self.inside = dict.fromkeys(PHASES, 0.0)
        for name in ("occluded", "intersect"):
            self._wrap(visibility.Tracer, name)

    def _wrap(self, cls, name):
        plain = getattr(cls, name)
        counts = self

        def counted(tracer, origins, *args, **kwargs):
            t0 = time.perf_counter()
            out = plain(tracer, origins, *args, **kwargs)
            counts.inside[counts.phase] = counts.inside.get(counts.phase, 0.0) + \
                time.perf_counter() - t0
            counts.rays[counts.phase] = counts.rays.get(counts.phase, 0) + \
                len(np.asarray(origins).reshape(-1, 3))
            return out
        setattr(cls, name, counted)


def _embree_ceiling(visibility, triangles, n=1 << 20):
    """Rays/s of one batch of ``n`` random segments between points of the scene's
    bounding box (this process, the default backend)."""
    tracer = visibility.build(triangles)
    lo, hi = triangles.reshape(-1, 3).min(0), triangles.reshape(-1, 3).max(0)
    rng = np.random.default_rng(1)
    a = lo + (hi - lo) * rng.random((n, 3))
    b = lo + (hi - lo) * rng.random((n, 3))
    tracer.occluded(a[:1000], b[:1000])
    t0 = time.perf_counter()
    tracer.occluded(a, b)
    return n / (time.perf_counter() - t0), tracer.backend


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--texel", type=float, default=0.23)
    ap.add_argument("--albedo", type=float, default=None)
    ap.add_argument("--profile", metavar="FILE", help="also write cProfile stats of the bake "
                    "to FILE and print its 25 largest cumulative entries")
    args = ap.parse_args()
    import _path  # noqa: F401  (the checkout as package shadow_maps)
    import bpy
    import shadow_maps
    from bench_scale import atrium_scene
    from shadow_maps.addon import bake_session, scene_io
    from shadow_maps.core import executors, visibility
    shadow_maps.register()
    atrium_scene(args.texel, 1, args.albedo)
    counts = _Counts(visibility)
    objects = scene_io.target_objects(bpy.context, 'ALL')
    session = bake_session.BakeSession(bpy.context, objects,
                                       executor=executors.SerialExecutor())
    session.indirect_executor = lambda: None          # the indirect pass here too
    seconds = dict.fromkeys(PHASES, 0.0)
    profiler = None
    if args.profile:
        import cProfile
        profiler = cProfile.Profile()
        profiler.enable()
    t0 = t_phase = time.perf_counter()
    last = t0
    for _ in session.steps():
        now = time.perf_counter()
        seconds[counts.phase] = seconds.get(counts.phase, 0.0) + now - t_phase
        counts.phase, t_phase = session.phase, now
        if now - last > 30:
            print(f"  ... {session.phase} after {now - t0:.0f} s", file=sys.stderr, flush=True)
            last = now
    seconds[counts.phase] += time.perf_counter() - t_phase
    if profiler is not None:
        import pstats
        profiler.disable()
        profiler.dump_stats(args.profile)
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(25)
    texels = session.bake_input.n_texels()
    triangles = session.bake_input.triangles
    session.cancel()
    print(f"atrium at {100 * args.texel:.1f} cm: {texels} texels, {len(triangles)} "
          f"triangles, one process, load {os.getloadavg()[0]:.2f}")
    print(f"{'phase':>9} {'seconds':>8} {'rays':>11} {'in tracer':>10} "
          f"{'rays/s':>11} {'in tracer':>11}")
    for phase in PHASES:
        s, r, inside = seconds.get(phase, 0.0), counts.rays[phase], counts.inside[phase]
        print(f"{phase:>9} {s:8.1f} {r:11d} {inside:9.1f}s {r / max(s, 1e-9):11.3g} "
              f"{r / max(inside, 1e-9):11.3g}")
    rate, backend = _embree_ceiling(visibility, triangles)
    print(f"{backend}, one batch of 2^20 random segments: {rate:.3g} rays/s", flush=True)
    os._exit(0)      # the bpy module can crash while it tears down


if __name__ == "__main__":
    main()
