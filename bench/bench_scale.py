"""How the bake scales on an architectural scene, and how it compares with Cycles.

    .venv/bin/python bench/bench_scale.py [--texels 0.23,0.06,0.034] [--compare 0.23,0.06]
        [--spp 64,256,1024] [--reference-spp 2048] [--size 200] [--workers N]
        [--bounces 16] [--albedo rho]

Scene: the procedural atrium of ``sample_blends/atrium.py`` (about 104,000
triangles in 50 objects: columns, arches, balusters, a fountain, spheres; a
sun through the roof opening, a rectangular area light, a point light; black
world), built fresh in Blender (the bpy module).

For each texel size, in a process of its own (so that its peak memory is its
own): a bake with the scene's defaults (direct + inter-reflection) through
the add-on's ``BakeSession``, the operator's path, and printed: texels, faces,
seconds per phase (layout: faces, charts, maps; direct; indirect: set-up,
solve, texel stage), the images written, and the peak resident memory of the
bake's process, of its largest worker process, and of both together (``all MB``:
sampled every 0.25 s over the process tree, the figure the 4 GB target is about;
``all at``: the phase it was reached in, and this process's own MB then).

``--compare T1,T2``: at each texel size T, our bake, then Cycles into the same
``ShadowMap`` UVs (DIFFUSE bake, direct + indirect + colour, per-object float
images of our maps' sizes, the same margin) at each ``--spp``; every set of
maps is shown the same way (our images and Emission display, their pixels
replaced by Cycles', rendered by Eevee from the scene camera) and compared with
a path-traced Cycles render of the live scene (``--reference-spp``, rendered as
two halves of seeds 0 and 1: their mean, and half their difference as the
reference's own noise, printed with our error net of it), all with
``--bounces`` diffuse bounces, over the pixels that show one flat face of one
object (``tests/blender/render_compare.py``): relative RMSE and mean per
channel.  Timings are the bakes' own (ours the operator from the scene to its
images written; Cycles' the ``object.bake`` call). Last, the time Cycles needs to
reach our error (log-log between the bracketing sample counts, ``time_to_error``)
and its ratio to our time.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "sample_blends"))
sys.path.insert(0, os.path.join(ROOT, "tests", "blender"))


def _peak_mb():
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return own, kids


def _tree_rss_mb(pid="self"):
    """Resident MB of a process and all its descendants now (Linux /proc; 0 elsewhere)."""
    total = 0.0
    try:
        with open(f"/proc/{pid}/status") as fh:
            total = next(int(x.split()[1]) for x in fh if x.startswith("VmRSS")) / 1024
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as fh:
                total += sum(_tree_rss_mb(c) for c in fh.read().split())
    except (OSError, StopIteration):
        pass
    return total


def _own_rss_mb():
    try:
        with open("/proc/self/status") as fh:
            return next(int(x.split()[1]) for x in fh if x.startswith("VmRSS")) / 1024
    except (OSError, StopIteration):
        return 0.0


class _TreePeak:
    """Largest resident MB of this process and its workers together, sampled every
    0.25 s in a thread (the bake's process and its pool peak at different times);
    ``phase`` (set by the caller) is recorded with it, and this process's own share."""

    def __init__(self):
        import threading
        self.peak, self._stop = 0.0, threading.Event()
        self.phase, self.peak_phase, self.peak_own = None, None, 0.0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.wait(0.25):
            now = _tree_rss_mb()
            if now > self.peak:
                self.peak, self.peak_phase = now, self.phase
                self.peak_own = _own_rss_mb()

    def stop(self):
        self._stop.set()
        self._thread.join()
        return max(self.peak, _tree_rss_mb())


def atrium_scene(texel, workers, albedo=None):
    """The atrium built fresh in this Blender, every object baked at ``texel``
    (``albedo``: every surface that grey); also bench_rays.py's scene."""
    import bpy  # noqa: F401
    import build_samples
    scene = build_samples.build_atrium()
    if albedo is not None:              # every surface one grey (a white interior)
        for mat in bpy.data.materials:
            if mat.node_tree and "Principled BSDF" in mat.node_tree.nodes:
                mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = \
                    (albedo, albedo, albedo, 1.0)
    settings = scene.shadow_maps
    settings.objects = 'ALL'
    settings.texel_size = texel
    return scene


def bake_once(texel, workers):
    """One bake (this process): the figures as a dict."""
    import _path  # noqa: F401  (the checkout as package shadow_maps)
    import bpy
    import shadow_maps
    from shadow_maps.addon import bake_session, scene_io
    shadow_maps.register()
    scene = atrium_scene(texel, workers)
    objects = scene_io.target_objects(bpy.context, 'ALL')
    n_tris = sum(len(o.data.polygons) for o in objects)
    t0 = time.perf_counter()
    tree = _TreePeak()
    session = bake_session.BakeSession(bpy.context, objects, workers=workers)
    times, phase, t_phase = {}, None, time.perf_counter()
    last_print = time.perf_counter()
    for done, total in session.steps():
        now = time.perf_counter()
        if session.phase != phase:
            if phase is not None:
                times[phase] = times.get(phase, 0.0) + now - t_phase
            phase, t_phase = session.phase, now
            tree.phase = phase
        if now - last_print > 30:
            print(f"  ... {session.phase} {done}/{total} after {now - t0:.0f} s", flush=True,
                  file=sys.stderr)
            last_print = now
    now = time.perf_counter()
    times[phase] = times.get(phase, 0.0) + now - t_phase
    t_write = time.perf_counter()
    tree.phase = "WRITE"
    result = session.finish()
    write = time.perf_counter() - t_write
    ind = getattr(session, "indirect", None)
    own, kids = _peak_mb()
    together = tree.stop()
    out = dict(texel=texel, texels=int(result.texels), faces=int(session.bake_input.n_faces),
               polygons=n_tris, objects=len(objects),
               prepare=session.prepare_seconds, layout=times.get('LAYOUT', 0.0),
               direct=times.get('DIRECT', 0.0),
               indirect_setup=times.get('PREPARE', 0.0), solve=times.get('INDIRECT', 0.0),
               texel_stage=times.get('GATHER', 0.0), write=write,
               total=time.perf_counter() - t0, peak_mb=own, workers_peak_mb=kids,
               together_peak_mb=together, peak_phase=tree.peak_phase,
               peak_own_mb=tree.peak_own)
    if ind is not None:
        out.update(elements=len(ind.elements), patches=int(ind.solver.n_patches),
                   shots=int(ind.solver.shots), form_factors=ind.form_factors,
                   corrected=int(ind.near_pairs), unshot=float(ind.unshot_fraction))
    return out


def _cycles_bake(scene, objects, samples, bounces, margin):
    """A Cycles DIFFUSE bake (direct + indirect + colour) of every object into a float
    image of its map's size in the ShadowMap UVs: (seconds, {name: (H, W, 3)})."""
    import bpy
    import numpy as np
    from shadow_maps.addon import results
    targets, originals = {}, {}
    for obj in objects:
        w, h = results.baked_image(obj).size[:]
        image = bpy.data.images.new(f"cycles {obj.name}", w, h, float_buffer=True, alpha=False)
        targets[obj.name] = image
        originals[obj.name] = [slot.material for slot in obj.material_slots]
        for slot in obj.material_slots:
            mat = slot.material.copy()
            node = mat.node_tree.nodes.new("ShaderNodeTexImage")
            node.image = image
            mat.node_tree.nodes.active = node
            slot.material = mat
        obj.data.uv_layers.active = obj.data.uv_layers["ShadowMap"]
    c = scene.cycles
    scene.render.engine = 'CYCLES'
    c.device, c.samples, c.use_denoising, c.use_adaptive_sampling, c.seed = 'CPU', samples, \
        False, False, 3
    c.max_bounces = c.diffuse_bounces = bounces
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    for o in scene.objects:
        o.select_set(o in objects)
    bpy.context.view_layer.objects.active = objects[0]
    t0 = time.perf_counter()
    bpy.ops.object.bake(type='DIFFUSE', pass_filter={'DIRECT', 'INDIRECT', 'COLOR'},
                        margin=margin, margin_type='EXTEND', use_clear=True)
    seconds = time.perf_counter() - t0
    out = {}
    for obj in objects:
        image = targets[obj.name]
        w, h = image.size
        px = np.empty(w * h * 4, np.float32)
        image.pixels.foreach_get(px)
        out[obj.name] = px.reshape(h, w, 4)
        for slot, mat in zip(obj.material_slots, originals[obj.name]):   # the user's again
            copy, slot.material = slot.material, mat
            bpy.data.materials.remove(copy)
        bpy.data.images.remove(image)
    return seconds, out


def compare(texel, spp_list, reference_spp, size, workers, bounces, albedo=None):
    """Ours and Cycles' bakes against a path-traced render (this process)."""
    import _path  # noqa: F401
    import bpy
    import numpy as np
    import shadow_maps
    import render_compare as rc
    from shadow_maps.addon import results
    shadow_maps.register()
    scene = atrium_scene(texel, workers, albedo)
    scene.shadow_maps.indirect_bounces = bounces
    objects = [o for o in scene.objects if o.type == 'MESH']
    t0 = time.perf_counter()
    bpy.ops.shadow_maps.bake()
    ours_seconds = time.perf_counter() - t0
    texels = scene.shadow_maps.last_bake_texels
    ours = {}
    for o in objects:
        image = results.baked_image(o)
        if len(getattr(image, "tiles", [])) > 1:
            raise SystemExit(f"{o.name}'s maps take several pages: use a larger texel size")
        px = np.empty(image.size[0] * image.size[1] * 4, np.float32)
        image.pixels.foreach_get(px)
        ours[o.name] = px
    mask = rc.comparison_mask(scene, size, set())
    ours_img, _ = rc.render_linear(scene, rc.eevee_engine(), size, samples=16)
    bpy.ops.shadow_maps.live_lighting()
    # the reference in two halves of other seeds: their mean, and its own noise (half
    # their difference: what a reference of this many samples adds to every error)
    halves = [rc.render_linear(scene, 'CYCLES', size, samples=max(1, reference_spp // 2),
                               max_bounces=bounces, seed=seed) for seed in (0, 1)]
    reference = 0.5 * (halves[0][0] + halves[1][0])
    ref_seconds = halves[0][1] + halves[1][1]
    ref_noise = 0.5 * rc.relative_rmse(halves[0][0], halves[1][0], mask)[0]
    rows = [("ours", ours_seconds) + rc.relative_rmse(ours_img, reference, mask)]
    baked = []
    for spp in spp_list:
        seconds, maps = _cycles_bake(scene, objects, spp, bounces, int(scene.shadow_maps.margin))
        baked.append((spp, seconds, maps))
    bpy.ops.shadow_maps.baked_lighting()
    for spp, seconds, maps in baked:           # shown as ours are: our images, their pixels
        for o in objects:
            px = maps[o.name].copy()
            px[..., 3] = 1.0
            results.baked_image(o).pixels.foreach_set(px.ravel())
        img, _ = rc.render_linear(scene, rc.eevee_engine(), size, samples=16)
        rows.append((f"Cycles {spp} spp", seconds) + rc.relative_rmse(img, reference, mask))
    return dict(texel=texel, texels=int(texels), size=size, reference_spp=reference_spp,
                bounces=bounces, reference_seconds=ref_seconds, reference_noise=ref_noise,
                rows=[dict(name=r[0], seconds=r[1], rmse=r[2], mean=list(map(float, r[3])),
                           pixels=r[4]) for r in rows])


def _child(args, flag, value):
    cmd = [sys.executable, os.path.abspath(__file__), flag, str(value),
           "--spp", args.spp, "--reference-spp", str(args.reference_spp),
           "--size", str(args.size), "--workers", str(args.workers),
           "--bounces", str(args.bounces)] + (
               ["--albedo", str(args.albedo)] if args.albedo is not None else [])
    out = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
    if out.returncode != 0:
        raise SystemExit(f"bench_scale: {flag} {value} failed (exit {out.returncode})")
    for line in out.stdout.splitlines()[::-1]:
        if line.startswith("{"):
            return json.loads(line)
    raise SystemExit(f"bench_scale: {flag} {value} printed no result")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--texels", default="0.23,0.06,0.034",
                    help="texel sizes in metres, one bake each (default: about 1e5, 1.3e6 "
                    "and 4e6 texels)")
    ap.add_argument("--compare", default="",
                    help="texel sizes of the comparison with Cycles, comma-separated "
                    "(default: off)")
    ap.add_argument("--spp", default="64,256,1024")
    ap.add_argument("--reference-spp", type=int, default=2048)
    ap.add_argument("--size", type=int, default=200, help="render size in pixels")
    ap.add_argument("--workers", type=int, default=0, help="worker processes (0: all cores)")
    ap.add_argument("--bounces", type=int, default=16,
                    help="--compare: diffuse bounces of ours, Cycles' bakes and the reference")
    ap.add_argument("--albedo", type=float, default=None,
                    help="--compare: every material's base colour this grey (default: "
                    "the atrium's own colours)")
    ap.add_argument("--one", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--cmp", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None or args.cmp is not None:
        if args.one is not None:
            out = bake_once(args.one, args.workers)
        else:
            spp = [int(x) for x in args.spp.split(",") if x]
            out = compare(args.cmp, spp, args.reference_spp, args.size, args.workers,
                          args.bounces, args.albedo)
        print(json.dumps(out), flush=True)
        os._exit(0)          # the bpy module can crash while it tears down
    print(f"atrium (sample_blends/atrium.py); cpu_count {os.cpu_count()}, "
          f"load {os.getloadavg()[0]:.2f}", flush=True)
    if args.texels:
        print(f"{'texel':>7} {'texels':>9} {'faces':>6} {'layout':>7} {'direct':>7} "
              f"{'ind.set':>7} {'solve':>6} {'texel':>6} {'write':>6} {'total':>7} "
              f"{'tex/s':>7} {'peak MB':>8} {'workers':>8} {'all MB':>7} {'all at':>13}  "
              "indirect", flush=True)
        for texel in (float(x) for x in args.texels.split(",") if x):
            r = _child(args, "--one", texel)
            indirect = (f"{r['elements']} elements, {r['patches']} patches, "
                        f"{r['form_factors']}, {r['shots']} shots, {r['corrected']} corrected "
                        f"pairs" if "elements" in r else "")
            print(f"{100 * texel:6.1f}c {r['texels']:9d} {r['faces']:6d} "
                  f"{r['prepare'] + r['layout']:7.1f} {r['direct']:7.1f} "
                  f"{r['indirect_setup']:7.1f} {r['solve']:6.1f} {r['texel_stage']:6.1f} "
                  f"{r['write']:6.1f} {r['total']:7.1f} {r['texels'] / r['direct']:7.0f} "
                  f"{r['peak_mb']:8.0f} {r['workers_peak_mb']:8.0f} {r['together_peak_mb']:7.0f} "
                  f"{str(r['peak_phase'])[:7]:>7} {r['peak_own_mb']:5.0f}  "
                  f"{indirect}", flush=True)
    for texel in (float(x) for x in args.compare.split(",") if x):
        r = _child(args, "--cmp", texel)
        print(f"\nagainst Cycles path traced ({r['reference_spp']} spp, {r['bounces']} bounces, "
              f"{r['size']} px, {r['reference_seconds']:.0f} s), {r['texels']} texels "
              f"({100 * r['texel']:.1f} cm), pixels showing one flat face:")
        for row in r["rows"]:
            mean = " ".join(f"{100 * m:+.2f}" for m in row["mean"])
            print(f"  {row['name']:18s} {row['seconds']:8.1f} s   relative RMSE "
                  f"{100 * row['rmse']:5.2f} %   mean {mean} %   ({row['pixels']} px)")
        ours, cycles = r["rows"][0], r["rows"][1:]
        noise = r["reference_noise"]
        net = max(0.0, ours["rmse"] ** 2 - noise ** 2) ** 0.5
        print(f"  the reference's own noise {100 * noise:.2f} % (half the RMSE between its two "
              f"halves, seeds 0 and 1); ours net of it {100 * net:.2f} %")
        seconds, how = time_to_error(ours["rmse"], [(c["seconds"], c["rmse"]) for c in cycles])
        print(f"  Cycles' time to reach our error ({100 * ours['rmse']:.2f} %): "
              f"{seconds:.1f} s ({how}); ratio to our time: {seconds / ours['seconds']:.2f}",
              flush=True)


def time_to_error(target, runs):
    """Seconds Cycles needs for relative RMSE ``target``, interpolated on log-log
    between the two runs (seconds, rmse) that bracket it; beyond them, extrapolated
    from the nearest two (with one run, along error ~ time^-1/2).

    Returns (seconds, how): how is 'interpolated' or says why it is a guess."""
    import math
    runs = sorted(runs)
    if len(runs) == 1:
        t, e = runs[0]
        return t * (e / target) ** 2, "extrapolated, error ~ time^-1/2"
    pairs = list(zip(runs, runs[1:]))
    inside = [p for p in pairs if min(p[0][1], p[1][1]) <= target <= max(p[0][1], p[1][1])
              and p[0][1] != p[1][1]]
    if inside:
        ((t0, e0), (t1, e1)), how = inside[0], "interpolated"
    else:
        ((t0, e0), (t1, e1)), how = (pairs[0] if target > runs[0][1] else pairs[-1]), \
            "extrapolated"
        if e1 >= e0:
            return math.inf, "Cycles' error no longer falls with samples"
    slope = (math.log(t1) - math.log(t0)) / (math.log(e1) - math.log(e0))
    return math.exp(math.log(t0) + slope * (math.log(target) - math.log(e0))), how

if __name__ == "__main__":
    main()
