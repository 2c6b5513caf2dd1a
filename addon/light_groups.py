"""Light groups in Blender: which group each emitter belongs to, the scene's group
settings (colour, intensity: animatable), the group images beside a bake's image,
and the display nodes that sum them, driven by those settings (no rebake).

The bake itself is ``core/light_groups.py``; docs: ``docs/bake.md`` (Light groups).
"""

import json

import time

import bpy
import numpy as np

from . import baked_state, map_images, map_sampler
from ..core import bake as core_bake
from ..core import indirect as core_indirect
from ..core import light_groups as core_light_groups
from ..core import texels as core_texels

#: on a baked image: JSON list of its groups' labels (Blender light group names)
GROUPS_KEY = "shadow_maps_groups"
#: on a baked image: ``GROUP_IMAGE_KEY + str(k)`` is group k's image
GROUP_IMAGE_KEY = "shadow_maps_group "
#: on a baked image: the scene whose settings drive its groups' display
GROUP_SCENE_KEY = "shadow_maps_group_scene"
#: the settings entry of the emitters in no light group
UNGROUPED = "Ungrouped"


def entry_name(label):
    """The settings entry (and image suffix) of light group ``label``."""
    return label if label else UNGROUPED


def light_group(depsgraph, emitter_name):
    """The light group of the light emitter named ``emitter_name`` (its object's
    name, ``parent/object`` for an instance; '' when none or not found)."""
    ob = bpy.data.objects.get(emitter_name.split("/")[-1])
    return getattr(ob, "lightgroup", "") if ob is not None else ""


def world_group(scene):
    world = scene.world
    return getattr(world, "lightgroup", "") if world is not None else ""


def mesh_emitters_by_group(make, triangles, emission, tri_group):
    """``make(triangles, emission)`` per light group of the emissive triangles (one
    call when they share one, as before groups): (emitters, their groups)."""
    labels = sorted(set(tri_group.tolist()))
    out, groups = [], []
    for g in labels:
        sel = tri_group == g
        ems = make(triangles[sel], emission[sel])
        out += ems
        groups += [g] * len(ems)
    return out, groups


def sync_settings(settings, labels):
    """Give ``settings.light_groups`` an entry per group label (kept when it has
    one: its colour and intensity stay)."""
    have = {item.name for item in settings.light_groups}
    for label in labels:
        name = entry_name(label)
        if name not in have:
            item = settings.light_groups.add()
            item.name = name


def image_name(name, label):
    """The image of light group ``label`` beside the bake's image ``name``."""
    return f"{name} [{entry_name(label)}]"


def attach(image, group_images, labels, scene):
    """Record on the bake's ``image`` its groups' images (one per label)."""
    image[GROUPS_KEY] = json.dumps(list(labels))
    image[GROUP_SCENE_KEY] = scene
    for k, gi in enumerate(group_images):
        image[GROUP_IMAGE_KEY + str(k)] = gi


def group_images(image):
    """[(label, group image)] recorded on ``image`` ([] for a bake without groups)."""
    raw = image.get(GROUPS_KEY)
    if not raw:
        return []
    out = []
    for k, label in enumerate(json.loads(raw)):
        gi = image.get(GROUP_IMAGE_KEY + str(k))
        if gi is None:
            return []
        out.append((label, gi))
    return out


def _drive(tree, node, scene, path, index=-1):
    """Drive ``node.outputs[0].default_value`` [index] by the scene property ``path``."""
    target = f'nodes["{node.name}"].outputs[0].default_value'
    fc = tree.driver_add(target, index)
    drv = fc.driver
    drv.type = 'SUM'
    var = drv.variables.new()
    var.name = "v"
    var.type = 'SINGLE_PROP'
    var.targets[0].id_type = 'SCENE'
    var.targets[0].id = scene
    var.targets[0].data_path = path if index < 0 else f"{path}[{index}]"


def add_sum(tree, image, location=(-450.0, 0.0)):
    """The colour socket of ``sum_g colour_g * intensity_g * map_g`` over the groups
    recorded on ``image``, each factor driven by ``scene.shadow_maps.light_groups``;
    None when ``image`` has no groups."""
    groups = group_images(image)
    scene = image.get(GROUP_SCENE_KEY)
    if not groups or scene is None:
        return None
    x, y = location
    total = None
    for k, (label, gi) in enumerate(groups):
        yk = y - 300.0 * k
        colour = map_sampler.add_bilinear(tree, gi, (x - 250.0, yk), label=entry_name(label))
        base = f'shadow_maps.light_groups["{entry_name(label)}"]'
        rgb = tree.nodes.new("ShaderNodeRGB")
        rgb.name = rgb.label = f"Light Group {entry_name(label)} Colour"
        rgb.location = (x, yk - 120.0)
        value = tree.nodes.new("ShaderNodeValue")
        value.name = value.label = f"Light Group {entry_name(label)} Intensity"
        value.location = (x, yk - 220.0)
        item = scene.shadow_maps.light_groups.get(entry_name(label))
        rgb.outputs[0].default_value = (*(item.color if item else (1.0, 1.0, 1.0)), 1.0)
        value.outputs[0].default_value = item.intensity if item else 1.0
        for i in range(3):
            _drive(tree, rgb, scene, base + ".color", i)
        _drive(tree, value, scene, base + ".intensity")
        tinted = tree.nodes.new("ShaderNodeVectorMath")
        tinted.operation = 'MULTIPLY'
        tinted.location = (x + 200.0, yk)
        tree.links.new(colour, tinted.inputs[0])
        tree.links.new(rgb.outputs[0], tinted.inputs[1])
        scaled = tree.nodes.new("ShaderNodeVectorMath")
        scaled.operation = 'SCALE'
        scaled.location = (x + 400.0, yk)
        tree.links.new(tinted.outputs[0], scaled.inputs[0])
        tree.links.new(value.outputs[0], scaled.inputs["Scale"])
        if total is None:
            total = scaled.outputs[0]
        else:
            add = tree.nodes.new("ShaderNodeVectorMath")
            add.operation = 'ADD'
            add.location = (x + 600.0, yk)
            tree.links.new(total, add.inputs[0])
            tree.links.new(scaled.outputs[0], add.inputs[1])
            total = add.outputs[0]
    return total


def split_labels(tri_group, tri_emission):
    """(T,) object array of the triangles' labels as str, '' where not emissive."""
    lit = np.any(np.asarray(tri_emission) != 0, axis=1)
    return np.where(lit, np.asarray(tri_group, object).astype(str), "").astype(object)


def session_steps(session, timeout=None):
    """Generator of the light groups' bakes of a :class:`.bake_session.BakeSession`
    (``core/light_groups.py``): with two or more groups, every group is baked again
    on its layout (direct pass, then what the session did after it) and the groups'
    pages normalized to add up to the session's; yields (group, groups) in phase
    ``'GROUPS'``; sets ``session.group_pages``."""
    settings = session.settings
    if not getattr(settings, "bake_light_groups", False) or session.run.cancelled:
        return
    labels = session.group_labels()
    if len(labels) < 2:
        return
    if session.lighting or session.blocks or session.directional:
        session.warnings.append("light groups are baked for radiance maps of objects "
                                "only (not lighting maps, directional maps or collection "
                                "instances): one map set was baked")
        return
    session.phase = 'GROUPS'
    session.phase_started = time.perf_counter()
    yield 0, len(labels)
    t0 = time.perf_counter()
    executor = getattr(session.run, "executor", None)
    tracer = session.bake_context().tracer
    quality = settings.shadow_quality

    def direct(gi):
        session.group_at = (session.group_at[0] + 1, len(labels))
        run = core_bake.Bake(gi, executor, quality=quality)
        yield from run.steps(timeout=timeout)
        return run.result()

    def finish(gi, result):
        if not settings.indirect:
            gen = core_texels.texels_steps(gi, result, tracer, faces=None, gap=False,
                                           quality=quality)
            tx = yield from gen
            return core_indirect.add_to_pages(gi, result.pages, tx.keys,
                                              core_indirect.hidden_shift(tx))
        ind = core_indirect.Indirect(
            gi, result, tracer, threshold=settings.indirect_threshold,
            bounces=settings.indirect_bounces, ambient=settings.indirect_ambient,
            executor=session.indirect.executor, quality=quality,
            form_factors=settings.form_factors.lower(),
            hemicube_res=2 * (settings.hemicube_resolution // 2))
        # the full bake's form factors (same elements and patches): not computed again
        shared = core_light_groups.share_factors(ind, session.indirect)
        session.groups_shared_factors += int(shared)
        for _ in ind.steps():
            yield 0, 1
        for _ in ind.texel_steps():
            yield 0, 1
        return ind.pages()

    session.groups_shared_factors = 0
    base_input, base_result = session.group_base
    back = (session.direct_input, session.back_of) if len(session.back_of) else None
    session.group_at = (0, len(labels))
    gen = core_light_groups.bake_groups(
        base_input, base_result, session.emitter_group, session.tri_group, direct, finish,
        back=back)
    try:
        while True:
            next(gen)
            yield session.group_at
    except StopIteration as stop:
        got = stop.value
    full = session.pages(final=True)
    pages, session.group_stats = core_light_groups.normalize(full, [got[g] for g in labels])
    session.group_labels_baked = labels
    session.group_pages = pages
    session.group_seconds = time.perf_counter() - t0


def add_images(session, images, name, sizes, pages):
    """The light groups' images of ``session`` beside its image ``name`` (same pages),
    recorded on it (`attach`); the scene's group settings synced."""
    labels = session.group_labels_baked
    made = []
    for k, label in enumerate(labels):
        gname = image_name(name, label)
        images[gname] = map_images.new_atlas_image(
            gname + " (new)", sizes, [session.group_pages[k][p] for p in pages])
        images[gname][baked_state.IMAGE_MODE_KEY] = session.map_mode
        if getattr(session.layout, "loop_uv_back", None) is not None:
            images[gname][map_sampler.TWO_SIDED_KEY] = 1
        made.append(images[gname])
    attach(images[name], made, labels, session.scene)
    sync_settings(session.settings, labels)
