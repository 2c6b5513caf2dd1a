"""The command line's ``bake`` command: a .blend baked headless.

The options set the scene's settings, the estimate refuses a bake over the
memory budget or of over an hour without ``--yes``, the operator bakes (here or
on a farm), and files are written only where asked: ``--out``, ``--save`` (a
transaction with the maps: ``addon/cli_guard.py``), ``--preview``.
"""

import os
import time

import bpy

from .cli_common import (BLEND_EXTENSIONS, CommandError, check_target, open_input, require,
                         run_signalled, save_blend)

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
    check_target("--preview", path)


def cmd_bake(args):
    """Bake the scene's mesh objects headless.

    Files are written only where asked: ``--save`` writes the maps beside the .blend
    (``//shadow_maps/<scene>/``) and saves it, ``--out`` copies them into a folder,
    ``--preview`` renders a PNG. Without ``--save`` the maps stay packed in memory
    and nothing is written beside the input.
    """
    require(args.input, BLEND_EXTENSIONS)
    if args.out:
        _check_out_folder(args.out)
    if args.preview:
        _check_preview(args.preview)
    open_input(args.input)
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


def _every(seconds, what):
    """``progress(done, total)`` printing "<what>: done of total objects" at most every
    ``seconds`` (a line at least that often while many objects are read)."""
    said = [time.perf_counter()]

    def progress(done, total):
        if time.perf_counter() - said[0] >= seconds:
            print(f"shadow_maps: {what}: {done:,} of {total:,} objects", flush=True)
            said[0] = time.perf_counter()
    return progress


def _save_and_commit(signals, commit):
    """Save the .blend and commit its maps, signals held back until both are done."""
    signals.check()
    print(f"shadow_maps: saving {bpy.data.filepath}", flush=True)
    with signals.deferred():
        save_blend()
        commit()
    print(f"shadow_maps: saved {bpy.data.filepath}", flush=True)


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
    _, seconds, needed, text = estimates.summary(objects, settings, exact=True,
                                                 progress=_every(5.0, "estimating"))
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
    from . import directional, map_images, map_mode, results   # lazy: what this command needs
    from ..core import map_files   # lazy: what this command needs
    names = {map_images.image_name(settings, obj, bpy.context.scene) for obj in objects}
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
        run_signalled(args, bpy.ops.shadow_maps.bake_farm, scheduler=args.scheduler,
                       pack=not args.save)
    else:
        run_signalled(args, bpy.ops.shadow_maps.bake, pack=not args.save)
    r, w, o, lost = settings.last_bake_ledger
    if r + w + o > 0:
        print(f"shadow_maps: bounced light {100 * r:.2f} % received, {100 * w:.2f} % to the "
              f"world, {100 * o:.2f} % on surfaces not baked, {100 * lost:.2f} % lost",
              flush=True)
    if settings.last_bake_world_share > 0:
        print(f"shadow_maps: world light: {100 * settings.last_bake_world_share:.1f} % of "
              "the direct light", flush=True)
    if out_folder is not None:
        images = {map_images.image_name(settings, obj, bpy.context.scene):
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
