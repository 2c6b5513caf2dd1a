"""Closed furnaces on many-face geometry: texel means against E / (1 - rho).

    .venv/bin/python bench/bench_furnace.py [--scene atrium,stack] [--texels 0.5,0.25,0.1]
        [--albedo 0.5,0.8,0.95] [--threshold 1e-4]

Each scene (the procedural atrium, or the stacked-objects room of
``scenes.stacked_room``) is closed by an enclosing box, every material set to
albedo rho, and baked through the add-on's ``BakeSession`` (direct pass only, to
lay out the maps and choose the lit sides); then every baked texel starts at
radiance c and ``indirect.Indirect`` runs with the add-on's defaults to
``--threshold`` unshot light.  Printed per (scene, texel, albedo): texels, elements,
shots, the area-weighted texel mean of irradiance / pi over c / (1 - rho) minus 1
(the figure the furnace tests bound), the elements' mean, and the solver's
energy ledger (``Solver.ledger``: shares of the power shot that elements
received, left into the world, or were lost) and seconds.
"""
import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "sample_blends"))
sys.path.insert(0, os.path.join(ROOT, "tests", "blender"))
sys.path.insert(0, os.path.join(ROOT, "tests"))      # furnace: the harness

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def furnace_scene(name, rho):
    """Build scene ``name`` closed by an inward box, every material at albedo ``rho``."""
    import bpy
    import build_samples
    scene = build_samples.build_furnace(name, rho)
    return scene


def run(name, texel, rho, threshold, c=0.5):
    import bpy
    from shadow_maps.addon import bake_session, scene_io
    from shadow_maps.core import bake as core_bake
    from furnace import element_mean, furnace_indirect, texel_mean
    scene = furnace_scene(name, rho)
    s = scene.shadow_maps
    s.objects, s.texel_size, s.indirect = 'ALL', texel, False
    t0 = time.perf_counter()
    session = bake_session.BakeSession(bpy.context, scene_io.target_objects(bpy.context, 'ALL'))
    for _ in session.steps():
        pass
    res = session.run.result()
    bi = session.bake_input
    t1 = time.perf_counter()
    ind = furnace_indirect(bi, res, core_bake.Context(bi).tracer, c, threshold=threshold)
    for _ in ind.steps():
        pass
    got = texel_mean(ind)
    t2 = time.perf_counter()
    session.cancel()
    want = c / (1 - rho)
    sv = ind.solver
    ind.close()
    return dict(texels=int((ind.texels.area > 0).sum()), elements=len(ind.elements),
                shots=sv.shots, texel_err=got / want - 1,
                element_err=element_mean(ind) / want - 1, ledger=sv.ledger(),
                direct_s=t1 - t0, indirect_s=t2 - t1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="atrium,stack")
    ap.add_argument("--texels", default="0.5,0.25,0.1")
    ap.add_argument("--albedo", default="0.5,0.8,0.95")
    ap.add_argument("--threshold", type=float, default=1e-4)
    a = ap.parse_args()
    import _path  # noqa: F401  (the checkout as package shadow_maps)
    import shadow_maps
    shadow_maps.register()
    print(f"{'scene':>7} {'texel':>6} {'rho':>5} {'texels':>8} {'elem':>6} {'shots':>7} "
          f"{'texel err':>9} {'elem err':>9} {'received':>9} {'world':>7} {'other':>7} {'lost':>7} "
          f"{'set-up s':>8} {'indir s':>8}")
    for name in a.scene.split(","):
        for texel in (float(x) for x in a.texels.split(",")):
            for rho in (float(x) for x in a.albedo.split(",")):
                r = run(name, texel, rho, a.threshold)
                led = r["ledger"]
                print(f"{name:>7} {texel:6.3f} {rho:5.2f} {r['texels']:8d} {r['elements']:6d} "
                      f"{r['shots']:7d} {100 * r['texel_err']:+8.2f}% {100 * r['element_err']:+8.2f}% "
                      f"{100 * led['received']:8.2f}% {100 * led['world']:6.2f}% {100 * led['other']:6.2f}% "
                      f"{100 * led['lost']:6.2f}% {r['direct_s']:8.1f} {r['indirect_s']:8.1f}",
                      flush=True)


if __name__ == "__main__":
    main()
