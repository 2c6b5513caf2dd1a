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

from . import limits
from . import directional as addon_directional
from . import map_mode as map_modes
from . import bake_snapshot, display_mesh, map_images, map_sampler, materials, results
from . import farm as addon_farm
from . import light_groups
from . import scene_io
from . import scene_lights, world
from ..core import bake as core_bake
from ..core import cluster as core_cluster
from ..core import environment as core_environment
from ..core import executors
from ..core import indirect as core_indirect
from ..core import lighting_maps as core_lighting
from ..core import map_files
from ..core import texels as core_texels
from ..core import layout as core_layout
from ..core import instances as core_instances
from ..core import light_groups as core_light_groups
from ..core import two_sided as core_two_sided


#: Below this many sample points a bake runs in Blender's process (no worker start-up;
#: measured on 2 cores: a fresh pool is as fast from about 9,000 texels, 15 % faster at 20,000).
SMALL_BAKE_TEXELS = 8192
#: From this many texels the indirect pass spreads its form factors over worker processes.
INDIRECT_POOL_TEXELS = 4096


class BakeError(Exception):
    """A bake that cannot start or finish; the message names what to fix."""


def read_surfaces(obj):
    return [materials.surface_of(m) for m in materials.object_materials(obj)]


def check_settings(settings, objects):
    """BakeError naming the setting (or object) whose value no bake can use: every
    setting of :data:`.limits.SCENE`, whatever stored it (the panel, the CLI, a file,
    a script writing the ID property past the UI's clamp)."""
    for name in limits.SCENE:
        text = limits.stored_problem(name, _stored(settings, name))
        if text:
            raise BakeError(text)
    for obj in objects:
        text = limits.override_problem(scene_io.object_texel_size(obj))
        if text:
            raise BakeError(f"'{obj.name}': {text}")
        if obj.type == 'MESH':
            co = np.empty(3 * len(obj.data.vertices), np.float32)
            obj.data.vertices.foreach_get("co", co)
            if not np.isfinite(co).all():
                raise BakeError(f"'{obj.name}': {int((~np.isfinite(co)).sum())} vertex "
                                "coordinates are not finite numbers (NaN or infinite): "
                                "fix the mesh")
        if not np.isfinite(np.array(obj.matrix_world)).all():
            raise BakeError(f"'{obj.name}': its transform is not finite (NaN or infinite)")


def _stored(settings, name):
    """The value stored for setting ``name``: the ID property when there is one (RNA
    reads of an integer clamp nothing, but say so plainly), else the RNA value."""
    try:
        raw = settings.get(name)
    except (TypeError, AttributeError):
        raw = None
    return getattr(settings, name) if raw is None else raw


def _with_faces(objects, depsgraph):
    """The objects whose rendered mesh has faces (a curve without extrusion, bevel or
    fill has none: nothing to bake, nothing to show)."""
    out = []
    for obj in objects:
        if obj.type == 'MESH':
            out.append(obj)
            continue
        with scene_io.evaluated_mesh(obj, depsgraph) as (mesh, _):
            if mesh is not None:
                out.append(obj)
    return out


def unbakeable(context):
    """Warnings naming the visible surfaces and metaballs: Blender takes no modifier
    on them, so they cannot show maps; they only cast shadows (and emit)."""
    kinds = {'SURFACE': "surface", 'META': "metaball"}
    return [f"'{o.name}' ({kinds[o.type]}): not baked, it cannot show maps (Blender "
            "takes no modifier on it); it casts shadows. Convert it to a mesh to bake it"
            for o in context.scene.objects
            if o.type in kinds and o.visible_get() and not o.hide_render]


def image_name(settings, obj, scene):
    return f"ShadowMap {scene.name}" if settings.atlas_scope == 'SCENE' else f"ShadowMap {obj.name}"


def block_image_name(settings, collection, scene):
    """The image of a collection's instances (its blocks): the scene's, or with
    *Per Object* one per instanced collection."""
    return (f"ShadowMap {scene.name}" if settings.atlas_scope == 'SCENE'
            else f"ShadowMap {collection.name} (instances)")


class _BlockSettings:
    """The scene settings as a block's layout reads them: one page (Whole Scene)."""

    def __init__(self, settings):
        for key in ("texel_size", "max_resolution", "margin", "atlas_size",
                    "chart_angle", "cluster_epsilon"):
            setattr(self, key, getattr(settings, key))
        self.atlas_scope = 'SCENE'


def _mesh_faces(mesh, settings):
    """(P,) face of each polygon of a collected receiver mesh (``collect_scene``'s
    ``receiver_mesh`` entry): its own clustering when it has one for these
    polygons, else clustered now (in memory) with the scene settings."""
    faces = mesh["faces"]
    if faces is None or len(faces) != len(mesh["offsets"]) - 1:
        faces = core_cluster.cluster_polygons(
            mesh["points"], mesh["offsets"], mesh["indices"], math.degrees(settings.cluster_angle),
            settings.cluster_epsilon, materials=mesh["material"],
            keep_materials=settings.keep_materials).face
    return faces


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
        if not self.objects:
            raise BakeError("nothing to bake: no mesh, curve or text object selected")
        check_settings(self.settings, self.objects)
        # where the maps go: files beside a saved .blend, else packed (``pack``: always)
        self.blend_filepath = '' if pack else bpy.data.filepath
        # empties whose collection instances get maps (core/instances.py)
        if instancers is None:
            instancers = scene_io.target_instancers(context, self.settings.objects)
        # what the maps hold: the Maps setting, Automatic decided by the materials
        self.lighting = map_modes.resolve(self.settings, self.objects, instancers) == 'LIGHTING'
        self.directional = addon_directional.wanted(self.settings, self.lighting)
        names = addon_directional.with_directions(self.directional, {
            image_name(self.settings, obj, self.scene) for obj in self.objects} | {
            block_image_name(self.settings, e.instance_collection, self.scene)
            for e in instancers})
        try:
            map_images.check_store(self.blend_filepath, self.scene.name, names)
        except map_files.MapFileError as error:
            raise BakeError(str(error)) from None
        executors.release_freed_memory()          # the bake's arrays: back when freed
        t0 = time.perf_counter()
        depsgraph = context.evaluated_depsgraph_get()
        self.objects, self.warnings = _with_faces(self.objects, depsgraph), unbakeable(context)
        if not self.objects:
            raise BakeError("nothing to bake: the objects have no faces")
        try:
            data = scene_io.collect_scene(depsgraph, self.objects, read_surfaces,
                                          instancers)
        except ValueError as error:
            raise BakeError(str(error)) from None
        for obj, mesh in zip(self.objects, data["receiver_mesh"]):
            if mesh is not None and not np.isfinite(mesh["points"]).all():
                raise BakeError(f"'{obj.name}': its evaluated mesh has vertex coordinates "
                                "that are not finite numbers (NaN or infinite): fix the "
                                "mesh, its modifiers or its transform")
        if not np.isfinite(data["triangles"]).all():
            raise BakeError("the scene has geometry with coordinates that are not finite "
                            "numbers (NaN or infinite): fix or hide it")
        self.warnings += data["warnings"]
        # objects whose modifiers change the topology: their evaluated mesh's arrays,
        # for the display helper that carries their UVs (addon/display_mesh.py)
        self._evaluated = [m["evaluated"] for m in data["receiver_mesh"]]
        self.blocks = data["blocks"]
        self._instance_entries = data["instances"]
        self._helpers, self._old_helpers = {}, None
        emitters = scene_lights.scene_emitters(depsgraph)
        groups = [light_groups.light_group(depsgraph, e.name) for e in emitters]
        emissive = np.any(data["tri_emission"] > 0.0, axis=1)
        self._tri_group = light_groups.split_labels(data["tri_lightgroup"],
                                                    data["tri_emission"])
        if emissive.any():
            ems, gs = light_groups.mesh_emitters_by_group(
                scene_lights.mesh_emitters, data["triangles"][emissive],
                data["tri_emission"][emissive], self._tri_group[emissive])
            emitters += ems
            groups += gs
        self.world_seconds = 0.0
        if self.settings.use_world:                # last: lamps keep their salts
            t_world = time.perf_counter()
            environment = world.world_environment(self.scene, self.warnings)
            self.world_seconds = time.perf_counter() - t_world
            if environment is not None:
                emitters.append(environment)
                groups.append(light_groups.world_group(self.scene))
        self._emitter_group = groups
        self.group_pages = None
        if not emitters:
            raise BakeError("no emitters: the scene has no light, no emissive material "
                            "and no world light")
        self._data, self._emitters = data, emitters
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

    def _layout_steps(self):
        """Faces, charts, views, atlas and the bake's tasks: yields (step, steps)."""
        data, settings = self._data, self.settings
        n = len(self.objects) + 2
        # Faces: the object's own clustering when it has one, else cluster now (in memory).
        arrays = []
        for k, (obj, mesh) in enumerate(zip(self.objects, data["receiver_mesh"])):
            arrays.append((mesh["points"], mesh["offsets"], mesh["indices"],
                           _mesh_faces(mesh, settings)))
            yield k + 1, n
        self.layout, inputs = scene_io.build_layout(self.objects, settings, arrays=arrays)
        self.faces = inputs["object_faces"]
        self.inputs = inputs
        yield n - 1, n

        # Triangles of the receivers get their (global) face; the rest only occlude / emit.
        tri_face = np.full(len(data["triangles"]), -1, np.int64)
        for k in range(len(self.objects)):
            sel = data["tri_receiver"] == k
            tri_face[sel] = inputs["face"][inputs["poly_start"][k] + data["tri_polygon"][sel]]
        if self.blocks:
            self._block_layouts(data, tri_face)
        textured = data["tri_texture"] >= 0
        self.bake_input = core_bake.BakeInput(
            triangles=data["triangles"], tri_face=tri_face, tri_albedo=data["tri_albedo"],
            tri_emission=data["tri_emission"], views=self.layout.views,
            atlas=self.layout.atlas, emitters=self._emitters,
            tri_texture=data["tri_texture"] if textured.any() else None,
            tri_uv=data["tri_uv"] if textured.any() else None, textures=data["textures"],
            tri_normals=data["tri_normals"], supersample=settings.supersample, edge_samples=settings.edge_samples,
            face_group=inputs["face_object"])
        self._data = None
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

    def _block_layouts(self, data, tri_face):
        """Collection instances: each collection's objects laid out once as a block
        (its own page, the first instance's placement), one copy per instance appended
        to the layout's views and atlas (core/instances.py); their triangles get the
        faces of their instance's copy."""
        settings, inputs = self.settings, self.inputs
        entries = data["instances"]
        block_settings = _BlockSettings(settings)
        views, atlas = self.layout.views, self.layout.atlas
        face_object = [inputs["face_object"]]
        E = len(entries)
        face_base = np.zeros(E, np.int64)
        poly_base = np.zeros(E, np.int64)
        poly_faces, n_polys = [], 0
        K = len(self.objects)
        for b, block in enumerate(self.blocks):
            arrays = []
            for j in block["entry"][0]:
                e = entries[j]
                arrays.append((e["points"], e["offsets"], e["indices"], _mesh_faces(e, settings)))
            lay, inp = scene_io.build_layout(block["objects"], block_settings, arrays=arrays)
            if lay.atlas.n_pages != 1:
                raise BakeError(f"collection '{block['collection'].name}': its objects' "
                                "maps do not fit one atlas page: raise the Atlas Size or "
                                "the Texel Size")
            group = 0 if settings.atlas_scope == 'SCENE' else K + b
            views, atlas, info = core_instances.append_blocks(
                views, atlas, lay.views, lay.atlas, block["matrices"], settings.atlas_size,
                group)
            fb = len(lay.atlas.sizes)
            n = len(block["empties"])
            face_object.append(np.full(n * fb, K + b, np.int64))
            for i in range(n):
                for p, j in enumerate(block["entry"][i]):
                    face_base[j] = info["first_face"] + i * fb
                    poly_base[j] = n_polys + inp["poly_start"][p]
            poly_faces.append(inp["face"])
            n_polys += len(inp["face"])
            block.update(layout=lay, inputs=inp, info=info)
        inst = data["tri_instance"]
        sel = inst >= 0
        if sel.any():
            all_faces = np.concatenate(poly_faces)
            e = inst[sel]
            tri_face[sel] = face_base[e] + all_faces[poly_base[e] + data["tri_polygon"][sel]]
        tile = core_layout.page_tiles(atlas)
        for block in self.blocks:
            lay, info = block["layout"], block["info"]
            uv, shifts = core_instances.block_uv(lay.loop_uv, lay.atlas.page_sizes[0], info,
                                                 tile)
            block.update(uv=uv, shifts=shifts, pages=sorted(set(info["page"].tolist())))
        self.layout = core_layout.Layout(views=views, atlas=atlas,
                                         loop_uv=self.layout.loop_uv,
                                         poly_page=self.layout.poly_page,
                                         face=self.layout.face)
        inputs["face_object"] = np.concatenate(face_object)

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
            yield from self._layout_steps()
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
        context = self._context()
        self.indirect = core_indirect.Indirect(
            self.bake_input, self.direct_result(), context.tracer,
            threshold=settings.indirect_threshold, bounces=settings.indirect_bounces,
            ambient=settings.indirect_ambient, executor=self._indirect_executor(),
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
        bi = self._group_base[0] if getattr(self, "_group_base", None) else self.bake_input
        return core_light_groups.labels(bi, self._emitter_group, self._tri_group)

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
        self._group_base = (self.direct_input, self.run.result())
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
        context = self._context()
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

    def _context(self):
        """The direct run's :class:`core.bake.Context` when its tasks ran in this
        process (its tracer is built already), else a new one."""
        ctx = getattr(self.run, "context", None)
        return ctx if ctx is not None else core_bake.Context(self.bake_input)

    def _indirect_executor(self):
        """The indirect pass's executor: the farm or the local pool the direct pass
        used, or a pool started for it when the direct pass ran here (a small bake)."""
        ex = getattr(self.run, "_executor", None) if self.run is not None else None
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
        (``final=False``: the indirect light shot so far, interpolated)."""
        result = self.run.result()
        ind = getattr(self, "indirect", None)
        if self.lighting:
            return self._lighting_pages(result, ind, final)
        if ind is None and getattr(self, "visible", None) is not None:
            tx = self.visible
            return core_indirect.add_to_pages(self.bake_input, result.pages, tx.keys,
                                              core_indirect.hidden_shift(tx))
        if ind is None or not hasattr(ind, "solver"):       # stopped before its first shot
            return result.pages
        if final and ind.final_irradiance is not None:
            return ind.pages()
        return ind.pages(gather=False)

    def _lighting_pages(self, result, ind, final):
        """:meth:`pages` of lighting maps: irradiance / pi, direct + indirect."""
        bi = self.bake_input
        if ind is None:
            tx = getattr(self, "visible", None)
            return core_lighting.pages(bi, result, tx) if tx is not None else result.pages
        if not hasattr(ind, "solver"):
            return result.pages
        gather = final and ind.final_irradiance is not None
        return core_lighting.pages(bi, result, ind.texels, ind.texel_irradiance(gather))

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
                                                       scene_io.INSTANCER_KEY) if k in e})
                                for block in self.blocks for e in block["empties"]]
        self._write(self.pages(final=False), final=False)

    def rollback(self):
        """Undo :meth:`preview`: the objects, materials and images as before the bake."""
        self.cancel()
        if self._snapshot is not None:
            self._snapshot.restore()
            self._snapshot = None
            for empty, kept in getattr(self, "_empty_keys", ()):
                for key in (map_sampler.UV_SHIFT, scene_io.INSTANCER_KEY):
                    if key in kept:
                        empty[key] = kept[key]
                    else:
                        empty.pop(key, None)

    def finish(self):
        """Write faces, UVs, layout records, images and hook-ups. Returns the BakeResult.

        Stopped during the indirect pass, the maps hold the light shot so far.
        """
        try:
            result = self.run.result()
            pages = self.pages(final=True)
        finally:
            self._shutdown()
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
        if any(getattr(e, "kind", "") == core_environment.KIND for e in self._emitters):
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
        records = [scene_io.layout_record(layout, inputs, k, settings)
                   for k in range(len(self.objects))]
        names = [image_name(settings, obj, self.scene) for obj in self.objects]
        block_names = [block_image_name(settings, block["collection"], self.scene)
                       for block in self.blocks]
        images = {}
        two = getattr(layout, "loop_uv_back", None) is not None
        dir_data = addon_directional.session_pages(self, final) if self.directional else None
        plans = ([(name, [p for p, _, _ in record["pages"]])
                  for name, record in zip(names, records)]
                 + [(name, block["pages"]) for name, block in zip(block_names, self.blocks)])
        said = time.perf_counter()
        try:
            for done, (name, pages) in enumerate(plans):
                if name in images:
                    continue
                if final and self._line_due(said):
                    self.on_line(f"writing the maps: {done:,} of {len(plans):,} images made")
                    said = time.perf_counter()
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
                map_images.store_images(images, self.blend_filepath, self.scene.name)
        except BaseException as error:
            for image in images.values():
                if results.alive(image):
                    bpy.data.images.remove(image)
            if isinstance(error, map_files.MapFileError):
                raise BakeError(str(error)) from None
            if isinstance(error, OSError):
                raise BakeError(f"the maps could not be written: {error}") from None
            raise
        hook_warnings = self.warnings if final else []
        if self._old_helpers is None:          # the helpers before this bake
            self._old_helpers = [display_mesh.helper_of(obj)
                                 for obj in self.objects + self._prototypes()]
        index = results.MaterialIndex()          # one pass over the materials, not N
        said = time.perf_counter()
        for k, obj in enumerate(self.objects):
            if final and self._line_due(said):
                self.on_line(f"writing the maps: {k:,} of {len(self.objects):,} objects "
                             "hooked up")
                said = time.perf_counter()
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
            mesh[scene_io.LAYOUT_KEY] = json.dumps(records[k])
            # (drops a previous preview's materials)
            results.hook_up(obj, images[names[k]], mode=self.map_mode,
                            specular=self.live_specular, warnings=hook_warnings, index=index)
            mesh.update()
        self._write_blocks(images, block_names, hook_warnings, index)
        if final:
            for obj, old in zip(self.objects + self._prototypes(), self._old_helpers):
                if old is not None and old != display_mesh.helper_of(obj):
                    display_mesh.remove_helper(old)
            display_mesh.drop_group_if_unused()
            for name, image in images.items():   # the old image of the same name is gone now
                old = bpy.data.images.get(name)
                if old is not None and old != image and old.users == 0:
                    addon_directional.remove_image(old)
                image.name = name
                results.rename_materials(image, index)

    def _line_due(self, said):
        return self.on_line is not None and time.perf_counter() - said >= self.line_seconds

    def _prototypes(self):
        """The objects of the instanced collections whose instances get maps."""
        return [obj for block in getattr(self, "blocks", ()) for obj in block["objects"]]

    def _write_blocks(self, images, block_names, warnings, index=None):
        """Collection instances: every prototype object gets a display helper with the
        first instance's UVs (its evaluated mesh, as for modifiers) and the hook-up;
        every instancing empty the shift of its block (map_sampler.UV_SHIFT) and
        :data:`scene_io.INSTANCER_KEY`."""
        settings = self.settings
        for b, (block, name) in enumerate(zip(self.blocks, block_names)):
            lay, inp = block["layout"], block["inputs"]
            image = images[name]
            for p, obj in enumerate(block["objects"]):
                entry = self._instance_entries[block["entry"][0][p]]
                helper = self._helpers.get(("block", b, p))
                if helper is None:
                    helper = display_mesh.make_helper(obj, *entry["evaluated"])
                    self._helpers[("block", b, p)] = helper
                obj[display_mesh.DISPLAY_KEY] = helper
                mesh = helper.data
                start, stop = inp["loop_ranges"][p]
                scene_io.write_face_attribute(mesh, inp["object_faces"][p])
                scene_io.write_uv_map(mesh, block["uv"][start:stop])
                record = scene_io.layout_record(lay, inp, p, settings)
                record.pop("geometry", None)     # (the prototype's own place: not baked)
                record.update(instanced=block["collection"].name,
                              instances=len(block["empties"]),
                              texels=record["texels"] * len(block["empties"]))
                mesh[scene_io.LAYOUT_KEY] = json.dumps(record)
                results.hook_up(obj, image, mode=self.map_mode, specular=self.live_specular,
                                warnings=warnings, index=index)
                mesh.update()
            for empty, shift in zip(block["empties"], block["shifts"]):
                empty[map_sampler.UV_SHIFT] = [float(shift[0]), float(shift[1]), 0.0]
                empty[scene_io.INSTANCER_KEY] = block["collection"]
                empty.update_tag()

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
            scene_io.remove_layout_data(obj.data)
        return helper.data
