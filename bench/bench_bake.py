"""Benchmark the bake (core/bake.py) on the Cornell box.

Scene: ``sample_blends/scenes.py``'s Cornell box, scaled from millimetres to metres,
clustered (``cluster.cluster_polygons``, 5 degrees) and laid out
(``layout.build_layout``) at ``--texel`` (default 1 cm).  Emitter: the
ceiling light quad as a MESH emitter (``emitters.mesh_emitters``, radiance
``--radiance``) through ``direct.direct_irradiance``.

Printed: texels, sampling time (every face's map vertices, once),
per-task overhead (serial: time per extra task when the same bake is split
into ~16x more tasks; pool: round trip of an empty call), and the total bake
time serially and through ProcessExecutor with 1 and 2 workers (pool start
included and excluded), and whether all runs gave bit-identical images.

Run: ``.venv/bin/python bench/bench_bake.py [--texel 0.01] [--repeat 2]``
"""
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import _path  # noqa: E402,F401
from shadow_maps.core import bake, cluster, executors, layout, map_points  # noqa: E402

import scenes  # noqa: E402


def cornell_input(texel, radiance):
    sc = scenes.cornell_box()
    tris = sc.triangles / 1000.0
    T = len(tris)
    pts, off, idx = scenes.soup_polygons(tris)
    face = cluster.cluster_polygons(pts, off, idx, 5.0, 1e-6).face
    lay = layout.build_layout(pts, off, idx, face, texel, margin=2, up=(0, 1, 0))
    names = np.array(sc.names)[sc.groups]
    alb = np.full((T, 3), 0.7)
    alb[names == "left_wall"] = [0.63, 0.065, 0.05]
    alb[names == "right_wall"] = [0.14, 0.45, 0.09]
    is_light = names == "light"
    emi = np.zeros((T, 3))
    emi[is_light] = radiance
    from shadow_maps.core import direct, emitters
    ems = emitters.mesh_emitters(tris[is_light], emi[is_light])
    irr, which = direct.direct_irradiance, "direct.direct_irradiance (MESH light)"
    bi = bake.BakeInput(tris, face, alb, emi, lay.views, lay.atlas, emitters=ems)
    return bi, lay, irr, which


def _unoccluded_point(points, normals, emitters, tracer=None, quality=1.0):
    """A nearly free irradiance (one unoccluded point light): the bake's own cost."""
    d = np.asarray(emitters[0]["position"]) - points
    r2 = np.einsum("ij,ij->i", d, d)
    c = np.einsum("ij,ij->i", d, normals) / np.sqrt(r2)
    E = (np.maximum(c, 0.0) / r2)[:, None] * np.asarray(emitters[0]["intensity"])
    return E, np.zeros_like(E)


def timed_bake(bi, ex, irr, tpt):
    t = time.perf_counter()
    res = bake.bake(bi, ex, irradiance=irr, texels_per_task=tpt)
    return time.perf_counter() - t, res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--texel", type=float, default=0.01)
    ap.add_argument("--radiance", type=float, default=10.0)
    ap.add_argument("--tasks", type=int, default=4096, help="texels per task")
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()

    bi, lay, irr, which = cornell_input(a.texel, a.radiance)
    print(f"Cornell box, texel {a.texel * 100:g} cm: {bi.n_faces} faces, "
          f"{len(bi.triangles)} triangles, {lay.n_texels} map vertices, "
          f"{len(lay.atlas.page_sizes)} page(s) {lay.atlas.page_sizes.tolist()}")
    print(f"irradiance: {which}; cpu_count {os.cpu_count()}, "
          f"load {os.getloadavg()[0]:.2f}")

    ctx = bake.Context(bi, irr)
    t = time.perf_counter()
    n_samp = len(map_points.sample_rows(bi, ctx.faces, np.arange(bi.n_faces)))
    t_samp = time.perf_counter() - t
    print(f"sampling: {n_samp} texels evaluated (map vertices on or beside "
          f"their face), {t_samp * 1e3:.1f} ms "
          f"({n_samp / t_samp / 1e6:.2f} Mtexels/s)")

    serial = executors.SerialExecutor()
    times, ref = [], None
    for _ in range(a.repeat):
        dt, res = timed_bake(bi, serial, irr, a.tasks)
        times.append(dt)
        ref = ref or res
    n_small = max(64, a.tasks // 16)
    dt_small, res_small = timed_bake(bi, serial, irr, n_small)
    ts = min(times)
    print(f"serial: {ts:.3f} s, {ref.n_tasks} tasks of ~{a.tasks} texels, "
          f"{ref.texels / ts / 1e3:.1f} ktexels/s (sampling inside tasks "
          f"{ref.sample_seconds:.3f} s)")
    extra = res_small.n_tasks - ref.n_tasks
    print(f"per-task cost difference with the real irradiance (serial): {(dt_small - ts) / max(extra, 1) * 1e3:.2f} ms "
          f"({res_small.n_tasks} tasks of ~{n_small}: {dt_small:.3f} s)")
    same = all(x.tobytes() == y.tobytes() for x, y in zip(ref.pages, res_small.pages))
    # the bake's own per-task cost: a nearly free irradiance, 1 vs ~n tasks
    cheap = _unoccluded_point
    ems, bi.emitters = bi.emitters, [{"position": [0.278, 0.5, 0.28],
                                      "intensity": [1.0, 1.0, 1.0]}]
    t_big = min(timed_bake(bi, serial, cheap, 10 ** 9)[0] for _ in range(a.repeat))
    runs = [timed_bake(bi, serial, cheap, 64) for _ in range(a.repeat)]
    t_small, r_small = min(runs, key=lambda x: x[0])
    bi.emitters = ems
    print(f"per-task overhead of the bake itself (unoccluded point light stand-in): "
          f"{(t_small - t_big) / (r_small.n_tasks - bi.n_faces + 1e-9) * 1e3:.2f} ms "
          f"({bi.n_faces} tasks: {t_big:.3f} s, {r_small.n_tasks} tasks: {t_small:.3f} s)")

    for w in (1, 2):
        t0 = time.perf_counter()
        with executors.ProcessExecutor(w) as ex:
            dt_first, res = timed_bake(bi, ex, irr, a.tasks)
            t_start = time.perf_counter() - t0
            warm = []
            for _ in range(a.repeat):
                dt, res2 = timed_bake(bi, ex, irr, a.tasks)
                warm.append(dt)
            t = time.perf_counter()
            for _ in range(20):
                ex.submit(executors.probe).result()
            rt = (time.perf_counter() - t) / 20
        same &= all(x.tobytes() == y.tobytes() == z.tobytes()
                    for x, y, z in zip(ref.pages, res.pages, res2.pages))
        print(f"pool {w} worker(s): first bake {t_start:.3f} s (pool start, input "
              f"file, tracer build included), warm {min(warm):.3f} s "
              f"({ref.texels / min(warm) / 1e3:.1f} ktexels/s); empty-call "
              f"round trip {rt * 1e3:.2f} ms")
    print(f"all runs bit-identical: {same}")
    print(f"sides: {ref.side.tolist()} two-sided faces: {ref.two_sided}")


if __name__ == "__main__":
    main()
