"""Bake of the Cornell box: ours vs Cycles baking, time to the same error.

    .venv/bin/python bench/bench_bake_vs_cycles.py [--texel 0.01] [--reference-samples 2048]
        [--indirect]

Reference: a Cycles DIFFUSE bake (direct + color; with ``--indirect`` direct +
indirect + color, diffuse bounces unlimited, no clamping) into our ShadowMap UVs
at many samples; ours bakes direct light only, or with ``--indirect`` its
defaults (direct + inter-reflection).  Error: relative RMSE over the texels whose centre lies
on a surface (the light itself left out) away from chart borders; and the same without *contact*
texels, whose 3 x 3 neighbourhood in our map mixes exactly unlit texels with lit ones (a block
standing on the floor, walls running into each other).  There Cycles bakes the mean over the
texel, part of which is inside the other object; ours does the same where the light jumps (Edge
Samples, 3 x 3 points; with ``--edge-samples 1`` our map holds the value at the texel centre and
the two differ there by definition, not by error).  Cycles is then baked at 1, 2, 4, ... samples until its error is at
most ours; the time it needed is compared with ours, for both sets of texels.  Timings: ours,
the first bake (it also clusters and lays out the maps; the bakes after it, printed too, reuse
that); Cycles, the fastest of ``--repeat`` runs of each sample count.
"""
import argparse
import os
import resource
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "sample_blends"))
import _path  # noqa: E402,F401  (the checkout as package shadow_maps)

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import build_samples  # noqa: E402
import shadow_maps  # noqa: E402
from shadow_maps.addon import results, scene_io  # noqa: E402
from shadow_maps.core import uv_raster  # noqa: E402


def covered_texels(obj, width, height):
    """(H, W) bool: texel centres inside the object's ShadowMap UV triangles (tile 1001)."""
    mesh = obj.data
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers["ShadowMap"].data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2).astype(np.float64) * [width, height]
    mesh.calc_loop_triangles()
    loops = np.empty(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", loops)
    tris = uv[loops.reshape(-1, 3)]
    return uv_raster.coverage(tris, width, height, halfwidth=1e-3) > 0


def interior(mask):
    """Covered texels whose 8 neighbours are covered too (away from chart borders).

    At a chart border a Cycles bake and our map vertices sample different points
    (Cycles' texel footprint vs our exact map vertex / nearest face point), so the
    time-to-error comparison uses the interior; both figures are printed.
    """
    inner = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            inner[max(dy, 0):mask.shape[0] + min(dy, 0), max(dx, 0):mask.shape[1] + min(dx, 0)] &= \
                mask[max(-dy, 0):mask.shape[0] + min(-dy, 0), max(-dx, 0):mask.shape[1] + min(-dx, 0)]
    inner[[0, -1], :] = False
    inner[:, [0, -1]] = False
    return inner


def contact_free(ours, covered):
    """Texels whose 3 x 3 neighbourhood is not a mix of unlit (exactly 0) and lit ones."""
    Y = ours.sum(axis=-1)
    zero, lit = (Y == 0) & covered, (Y > 0) & covered
    H, W = Y.shape

    def any3(m):
        p = np.pad(m, 1)
        return np.any([p[dy:dy + H, dx:dx + W] for dy in range(3) for dx in range(3)], axis=0)
    return ~(any3(zero) & any3(lit))


def our_pages(obj):
    image = results.baked_image(obj)
    w, h = image.size
    px = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(px)
    return px.reshape(h, w, 4)[..., :3].astype(np.float64)


def setup_cycles_targets(objects, sizes):
    """Own material copy + active float image node per object; ShadowMap UV active."""
    images = {}
    for obj in objects:
        w, h = sizes[obj.name]
        image = bpy.data.images.new(f"cycles {obj.name}", w, h, float_buffer=True, alpha=False)
        images[obj.name] = image
        for slot in obj.material_slots:
            mat = slot.material.copy()
            slot.link = 'OBJECT'
            slot.material = mat
            node = mat.node_tree.nodes.new("ShaderNodeTexImage")
            node.image = image
            mat.node_tree.nodes.active = node
        obj.data.uv_layers.active = obj.data.uv_layers["ShadowMap"]
    return images


def cycles_bake(scene, objects, images, samples, seed=0, indirect=False, bounces=128):
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.seed = seed
    scene.cycles.max_bounces = scene.cycles.diffuse_bounces = bounces if indirect else 0
    scene.cycles.sample_clamp_direct = scene.cycles.sample_clamp_indirect = 0.0
    for o in scene.objects:
        o.select_set(o in objects)
    bpy.context.view_layer.objects.active = objects[0]
    t0 = time.perf_counter()
    passes = {'DIRECT', 'INDIRECT', 'COLOR'} if indirect else {'DIRECT', 'COLOR'}
    bpy.ops.object.bake(type='DIFFUSE', pass_filter=passes, margin=0, use_clear=True)
    seconds = time.perf_counter() - t0
    out = {}
    for name, image in images.items():
        w, h = image.size
        px = np.empty(w * h * 4, np.float32)
        image.pixels.foreach_get(px)
        out[name] = px.reshape(h, w, 4)[..., :3].astype(np.float64)
    return out, seconds


def rel_rmse(values, reference, masks):
    a = np.concatenate([values[k][m] for k, m in masks.items()])
    b = np.concatenate([reference[k][m] for k, m in masks.items()])
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, 1)) / np.mean(np.sum(b ** 2, 1))))


def time_to_error(runs, col, target, n_ref, ours_seconds):
    """Cycles' time to our error: log-log interpolation between the two runs
    around it, or an extrapolation with Cycles' noise ~ 1/sqrt(N) when no run
    reached it: e(N)^2 = c (1/N + 1/N_ref), the reference's own noise included
    (our error is compared without it)."""
    for k, run in enumerate(runs):
        if run[col] <= target:
            seconds = run[1]
            if k:
                (s0, e0), (s1, e1) = (runs[k - 1][1], runs[k - 1][col]), (run[1], run[col])
                f = (np.log(target) - np.log(e0)) / (np.log(e1) - np.log(e0))
                seconds = float(np.exp(np.log(s0) + f * (np.log(s1) - np.log(s0))))
            return (f"Cycles needs about {seconds:.2f} s for our error: ours is "
                    f"{seconds / ours_seconds:.1f}x faster")
    samples, seconds, error = runs[-1][0], runs[-1][1], runs[-1][col]
    c = error ** 2 / (1.0 / samples + 1.0 / n_ref)
    true2 = target ** 2 - c / n_ref
    if true2 <= 0:
        return ("our error is below the reference's own noise "
                f"({100 * np.sqrt(c / n_ref):.2f} %): use more reference samples")
    needed = c / true2
    est = seconds * needed / samples
    return (f"Cycles did not reach our error below a quarter of the reference samples; "
            f"extrapolated (noise ~ 1/sqrt(N), reference noise {100 * np.sqrt(c / n_ref):.2f} % "
            f"removed): about {needed:.0f} samples, {est:.1f} s: ours is "
            f"{est / ours_seconds:.1f}x faster")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--texel", type=float, default=0.01)
    parser.add_argument("--reference-samples", type=int, default=2048)
    parser.add_argument("--supersample", type=int, default=1,
                        help="our Texel Samples setting (1: map vertex values)")
    parser.add_argument("--edge-samples", type=int, default=None,
                        help="our Edge Samples setting (default: the scene's default)")
    parser.add_argument("--indirect", action="store_true",
                        help="direct + inter-reflection (ours: the scene's defaults)")
    parser.add_argument("--save", metavar="NPZ",
                        help="write ours, the reference and the masks per object to this .npz")
    parser.add_argument("--repeat", type=int, default=2,
                        help="bake ours and each Cycles run this many times; Cycles keeps the "
                        "fastest (timings on a shared machine vary by up to 2x)")
    parser.add_argument("--bounces", type=int, default=128,
                        help="with --indirect: diffuse bounces at most, both bakers")
    args = parser.parse_args()
    shadow_maps.register()
    try:
        scene = build_samples.build_cornell_box()
        scene.shadow_maps.objects = 'ALL'
        scene.shadow_maps.texel_size = args.texel
        scene.shadow_maps.supersample = args.supersample
        if args.edge_samples is not None:
            scene.shadow_maps.edge_samples = args.edge_samples
        scene.shadow_maps.indirect = args.indirect
        scene.shadow_maps.indirect_bounces = args.bounces
        # our first bake includes clustering, views and the atlas (Cycles bakes into the
        # UVs it made); a bake again reuses them: the ratio uses the first bake
        times = []
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            bpy.ops.shadow_maps.bake()
            times.append(time.perf_counter() - t0)
        ours_seconds = times[0]
        objects = [o for o in scene.objects if o.type == 'MESH' and o.name != "light"]
        ours = {o.name: our_pages(o) for o in objects}
        sizes = {o.name: results.baked_image(o).size[:] for o in objects}
        covered = {o.name: covered_texels(o, *sizes[o.name]) for o in objects}
        masks = {k: interior(m) for k, m in covered.items()}
        away = {k: m & contact_free(ours[k], covered[k]) for k, m in masks.items()}
        texels = sum(int(m.sum()) for m in masks.values())
        bpy.ops.shadow_maps.live_lighting()
        images = setup_cycles_targets(objects, sizes)
        reference, ref_seconds = cycles_bake(scene, objects, images, args.reference_samples,
                                             seed=1, indirect=args.indirect,
                                             bounces=args.bounces)
        ours_error = rel_rmse(ours, reference, masks)
        ours_away = rel_rmse(ours, reference, away)
        if args.save:
            np.savez_compressed(args.save, **{f"{k}/{n}": v for n in ours for k, v in (
                ("ours", ours[n]), ("reference", reference[n]), ("mask", masks[n]),
                ("covered", covered[n]))})
        for name, mask in masks.items():
            ratio = ours[name][mask].mean(axis=0) / reference[name][mask].mean(axis=0)
            edge = covered[name] & ~mask
            border = ours[name][edge].mean(axis=0) / reference[name][edge].mean(axis=0)
            print(f"  {name:12s} mean ours / reference (RGB): interior {np.round(ratio, 4)}, "
                  f"chart borders {np.round(border, 4)}")
        print(f"Cornell box, {args.texel * 100:g} cm texels, {texels} interior texels "
              f"(of {sum(int(m.sum()) for m in covered.values())} covered), "
              f"{sum(int(m.sum()) for m in away.values())} of them away from contacts")
        print(f"ours vs reference over all covered texels (chart borders included): "
              f"{100 * rel_rmse(ours, reference, covered):.2f} %")
        print(f"reference: Cycles {args.reference_samples} samples, {ref_seconds:.1f} s")
        print(f"ours (texel samples {args.supersample}"
              + (", direct + indirect" if args.indirect else ", direct") +
              f"): {ours_seconds:.2f} s (whole operator, first bake"
              + (f"; baked again: {min(times[1:]):.2f} s" if len(times) > 1 else "") +
              f"), relative RMSE {100 * ours_error:.2f} % "
              f"(away from contacts {100 * ours_away:.2f} %), peak memory of this process "
              f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
        runs = []
        samples = 1
        while samples <= args.reference_samples // 4:
            seconds = np.inf
            for _ in range(max(1, args.repeat)):
                baked, dt = cycles_bake(scene, objects, images, samples, seed=2,
                                        indirect=args.indirect, bounces=args.bounces)
                seconds = min(seconds, dt)
            runs.append((samples, seconds, rel_rmse(baked, reference, masks),
                         rel_rmse(baked, reference, away)))
            print(f"  Cycles {samples:5d} samples: {seconds:7.2f} s, relative RMSE "
                  f"{100 * runs[-1][2]:.2f} % (away from contacts {100 * runs[-1][3]:.2f} %)")
            if runs[-1][2] <= ours_error and runs[-1][3] <= ours_away:
                break
            samples *= 2
        for label, col, target in (("interior texels", 2, ours_error),
                                   ("away from contacts", 3, ours_away)):
            print(f"{label}: " + time_to_error(runs, col, target, args.reference_samples,
                                               ours_seconds))
    finally:
        shadow_maps.unregister()


if __name__ == "__main__":
    main()
