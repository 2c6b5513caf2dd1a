"""Command line: ``blender -b -c shadow_maps <command> ...``.

The same commands run from a plain Python with the bpy wheel through
``scripts/shadow_maps_cli.py``. Every command returns exit code 0 on success
and 1 with a one-line reason on failure (``shadow_maps: error: ...`` naming the
file, object or option, never a traceback): options are checked where they are
parsed (finite, in range), and one guard in :func:`main` turns whatever else goes
wrong into that line. Files are written only where the command line asks.
"""

import argparse
import math
import os
import sys

import bpy

from .limits import SCENE

CLI_ID = "shadow_maps"
BLEND_EXTENSIONS = (".blend",)
HTF_EXTENSIONS = (".htf", ".hpf")


class CommandError(Exception):
    """A failure the user can act on; printed as one line."""


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line (``shadow_maps: error: ...``), not usage + exit."""

    def error(self, message):
        raise CommandError(f"{message} (see {self.prog} --help)")


def _number(kind, low=None, high=None, low_open=False):
    """An argparse ``type``: a finite ``kind`` (int or float) in [low, high] (low
    excluded with ``low_open``); the message names the range, argparse the option."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{'a whole number' if kind is int else 'a number'} is needed, got {text!r}")
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"a finite number is needed, got {text!r}")
        if (low is not None and (value <= low if low_open else value < low)) or (
                high is not None and value > high):
            if high is None:
                bound = f"above {low:g}" if low_open else f"at least {low:g}"
            else:
                bound = f"from {low:g} to {high:g}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {text!r}")
        return value
    parse.__name__ = kind.__name__      # argparse's "invalid <name> value" wording
    return parse


def _setting(name, kind=None, low=None):
    """:func:`_number` with the limits of scene setting ``name`` (``addon/limits.py``);
    ``low`` replaces the lowest value (``--bounces 0``: direct only)."""
    lim = SCENE[name]
    kind = kind or (int if lim.integer else float)
    high = lim.high if math.isfinite(lim.high) else None
    return _number(kind, lim.low if low is None else low, high)


def _limit(name):
    return SCENE[name]


def _ext(path):
    return os.path.splitext(path)[1].lower()


def _open_input(path):
    """Load a .blend (replacing the session) or import an HTF/HPF into an empty one."""
    if not os.path.isfile(path):
        raise CommandError(f"{path}: no such file")
    ext = _ext(path)
    if ext in BLEND_EXTENSIONS:
        try:
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)
        except RuntimeError as error:   # empty, not a .blend, truncated
            raise CommandError(f"{path}: cannot be opened as a .blend file "
                               f"({_first_line(error)})") from None
    elif ext in HTF_EXTENSIONS:
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        _run_operator(bpy.ops.import_scene.htf, filepath=os.path.abspath(path))
    else:
        raise CommandError(f"{path}: expected a .blend, .htf or .hpf file")


def _first_line(error):
    """The one line that says what went wrong: a report's first line, or the last
    line of a Python traceback that an operator let through."""
    lines = [l.strip() for l in str(error).strip().splitlines() if l.strip()]
    # Blender's report prefix only ("Error: ..."), never "ValueError: " cut to "Value"
    lines = [l[len("Error: "):] if l.startswith("Error: ") else l for l in lines]
    if any("Traceback" in l for l in lines):
        lines = lines[-1:]
    return lines[0] if lines else type(error).__name__


def _run_operator(op, **kwargs):
    """Run an operator, turning its error reports into a CommandError."""
    try:
        result = op(**kwargs)
    except RuntimeError as error:  # bpy raises RuntimeError carrying the ERROR report
        raise CommandError(_first_line(error)) from None
    if 'FINISHED' not in result:
        raise CommandError(f"{op.idname_py()} was cancelled")
    return result


def _run_signalled(args, op, **kwargs):
    """:func:`_run_operator`; a signal that arrived inside it (Blender turns the
    exception into an error report) is the cancel it was."""
    signals = getattr(args, "signals", None)
    try:
        result = _run_operator(op, **kwargs)
    except CommandError:
        if signals is not None:
            signals.check()
        raise
    if signals is not None:
        signals.check()
    return result


def _save_blend(path=None):
    """Save the session as ``path`` (None: where it was opened from), without the
    ``.blend1`` backup Blender would write beside it (a file nobody asked for);
    never through a link."""
    target = path or bpy.data.filepath
    _check_target("saving", target)
    bpy.context.preferences.filepaths.save_version = 0
    try:
        if path is None:
            bpy.ops.wm.save_mainfile(compress=False)
        else:
            bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(path), compress=False)
    except RuntimeError as error:       # a full disk reads "... Success" in Blender's words
        raise CommandError(f"{target}: the .blend could not be saved "
                           f"({_first_line(error)}); check the free disk space and that "
                           "the folder may be written (nothing was changed)") from None


def _write_output(path):
    ext = _ext(path)
    if ext in BLEND_EXTENSIONS:
        _save_blend(path)
    elif ext in HTF_EXTENSIONS:
        _run_operator(bpy.ops.export_scene.htf, filepath=os.path.abspath(path),
                      triangulate=ext == ".htf")
    else:
        raise CommandError(f"{path}: expected a .blend, .htf or .hpf output")


def cmd_convert(args):
    """HTF/HPF <-> .blend (and .blend -> .blend, .htf -> .hpf)."""
    _open_input(args.input)
    _write_output(args.output)
    print(f"shadow_maps: wrote {args.output}")


def _require(path, extensions):
    if not os.path.isfile(path):
        raise CommandError(f"{path}: no such file")
    if _ext(path) not in extensions:
        raise CommandError(f"{path}: expected one of {', '.join(extensions)}")


def _load_htf(path):
    from ..core import htf   # lazy: what this command needs
    try:
        return htf.load(path)
    except htf.HTFError as error:
        raise CommandError(str(error)) from None


def _all_meshes_operator(op, **kwargs):
    """Run a Shadow Maps operator on every mesh object of the open .blend."""
    bpy.context.scene.shadow_maps.objects = 'ALL'
    _run_operator(op, **kwargs)


def cmd_cluster(args):
    """htfclust: give adjacent polygons within -w degrees one face index."""
    _require(args.input, HTF_EXTENSIONS + BLEND_EXTENSIONS)
    output = args.output or args.input
    _check_target("cluster: the output", output)
    if _ext(args.input) in HTF_EXTENSIONS:
        from ..core import cluster, htf   # lazy: what this command needs
        soup = _load_htf(args.input)
        result = cluster.cluster_polygons(
            soup.points, soup.poly_offsets, soup.poly_indices, args.angle, args.epsilon,
            materials=soup.face_material[soup.poly_face], keep_materials=args.keep_materials)
        out = htf.PolygonSoup.grouped(soup.points, soup.poly_offsets, soup.poly_indices,
                                      result.face, soup.face_material[soup.poly_face],
                                      radiosity=soup.radiosity)
        htf.dump(out, output)
        print(f"shadow_maps: {result.n_faces} faces "
              f"({len(result.degenerate)} degenerate polygons) -> {output}")
        return
    _open_input(args.input)
    settings = bpy.context.scene.shadow_maps
    settings.cluster_angle = math.radians(args.angle)       # degrees on the command line
    settings.cluster_epsilon = args.epsilon
    settings.keep_materials = args.keep_materials
    _all_meshes_operator(bpy.ops.shadow_maps.cluster)
    _save_blend(output)
    print(f"shadow_maps: clustered -> {output}")


def cmd_views(args):
    """htffac: one view per face, written as <input>.fac (HTF) or into the .blend."""
    _require(args.input, HTF_EXTENSIONS + BLEND_EXTENSIONS)
    if _ext(args.input) in HTF_EXTENSIONS:
        from ..core import fac, views   # lazy: what this command needs
        output = args.output or os.path.splitext(args.input)[0] + ".fac"
        _check_target("views: the output", output)     # a planted link, before the work
        soup = _load_htf(args.input)
        # The report's files: Y up, winding detected from the solid's signed volume.
        result = views.compute_views(soup.points, soup.poly_offsets, soup.poly_indices,
                                     soup.poly_face, args.epsilon,
                                     max_resolution=args.max_resolution, up=(0.0, 1.0, 0.0),
                                     winding="auto", n_faces=soup.n_faces)
        fac.write(output, result)
        print(f"shadow_maps: {result.n_faces} views -> {output}")
        return
    if args.epsilon < _limit("texel_size").low:
        raise CommandError(f"argument -e: a .blend's texel size must be at least "
                           f"{_limit('texel_size').low:g}, "
                           f"got {args.epsilon!r}")
    _open_input(args.input)
    settings = bpy.context.scene.shadow_maps
    settings.texel_size, settings.max_resolution = args.epsilon, args.max_resolution
    _all_meshes_operator(bpy.ops.shadow_maps.views)
    output = args.output or args.input
    _save_blend(output)
    print(f"shadow_maps: views and ShadowMap UVs -> {output}")


def render_preview(path, resolution=256):
    """Render the scene camera with Eevee to a PNG (what a user sees after the bake)."""
    scene = bpy.context.scene
    if scene.camera is None:
        raise CommandError("the scene has no camera for the preview")
    engines = {item.identifier for item in
               bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items}
    scene.render.engine = 'BLENDER_EEVEE_NEXT' if 'BLENDER_EEVEE_NEXT' in engines else 'BLENDER_EEVEE'
    scene.render.resolution_x = scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    scene.render.filepath = os.path.abspath(path)
    bpy.ops.render.render(write_still=True)


def _check_out_folder(path):
    """--out must be a folder we may write, or nothing yet under one (checked before
    any work; the message names the folder, not the .blend)."""
    if os.path.lexists(path) and not os.path.isdir(path):
        raise CommandError(f"--out {path}: exists and is not a folder: name a folder "
                           "(it is created when missing)")
    existing = os.path.abspath(path)
    while not os.path.isdir(existing) and os.path.dirname(existing) != existing:
        existing = os.path.dirname(existing)
    if not os.access(existing, os.W_OK | os.X_OK):
        raise CommandError(f"--out {path}: {existing} is not writable: name a folder you "
                           "can write")


def _check_preview(path):
    """--preview: a file we may write, found before the bake (not after it)."""
    if os.path.isdir(path):
        raise CommandError(f"--preview {path}: is a folder: name a .png file")
    _check_target("--preview", path)


def _check_target(option, path):
    from ..core import safe_write   # lazy: what this command needs
    try:
        safe_write.check_target(path)
    except OSError as error:
        raise CommandError(f"{option} {path}: {error}") from None


def cmd_bake(args):
    """Bake the scene's mesh objects headless.

    Files are written only where asked: ``--save`` writes the maps beside the .blend
    (``//shadow_maps/<scene>/``) and saves it, ``--out`` copies them into a folder,
    ``--preview`` renders a PNG. Without ``--save`` the maps stay packed in memory
    and nothing is written beside the input.
    """
    _require(args.input, BLEND_EXTENSIONS)
    if args.out:
        _check_out_folder(args.out)
    if args.preview:
        _check_preview(args.preview)
    _open_input(args.input)
    args.signals.check()
    if not args.save:
        return _bake(args)
    from . import cli_guard   # lazy: what this command needs
    from ..core import map_files   # lazy: what this command needs
    signals = args.signals
    path = bpy.data.filepath
    try:
        with cli_guard.bake_lock(path):
            cli_guard.settle(path)
            with cli_guard.saved_bake(path, signals) as commit:
                _bake(args, after=lambda: _save_and_commit(signals, commit))
    except map_files.MapFileError as error:
        raise CommandError(str(error)) from None


def _save_and_commit(signals, commit):
    """Save the .blend and commit its maps, signals held back until both are done."""
    signals.check()
    with signals.deferred():
        _save_blend()
        commit()
    print(f"shadow_maps: saved {bpy.data.filepath}")


def _bake(args, after=None):
    """The bake of :func:`cmd_bake` on the open .blend; ``after()`` (the save) once the
    maps and ``--out`` are written, before ``--preview``."""
    settings = bpy.context.scene.shadow_maps
    settings.objects = 'ALL'
    if args.texel_size is not None:
        settings.texel_size = args.texel_size
    if args.quality is not None:
        settings.shadow_quality = args.quality
    if args.direct_only:
        settings.indirect = False
    if args.no_world:
        settings.use_world = False
    if args.bounces is not None:
        settings.indirect, settings.indirect_bounces = args.bounces > 0, max(1, args.bounces)
    if args.unshot is not None:
        settings.indirect_threshold = args.unshot
    if args.atlas is not None:
        settings.atlas_scope = args.atlas.upper()
    if args.form_factors is not None:
        settings.form_factors = args.form_factors.upper()
    if args.maps is not None:
        settings.map_mode = args.maps.upper()
    if args.live_specular:
        if settings.map_mode == 'RADIANCE':
            raise CommandError("--live-specular: only with lighting maps (--maps lighting; "
                               f"{args.input} bakes radiance maps)")
        settings.live_specular = True
    if args.directional:
        if settings.map_mode == 'RADIANCE':
            raise CommandError("--directional: only with lighting maps (--maps lighting; "
                               f"{args.input} bakes radiance maps)")
        settings.directional = True
    from . import estimates, scene_io   # lazy: what this command needs
    bpy.context.window_manager.shadow_maps_progress.cancel = False
    args.signals.check()
    objects = scene_io.target_objects(bpy.context, 'ALL', bakeable=True)
    if not objects:
        raise CommandError(f"{args.input}: nothing to bake (no visible mesh object)")
    _, seconds, needed, text = estimates.summary(objects, settings, exact=True)
    print(f"shadow_maps: {len(objects)} object(s), {text}", flush=True)
    budget = (args.memory_limit * 2**30) if args.memory_limit else estimates.memory_budget()
    if needed > budget:
        raise CommandError(f"the bake needs about {needed / 2**30:.1f} GiB, over the memory "
                           f"budget of {budget / 2**30:.1f} GiB: raise --texel-size")
    if seconds > estimates.LONG_BAKE and not args.yes:
        raise CommandError(f"the bake would take about {estimates.human_seconds(seconds)}: "
                           "raise --texel-size, or pass --yes to bake anyway")
    if args.save and not bpy.data.filepath:
        raise CommandError("--save needs a .blend input")
    from . import bake_session, directional, map_images, map_mode, results   # lazy: what this command needs
    from ..core import map_files   # lazy: what this command needs
    names = {bake_session.image_name(settings, obj, bpy.context.scene) for obj in objects}
    if map_mode.resolve(settings, objects) == 'LIGHTING' and settings.directional:
        names |= {directional.direction_name(name) for name in names}
    out_folder = None
    if args.out:
        out_folder = map_files.MapFolder(args.out, blend=os.path.basename(bpy.data.filepath))
        try:     # refuse before the bake, not after it
            out_folder.check_names(names)
        except map_files.MapFileError as error:
            raise CommandError(f"--out: {error}") from None
    if args.scheduler:
        from ..core import task_cache   # lazy: what this command needs
        if args.online_mode and not bpy.app.online_access_override:
            bpy.context.preferences.system.use_online_access = True
        if not bpy.app.online_access:
            raise CommandError("online access is disabled: pass --online-mode to bake on "
                               f"the farm at {args.scheduler}")
        if args.cache_dir:
            os.environ[task_cache.ENV_VAR] = os.path.abspath(args.cache_dir)
        import logging        # Dask's own tracebacks of a lost scheduler: the one line says it
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        _run_signalled(args, bpy.ops.shadow_maps.bake_farm, scheduler=args.scheduler,
                       pack=not args.save)
    else:
        _run_signalled(args, bpy.ops.shadow_maps.bake, pack=not args.save)
    r, w, o, lost = settings.last_bake_ledger
    if r + w + o > 0:
        print(f"shadow_maps: bounced light {100 * r:.2f} % received, {100 * w:.2f} % to the "
              f"world, {100 * o:.2f} % on surfaces not baked, {100 * lost:.2f} % lost",
              flush=True)
    if settings.last_bake_world_share > 0:
        print(f"shadow_maps: world light: {100 * settings.last_bake_world_share:.1f} % of "
              "the direct light", flush=True)
    if out_folder is not None:
        images = {bake_session.image_name(settings, obj, bpy.context.scene):
                  results.baked_image(obj) for obj in objects}
        images.update({directional.direction_name(n): directional.direction_image(i)
                       for n, i in list(images.items())})
        try:      # the names planned before the bake (an image's own name may be cut short)
            map_images.write_images(out_folder,
                                 {n: i for n, i in images.items() if i is not None})
        except map_files.MapFileError as error:
            raise CommandError(f"--out: {error}") from None
        except OSError as error:
            raise CommandError(f"--out {args.out}: the maps could not be written "
                               f"({error.strerror or error})") from None
        print(f"shadow_maps: maps -> {args.out}")
    if after is not None:
        after()
    if args.preview:
        render_preview(args.preview)
        print(f"shadow_maps: preview -> {args.preview}")


def cmd_export_gltf(args):
    """A baked .blend as glTF 2.0 with its maps (``addon/gltf_export.py``)."""
    _require(args.input, BLEND_EXTENSIONS)
    if _ext(args.output) not in (".glb", ".gltf"):
        raise CommandError(f"{args.output}: expected a .glb or .gltf output")
    folder = os.path.dirname(os.path.abspath(args.output))
    if not os.path.isdir(folder):
        raise CommandError(f"{args.output}: the folder {folder} does not exist")
    _open_input(args.input)
    from . import gltf_export   # lazy: what this command needs
    try:
        report = gltf_export.export_gltf(bpy.context, args.output, form=args.form.upper(),
                                         exposure=args.exposure, hdr=args.hdr)
    except gltf_export.ExportError as error:
        raise CommandError(f"{args.input}: {error}") from None
    for line in report["warnings"]:
        print(f"shadow_maps: warning: {line}", flush=True)
    for name, fraction in report["clipped"].items():
        if fraction > 0.01:
            print(f"shadow_maps: warning: '{name}': {100 * fraction:.1f} % of the texels "
                  f"clip at exposure {args.exposure:g}", flush=True)
    print(f"shadow_maps: {report['objects']} baked object(s), {report['images']} map "
          f"image(s), form {args.form} -> {args.output}")
    for path in report["hdr"]:
        print(f"shadow_maps: HDR map -> {path}")


def build_parser():
    parser = _Parser(
        prog="blender -b -c shadow_maps",
        description="Shadow Maps: bake diffuse radiosity into textures (Jacob 1993).")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("convert", help="convert between .blend and HTF/HPF")
    p.add_argument("input", help=".blend, .htf or .hpf")
    p.add_argument("output", help=".blend, .htf (triangulated) or .hpf")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("cluster", help="htfclust: group polygons into faces")
    p.add_argument("input", help=".htf/.hpf (rewritten with the faces) or .blend")
    p.add_argument("output", nargs="?", help="default: overwrite the input")
    p.add_argument("-w", dest="angle", type=_setting("cluster_angle"), default=1.0,
                   help="largest normal difference inside a face, degrees (default 1)")
    p.add_argument("-e", dest="epsilon", type=_setting("cluster_epsilon"), default=1e-5,
                   help="weld distance for shared vertices (default 1e-5)")
    p.add_argument("--keep-materials", action="store_true",
                   help="never put polygons of different materials in one face")
    p.set_defaults(func=cmd_cluster)

    p = sub.add_parser("views", help="htffac: one projection view per face")
    p.add_argument("input", help=".htf/.hpf (writes <input>.fac) or .blend (ShadowMap UVs)")
    p.add_argument("output", nargs="?", help=".fac path (HTF input) or .blend path")
    p.add_argument("-e", dest="epsilon", type=_number(float, 0.0, low_open=True),
                   default=0.05,
                   help="texel size: distance between map vertices (default 0.05)")
    p.add_argument("--max-resolution", type=_setting("max_resolution"), default=2048,
                   help="largest map side in texels (default 2048)")
    p.set_defaults(func=cmd_views)

    p = sub.add_parser("bake", help="bake direct light into shadow maps")
    p.add_argument("input", help=".blend file")
    p.add_argument("--texel-size", type=_setting("texel_size"),
                   help=f"metres between map vertices (at least {_limit('texel_size').low:g})")
    p.add_argument("--quality", type=_setting("shadow_quality"),
                   help=f"shadow quality, {_limit('shadow_quality').low:g} to "
                   f"{_limit('shadow_quality').high:g} (default: the scene's)")
    p.add_argument("--direct-only", action="store_true",
                   help="no inter-reflection (default: the scene's Indirect Light setting)")
    p.add_argument("--no-world", action="store_true",
                   help="leave out the world's light (background, HDRI, sky)")
    p.add_argument("--bounces", type=_setting("indirect_bounces", low=0),
                   help=f"indirect bounces at most, 0 to {_limit('indirect_bounces').high:g} "
                   "(0 = direct only)")
    p.add_argument("--unshot", type=_setting("indirect_threshold"), help="stop bouncing "
                   "when the light not yet distributed that will land on a surface is below "
                   f"this fraction of the first bounce's, {_limit('indirect_threshold').low:g}"
                   f" to {_limit('indirect_threshold').high:g} (default 0.01)")
    p.add_argument("--form-factors", choices=("auto", "analytic", "hemicube"),
                   help="how bounced light finds its receivers (default: the scene's)")
    p.add_argument("--maps", choices=("auto", "radiance", "lighting"),
                   help="what the maps store: radiance (the light leaving the surfaces, "
                   "shown as it is), lighting (the light arriving, multiplied with the "
                   "materials' own colours at display time) or auto (lighting where a "
                   "material's colour is textured, else radiance); default: the scene's")
    p.add_argument("--live-specular", action="store_true",
                   help="lighting maps: keep the materials' specular lobes live in Eevee")
    p.add_argument("--directional", action="store_true",
                   help="lighting maps: also bake the direct light's direction, so that "
                   "normal maps and bump respond to it")
    p.add_argument("--out", metavar="FOLDER",
                   help="write the maps as OpenEXR files into this folder (created when "
                   "missing; files it holds that Shadow Maps did not write are never "
                   "replaced)")
    p.add_argument("--save", action="store_true",
                   help="save the .blend, maps as //shadow_maps/<scene>/*.exr beside it; "
                   "without --save nothing is written beside the input")
    p.add_argument("--preview", help="render the scene camera with Eevee to this PNG")
    p.add_argument("--yes", action="store_true",
                   help="bake even when the estimate says it takes over an hour")
    p.add_argument("--memory-limit", type=_number(float, 0.0, low_open=True),
                   help="GiB the bake may use (default 80%% "
                   "of this machine's memory)")
    p.add_argument("--scheduler", metavar="tcp://host:port",
                   help="bake on this Dask farm scheduler instead of locally (docs/farm.md)")
    p.add_argument("--online-mode", action="store_true",
                   help="allow network access for --scheduler (Blender's online access)")
    p.add_argument("--cache-dir", help="farm task cache folder (default: the user cache "
                   "folder, or $SHADOW_MAPS_CACHE)")
    p.add_argument("--atlas", choices=("object", "scene"),
                   help="one atlas per object, or the whole scene's maps in shared "
                   "atlas images (default: the scene's)")
    p.set_defaults(func=cmd_bake)

    p = sub.add_parser("export-gltf", help="a baked .blend as glTF 2.0 with its maps "
                       "(docs/gltf.md)")
    p.add_argument("input", help="baked .blend file")
    p.add_argument("output", help=".glb (binary) or .gltf (JSON, files beside it)")
    p.add_argument("--form", choices=("unlit", "lightmap"), default="unlit",
                   help="unlit: the maps as base colour of KHR_materials_unlit materials "
                   "(any viewer); lightmap: the materials kept, the maps as MOZ_lightmap "
                   "(needs lighting maps); default unlit")
    p.add_argument("--exposure", type=_number(float, -16.0, 16.0), default=0.0,
                   help="stops the maps are scaled by before the 8-bit sRGB encoding "
                   "(default 0)")
    p.add_argument("--hdr", action="store_true",
                   help="also write the float maps as OpenEXR files beside the output")
    p.set_defaults(func=cmd_export_gltf)
    return parser


def main(argv):
    """Run one command. Returns the process exit code."""
    from .cli_guard import Cancelled, Signals   # lazy: what this command needs
    parser = build_parser()
    args = None
    signals = Signals()
    try:
        signals.install()
        args = parser.parse_args(argv)
        args.signals = signals
        args.func(args)
        signals.check()
    except SystemExit as exit_:        # --help
        return int(exit_.code or 0) and 1
    except CommandError as error:
        if signals.received is not None:
            return _cancelled(signals.received)
        return _error(str(error))
    except Cancelled as cancel:
        return _cancelled(cancel.signum)
    except KeyboardInterrupt:
        return _cancelled(signals.received or 2)
    except Exception as error:         # anything else: one line, never a traceback
        if signals.received is not None:
            return _cancelled(signals.received)
        where = getattr(args, "input", None)
        text = f"{type(error).__name__}: {_first_line(error)}"
        return _error(f"{where}: {text}" if where else text)
    finally:
        signals.restore()
    return 0


def _cancelled(signum):
    """Print "cancelled"; returns 128 + the signal's number (130 SIGINT, 143 SIGTERM)."""
    print("shadow_maps: cancelled", file=sys.stderr, flush=True)
    return 128 + int(signum)


def _error(message):
    """Print the one-line reason; returns exit code 1."""
    line = " ".join(str(message).split()) or "failed"
    print(f"shadow_maps: error: {line}", file=sys.stderr, flush=True)
    return 1


_handle = []  # the registration handle Blender gives back (needed to unregister)


def register():
    if hasattr(bpy.utils, "register_cli_command"):
        _handle.append(bpy.utils.register_cli_command(CLI_ID, main))


def unregister():
    while _handle:
        bpy.utils.unregister_cli_command(_handle.pop())
