"""One bake, from the scene to images on the objects, in steps that can be cancelled.

The operator (modal in the UI, synchronous in background mode) and the CLI drive
a :class:`BakeSession`: creating it reads the scene into arrays (nothing in the
scene changes), ``steps`` runs the layout and the core's passes, ``finish`` writes
everything at once — faces, ``ShadowMap`` UVs, the layout record, the images, the
material hook-up. Cancelling before ``finish`` leaves the scene exactly as it was.
"""

import json
import math
import time

import bpy
import numpy as np

from . import directional as addon_directional
from . import map_mode as map_modes
from . import bake_snapshot, display_mesh, map_images, map_sampler, materials, results
from . import farm as addon_farm
from . import light_groups
from . import bake_scene, instance_blocks, mesh_layout, scene_io
from .bake_checks import (BakeError, check_collected, check_map_store, check_settings,
                          unbakeable, with_faces)
from ..core import bake as core_bake
from ..core import environment as core_environment
from ..core import executors
from ..core import indirect as core_indirect
from ..core import lighting_maps as core_lighting
from ..core import map_files
from ..core import texels as core_texels
from ..core import layout as core_layout
from ..core import light_groups as core_light_groups
from ..core import two_sided as core_two_sided


#: Below this many sample points a bake runs in Blender's process (no worker start-up;
#: measured on 2 cores: a fresh pool is as fast from about 9,000 texels, 15 % faster at 20,000).
SMALL_BAKE_TEXELS = 8192
#: From this many texels the indirect pass spreads its form factors over worker processes.
INDIRECT_POOL_TEXELS = 4096


def read_surfaces(obj):
    return [materials.surface_of(m) for m in materials.object_materials(obj)]


class BakeSession:
    """A bake of ``objects`` (mesh objects) with the scene's settings.

    Parameters
    ----------
    context : bpy.types.Context
    objects : list of bpy.types.Object
    executor : core.executors.Executor, optional
        Default: a local process pool (preferences' worker count).
    farm : str or dict, optional
        Bake on a Dask farm instead (``addon.farm.connect``: scheduler
        address, or ``addon.farm.settings()``); a farm that cannot be used
        is a BakeError, never a local bake.
    """

    def __init__(self, context, objects, executor=None, workers=0, farm=None, pack=False,
                 instancers=None):
        self.scene = context.scene
        self.settings = self.scene.shadow_maps
        self.workers = workers
        self.objects = list(objects)
        self.warnings = []
        #: called with a progress line every :attr:`line_seconds` while the maps are
        #: written (the command line prints it), or None
        self.on_line = None
        self.line_seconds = 5.0
        self._said = time.perf_counter()
        if not self.objects:
            raise BakeError("nothing to bake: no mesh, curve or text object selected")
        check_settings(self.settings, self.objects)
        # where the maps go: files beside a saved .blend, else packed (``pack``: always)
        self.blend_filepath = '' if pack else bpy.data.filepath
        # empties whose collection instances get maps (core/instances.py)
        if instancers is None:
            instancers = bake_scene.target_instancers(context, self.settings.objects)
        # what the maps hold: the Maps setting, Automatic decided by the materials
        self.lighting = map_modes.resolve(self.settings, self.objects, instancers) == 'LIGHTING'
        self.directional = addon_directional.wanted(self.settings, self.lighting)
        check_map_store(self.settings, self.scene, self.objects, instancers, self.directional,
                        self.blend_filepath)
        executors.release_freed_memory()          # the bake's arrays: back when freed
        t0 = time.perf_counter()
        depsgraph = context.evaluated_depsgraph_get()
        self.objects, self.warnings = with_faces(self.objects, depsgraph), unbakeable(context)
        if not self.objects:
            raise BakeError("nothing to bake: the objects have no faces")
        try:
            data = bake_scene.collect_scene(depsgraph, self.objects, read_surfaces,
                                          instancers)
        except ValueError as error:
            raise BakeError(str(error)) from None
        check_collected(self.objects, data)
        self.warnings += data["warnings"]
        # objects whose modifiers change the topology: their evaluated mesh's arrays,
        # for the display helper that carries their UVs (addon/display_mesh.py)
        self._evaluated = [m["evaluated"] for m in data["receiver_mesh"]]
        self.blocks = data["blocks"]
        self._instance_entries = data["instances"]
        self._helpers, self._old_helpers = {}, None
        # each emitter's and triangle's light group (the light groups' bakes,
        # addon/light_groups.py, read them)
        emitters, groups, self.tri_group, self.world_seconds = bake_scene.bake_emitters(
            depsgraph, self.scene, data, self.settings.use_world, self.warnings)
        self.emitter_group = groups
        self.group_pages = None
        if not emitters:
            raise BakeError("no emitters: the scene has no light, no emissive material "
                            "and no world light")
        # the scene as read (dropped once laid out: `layout_steps`) and its emitters
        self.scene_data, self.emitters = data, emitters
        self.farm = None
        self._own_executor = None
        self._executor = executor
        if executor is None and farm is not None:
            try:
                self._executor = self.farm = addon_farm.connect(farm)
            except addon_farm.FarmError as error:
                raise BakeError(str(error)) from None
            self._own_executor = self._executor
        self.run = None
        self.layout = None
        self._snapshot = None
        self._live_specular = bool(getattr(self.settings, "live_specular", False))
        self.phase, self.unshot = 'LAYOUT', 1.0
        self.prepare_seconds = time.perf_counter() - t0
        self.started = time.perf_counter()
        self.phase_started = self.started

    @property
    def map_mode(self):
        """'RADIANCE' or 'LIGHTING': what the maps of this bake hold."""
        return 'LIGHTING' if getattr(self, "lighting", False) else 'RADIANCE'

    @property
    def live_specular(self):
        return self._live_specular

    @property
    def total(self):
        """Texels of the direct pass (0 until the layout is done)."""
        return self.run.total if self.run is not None else 0

    def layout_steps(self):
        """Faces, charts, views, atlas and the bake's tasks: yields (step, steps)."""
        data, settings = self.scene_data, self.settings
        n = len(self.objects) + 2
        # Faces: the object's own clustering when it has one, else cluster now (in memory).
        arrays = []
        for k, (obj, mesh) in enumerate(zip(self.objects, data["receiver_mesh"])):
            arrays.append((mesh["points"], mesh["offsets"], mesh["indices"],
                           instance_blocks.mesh_faces(mesh, settings)))
            yield k + 1, n
        self.layout, inputs = mesh_layout.build_layout(self.objects, settings, arrays=arrays)
        self.faces = inputs["object_faces"]
        self.inputs = inputs
        yield n - 1, n

        tri_face = bake_scene.receiver_faces(data, inputs, len(self.objects))
        if self.blocks:
            self.layout = instance_blocks.block_layouts(
                self.blocks, self.layout, self.inputs, settings, len(self.objects), data,
                tri_face)
        self.bake_input = bake_scene.bake_input(data, tri_face, self.layout, self.emitters,
                                                settings, inputs["face_object"])
        self.scene_data = None
        # lighting maps: the direct pass bakes E / pi on white surfaces (core/lighting_maps.py)
        self.direct_input = (core_lighting.white_input(self.bake_input) if self.lighting
                             else self.bake_input)
        if self.directional:          # the white bake's light vectors (core/directional.py)
            self.direct_input.directional = True
        self._direct_result = None
        executor = self._executor
        if executor is None:
            # Starting worker processes costs about half a second: small bakes run here.
            points = self.bake_input.n_texels() * self.bake_input.supersample ** 2
            # the indirect pass starts a pool anyway: the direct pass uses it too
            pooled = settings.indirect and self.bake_input.n_texels() >= INDIRECT_POOL_TEXELS
            small = points < SMALL_BAKE_TEXELS and not pooled
            executor = (executors.SerialExecutor() if small
                        else executors.ProcessExecutor(self.workers or None))
            self._own_executor = executor
        self.run = core_bake.Bake(self.direct_input, executor, quality=settings.shadow_quality)
        yield n, n

    def steps(self, timeout=None):
        """Yield (done, total) as the bake proceeds.

        :attr:`phase` says what the numbers count: ``'LAYOUT'`` (faces, charts,
        maps: steps), ``'DIRECT'`` texels, then (with ``settings.indirect``)
        ``'PREPARE'`` (the indirect pass's texels, elements, patches and first
        factors, per mille), ``'INDIRECT'`` (one yield per batch of shots;
        :attr:`unshot` is the fraction of the first bounce not yet distributed)
        and ``'GATHER'`` (texel refinement, done/total in per mille).
        ``timeout=0`` never waits (for a modal operator's timer ticks).
        """
        self.phase = 'LAYOUT'
        self.phase_started = time.perf_counter()
        if self.run is None:
            yield from self.layout_steps()
        self.phase = 'DIRECT'
        self.phase_started = time.perf_counter()
        yield from self.run.steps(timeout=timeout)
        if self.run.cancelled:
            return
        self._two_sided()
        if not self.settings.indirect:
            yield from self._visible_steps()
            yield from self._group_steps(timeout)
            self.phase = 'DONE'
            return
        self.phase = 'PREPARE'
        self.phase_started = time.perf_counter()
        settings = self.settings
        context = self.bake_context()
        self.indirect = core_indirect.Indirect(
            self.bake_input, self.direct_result(), context.tracer,
            threshold=settings.indirect_threshold, bounces=settings.indirect_bounces,
            ambient=settings.indirect_ambient, executor=self.indirect_executor(),
            quality=settings.shadow_quality,
            form_factors=settings.form_factors.lower(),
            hemicube_res=2 * (settings.hemicube_resolution // 2), lazy=True)
        yield 0, 1000
        for fraction in self.indirect.setup_steps():
            yield int(500 * fraction), 1000
        for fraction in self.indirect.factor_steps():
            yield 500 + int(500 * fraction), 1000
        self.phase = 'INDIRECT'
        self.phase_started = time.perf_counter()
        self.unshot = self.indirect.unshot_fraction
        yield 0, 1000
        for _ in self.indirect.steps():
            self.unshot = self.indirect.unshot_fraction
            yield 0, 1000
        self.phase = 'GATHER'
        self.phase_started = time.perf_counter()
        for fraction in self.indirect.texel_steps():
            yield int(1000 * fraction), 1000
        yield from self._group_steps(timeout)
        self.phase = 'DONE'

    def group_labels(self):
        """The light groups of this bake's emitters (sorted labels; '' for none)."""
        bi = self.group_base[0] if getattr(self, "group_base", None) else self.bake_input
        return core_light_groups.labels(bi, self.emitter_group, self.tri_group)

    def _group_steps(self, timeout=None):
        """The light groups' bakes (`light_groups.session_steps`)."""
        return light_groups.session_steps(self, timeout)

    def _two_sided(self):
        """Faces lit on both sides that can be seen from both get a back face with its
        own map (`core/two_sided.py`): the input, the direct result and the layout
        (every map packed anew, a second UV map) are replaced; nothing changes when
        no face needs one.  Objects whose modifiers change the topology keep one
        side (their UVs go through the display helper, which carries one map)."""
        self.back_of = np.zeros(0, np.int64)
        if getattr(self, "_split_done", False):
            return
        self._split_done = True
        # the light groups' bakes start from the input and result before back faces
        # (group_base: (input, direct result))
        self.group_base = (self.direct_input, self.run.result())
        if self.blocks:            # the blocks' copies keep their places: no repacking
            return
        settings, inputs = self.settings, self.inputs
        face_object = inputs["face_object"]
        allowed = np.array([self._evaluated[k] is None for k in range(len(self.objects))],
                           bool)[face_object]
        groups = face_object if settings.atlas_scope == 'OBJECT' else None
        bi2, result2, back_of = core_two_sided.split(
            self.direct_input, self.run.result(), allowed, margin=settings.margin,
            atlas_size=settings.atlas_size, groups=groups)
        if not len(back_of):
            return
        self.back_of = back_of
        self.layout = core_layout.with_back_faces(
            self.layout, inputs["points"], inputs["offsets"], inputs["indices"],
            bi2.views, bi2.atlas, back_of)
        if self.direct_input is self.bake_input:
            self.bake_input = bi2
        else:                                  # lighting maps: the white bake ran
            self.bake_input = core_two_sided.with_back_faces(self.bake_input, back_of,
                                                             bi2.views, bi2.atlas)
        self.direct_input = bi2
        self._direct_result = None
        self.run.adopt(result2)
        inputs["face_object"] = np.concatenate([face_object, face_object[back_of]])

    def _visible_steps(self):
        """Direct light only: find the texels whose map vertex looks out from inside
        geometry (they show a neighbour's light, as with inter-reflection).

        With the direct run's tracer and face index when it ran here.  It runs all of
        ``texels_steps`` but the gap light: the donors depend on the burial rays at
        the cells' centroids (border cells), on burial and on the visible areas (the
        tie-break among equally hidden neighbours), so none of it can go without
        changing which neighbour a texel shows."""
        self.phase = 'VISIBLE'
        self.phase_started = time.perf_counter()
        context = self.bake_context()
        tracer = context.tracer
        if tracer is None:
            return
        yield 0, 1000
        faces = None if len(getattr(self, "back_of", ())) else context.faces
        gen = core_texels.texels_steps(self.direct_input, self.run.result(), tracer,
                                       faces=faces, gap=False,
                                       quality=self.settings.shadow_quality)
        try:
            while True:
                yield int(1000 * next(gen)), 1000
        except StopIteration as stop:
            self.visible = stop.value

    def direct_result(self):
        """The direct pass's result in radiance terms (the indirect pass's start):
        the bake's own, or in lighting mode the radiance made of the white bake
        (`core.lighting_maps.radiance_result`)."""
        if not self.lighting:
            return self.run.result()
        if self._direct_result is None:
            self._direct_result = core_lighting.radiance_result(self.bake_input,
                                                                self.run.result())
        return self._direct_result

    def bake_context(self):
        """The direct run's :class:`core.bake.Context` when its tasks ran in this
        process (its tracer is built already), else a new one."""
        ctx = getattr(self.run, "context", None)
        return ctx if ctx is not None else core_bake.Context(self.bake_input)

    def indirect_executor(self):
        """The indirect pass's executor: the farm or the local pool the direct pass
        used, or a pool started for it when the direct pass ran here (a small bake)."""
        ex = getattr(self.run, "executor", None) if self.run is not None else None
        if isinstance(ex, executors.ProcessExecutor) or (ex is not None and ex is self.farm):
            return ex
        if self.bake_input.n_texels() < INDIRECT_POOL_TEXELS:
            return None
        self._indirect_pool = executors.ProcessExecutor(self.workers or None)
        return self._indirect_pool

    def eta(self, done):
        """Seconds left in the current phase, from its rate so far (None when unknown)."""
        phase = getattr(self, "phase", 'DIRECT')
        if phase == 'INDIRECT':
            # unshot light falls about geometrically with the work done
            u0, u, goal = 1.0, max(self.unshot, 1e-12), self.settings.indirect_threshold
            if u >= u0 or u <= goal:
                return None
            elapsed = time.perf_counter() - self.phase_started
            return elapsed * math.log(u / goal) / math.log(u0 / u)
        if phase == 'GROUPS':
            return None
        if phase in ('GATHER', 'PREPARE', 'VISIBLE'):
            elapsed = time.perf_counter() - self.phase_started
            return None if done <= 0 else elapsed * (1000 - done) / done
        if phase == 'LAYOUT':
            return None
        elapsed = time.perf_counter() - self.phase_started
        return None if done <= 0 else elapsed * (self.total - done) / done

    def pages(self, final=True):
        """Pages to write: the direct bake's, plus the indirect light when it ran
        (``final=False``: the indirect light shot so far, interpolated;
        :func:`core.indirect.bake_pages`)."""
        return core_indirect.bake_pages(self.bake_input, self.run.result(),
                                        getattr(self, "indirect", None),
                                        getattr(self, "visible", None), self.lighting, final)

    def cancel(self):
        """Stop the bake; nothing has been written to the scene."""
        if self.run is not None:
            self.run.cancel()
        self._shutdown()

    def _shutdown(self):
        if self._own_executor is not None:
            self._own_executor.shutdown()
            self._own_executor = None
        pool, self._indirect_pool = getattr(self, "_indirect_pool", None), None
        if pool is not None:
            pool.shutdown()
        ind = getattr(self, "indirect", None)
        if ind is not None:
            ind.close()

    # -- writing into the scene ------------------------------------------------
    def preview(self):
        """Show the bake so far on the objects (direct light, indirect shot so far).

        The first call records what the objects held (:meth:`rollback` puts it
        back); images are packed, nothing is written to disk until :meth:`finish`.
        """
        if self._snapshot is None:
            self._snapshot = bake_snapshot.Snapshot(self.objects + self._prototypes())
            self._empty_keys = [(e, {k: e[k] for k in (map_sampler.UV_SHIFT,
                                                       bake_scene.INSTANCER_KEY) if k in e})
                                for block in self.blocks for e in block["empties"]]
        self._write(self.pages(final=False), final=False)

    def rollback(self):
        """Undo :meth:`preview`: the objects, materials and images as before the bake."""
        self.cancel()
        if self._snapshot is not None:
            self._snapshot.restore()
            self._snapshot = None
            for empty, kept in getattr(self, "_empty_keys", ()):
                for key in (map_sampler.UV_SHIFT, bake_scene.INSTANCER_KEY):
                    if key in kept:
                        empty[key] = kept[key]
                    else:
                        empty.pop(key, None)

    def finish(self):
        """Write faces, UVs, layout records, images and hook-ups. Returns the BakeResult.

        Stopped during the indirect pass, the maps hold the light shot so far.
        """
        self._said = time.perf_counter()
        if self.on_line is not None:
            self.on_line(f"writing the maps of {len(self.objects):,} object(s)")
        try:
            result = self.run.result()
        finally:
            self._shutdown()          # the workers' memory back before the pages
        pages = self.pages(final=True)
        self._write(pages, final=True)
        if self._snapshot is not None:
            self._snapshot.release()
            self._snapshot = None
        settings = self.settings
        settings.last_bake_seconds = time.perf_counter() - self.started + self.prepare_seconds
        settings.last_bake_texels = int(result.texels)
        settings.last_bake_map_mode = self.map_mode
        settings.last_bake_group_seconds = getattr(self, "group_seconds", 0.0)
        settings.last_bake_world_share = 0.0
        ind = getattr(self, "indirect", None)
        led = ind.solver.ledger() if ind is not None and hasattr(ind, "solver") else None
        settings.last_bake_ledger = ((led["received"], led["world"], led["other"], led["lost"])
                                     if led and led["shot"] > 0 else (0.0, 0.0, 0.0, 0.0))
        if any(getattr(e, "kind", "") == core_environment.KIND for e in self.emitters):
            t_share = time.perf_counter()
            settings.last_bake_world_share = core_environment.bake_world_share(
                self.bake_input, result, core_bake.Context(self.bake_input).tracer,
                core_bake.default_irradiance(), settings.shadow_quality)
            self.world_seconds += time.perf_counter() - t_share
        if self.farm is not None:
            self.warnings += self.farm.trust_warnings()
        if result.two_sided:
            self.warnings.append(f"{len(result.two_sided)} face(s) of closed solids (or "
                                 "of objects whose modifiers change the topology) are lit "
                                 "on both sides; the side with more light was baked")
        return result

    def ledger_text(self):
        """The last bake's energy ledger as one line ('' when nothing was shot)."""
        r, w, o, lost = self.settings.last_bake_ledger
        if r + w + o == 0:
            return ""
        return (f"bounced light {100 * r:.2f} % received, {100 * w:.2f} % to the world, "
                f"{100 * o:.2f} % on surfaces not baked, {100 * lost:.2f} % lost")

    def _write(self, pages_data, final):
        """Images first (and, when final, their files: all or none), then the scene.
        A failure before the scene is touched removes the new images (BakeError for a
        file that may not be written)."""
        layout, inputs, settings = self.layout, self.inputs, self.settings
        records = [mesh_layout.layout_record(layout, inputs, k, settings)
                   for k in range(len(self.objects))]
        names = [map_images.image_name(settings, obj, self.scene) for obj in self.objects]
        block_names = [map_images.block_image_name(settings, block["collection"], self.scene)
                       for block in self.blocks]
        images = {}
        two = getattr(layout, "loop_uv_back", None) is not None
        dir_data = addon_directional.session_pages(self, final) if self.directional else None
        plans = ([(name, [p for p, _, _ in record["pages"]])
                  for name, record in zip(names, records)]
                 + [(name, block["pages"]) for name, block in zip(block_names, self.blocks)])
        scratch = map_images.open_scratch()      # one scratch scene for all pages
        try:
            for done, (name, pages) in enumerate(plans):
                if name in images:
                    continue
                if final:
                    self._say(f"writing the maps: {done:,} of {len(plans):,} images made")
                if settings.atlas_scope == 'SCENE':
                    pages = list(range(layout.atlas.n_pages))
                sizes = [tuple(map(int, layout.atlas.page_sizes[p])) for p in pages]
                images[name] = map_images.new_atlas_image(
                    name + (" (new)" if final else " (preview)"), sizes,
                    [pages_data[p] for p in pages])
                images[name][results.IMAGE_MODE_KEY] = self.map_mode
                if self.blocks and (settings.atlas_scope == 'SCENE' or name in block_names):
                    images[name][map_sampler.INSTANCED_KEY] = 1
                if two:
                    images[name][map_sampler.TWO_SIDED_KEY] = 1
                if dir_data is not None:     # beside it, stored and renamed with it
                    addon_directional.add_image(images, name, sizes, dir_data, pages, final)
                if final and self.group_pages is not None:
                    light_groups.add_images(self, images, name, sizes, pages)
            if final:
                map_images.store_images(images, self.blend_filepath, self.scene.name,
                                        lambda k, n: self._say(f"writing the maps: {k:,} "
                                                               f"of {n:,} files written"))
        except BaseException as error:
            for image in images.values():
                if results.alive(image):
                    bpy.data.images.remove(image)
            if isinstance(error, map_files.MapFileError):
                raise BakeError(str(error)) from None
            if isinstance(error, OSError):
                where = f" to {error.filename}" if error.filename else ""
                raise BakeError(f"the maps could not be written{where} "
                                f"({error.strerror or error}): check the free disk space "
                                "and that the folder may be written (nothing was "
                                "changed)") from None
            raise
        finally:
            scratch.close()
        hook_warnings = self.warnings if final else []
        if self._old_helpers is None:          # the helpers before this bake
            self._old_helpers = [display_mesh.helper_of(obj)
                                 for obj in self.objects + self._prototypes()]
        index = results.MaterialIndex()          # one pass over the materials, not N
        for k, obj in enumerate(self.objects):
            if final:
                self._say(f"writing the maps: {k:,} of {len(self.objects):,} objects "
                          "hooked up")
            start, stop = inputs["loop_ranges"][k]
            mesh = self._layout_mesh(k, obj)
            scene_io.write_face_attribute(mesh, self.faces[k])
            scene_io.write_uv_map(mesh, layout.loop_uv[start:stop])
            back = mesh.uv_layers.get(scene_io.BACK_UV_MAP)
            if two:
                scene_io.write_uv_map(mesh, layout.loop_uv_back[start:stop],
                                      scene_io.BACK_UV_MAP)
            elif back is not None:              # an earlier two-sided bake's
                mesh.uv_layers.remove(back)
            mesh[mesh_layout.LAYOUT_KEY] = json.dumps(records[k])
            # (drops a previous preview's materials)
            results.hook_up(obj, images[names[k]], mode=self.map_mode,
                            specular=self.live_specular, warnings=hook_warnings, index=index)
            mesh.update()
        instance_blocks.write_blocks(self.blocks, block_names, images, settings,
                                     self._instance_entries, self._helpers, self.map_mode,
                                     self.live_specular, hook_warnings, index)
        index.release()              # its templates (a failure above leaves them unused)
        if final:
            for obj, old in zip(self.objects + self._prototypes(), self._old_helpers):
                if old is not None and old != display_mesh.helper_of(obj):
                    display_mesh.remove_helper(old)
            display_mesh.drop_group_if_unused()
            # the earlier bake's images, unused now: removed in one walk of the file
            # (one removal each made a rebake of N objects quadratic), then the names
            old = [bpy.data.images.get(name) for name in images]
            addon_directional.remove_images([o for o, image in zip(old, images.values())
                                             if o is not None and o != image and o.users == 0])
            for k, (name, image) in enumerate(images.items()):
                self._say(f"writing the maps: {k:,} of {len(images):,} maps named")
                image.name = name
                results.rename_materials(image, index)

    def _say(self, text):
        """``on_line(text)`` when :attr:`line_seconds` have passed since the last line
        (or since :meth:`finish` began)."""
        if self.on_line is not None and time.perf_counter() - self._said >= self.line_seconds:
            self.on_line(text)
            self._said = time.perf_counter()

    def _prototypes(self):
        """The objects of the instanced collections whose instances get maps."""
        return [obj for block in getattr(self, "blocks", ()) for obj in block["objects"]]

    def _layout_mesh(self, k, obj):
        """The mesh that gets object ``k``'s faces, UVs and layout record: a display
        helper made (once per session) of its evaluated mesh when its modifiers change
        the topology, else its own mesh (an earlier bake's helper is detached; it goes
        when the bake is final)."""
        raw = self._evaluated[k]
        if raw is None:
            if display_mesh.helper_of(obj) is not None or display_mesh.modifiers_of(obj):
                display_mesh.detach(obj)
                obj.pop(display_mesh.DISPLAY_KEY, None)
            return obj.data
        helper = self._helpers.get(k)
        if helper is None:
            helper = self._helpers[k] = display_mesh.make_helper(obj, *raw)
        obj[display_mesh.DISPLAY_KEY] = helper
        if obj.type == 'MESH':                  # an earlier bake's, on the original corners
            mesh_layout.remove_layout_data(obj.data)
        return helper.data
