"""What a bake checks before it starts: settings, objects, what cannot be baked.

:func:`check_settings` names the setting (or object) whose stored value no bake
can use, :func:`check_collected` the geometry that is not finite,
:func:`check_map_store` a map file that may not be written; :func:`with_faces` keeps the objects whose rendered mesh has faces;
:func:`unbakeable` warns of the surfaces and metaballs that only cast shadows.
Failures are :class:`BakeError` (the session's: ``bake_session.BakeError``).
"""

import numpy as np

from . import directional, limits, map_images, mesh_layout, scene_io
from ..core import map_files

__all__ = ["BakeError", "check_settings", "check_collected", "check_map_store", "stored",
           "with_faces", "unbakeable"]


class BakeError(Exception):
    """A bake that cannot start or finish; the message names what to fix."""


def check_settings(settings, objects):
    """BakeError naming the setting (or object) whose value no bake can use: every
    setting of :data:`.limits.SCENE`, whatever stored it (the panel, the CLI, a file,
    a script writing the ID property past the UI's clamp)."""
    for name in limits.SCENE:
        text = limits.stored_problem(name, stored(settings, name))
        if text:
            raise BakeError(text)
    for obj in objects:
        text = limits.override_problem(mesh_layout.object_texel_size(obj))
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


def stored(settings, name):
    """The value stored for setting ``name``: the ID property when there is one (RNA
    reads of an integer clamp nothing, but say so plainly), else the RNA value."""
    try:
        raw = settings.get(name)
    except (TypeError, AttributeError):
        raw = None
    return getattr(settings, name) if raw is None else raw


def with_faces(objects, depsgraph):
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


def check_collected(objects, data):
    """BakeError when the scene ``collect_scene`` read (``data``) has coordinates that
    are not finite: an object's evaluated mesh (named), or any other geometry."""
    for obj, mesh in zip(objects, data["receiver_mesh"]):
        if mesh is not None and not np.isfinite(mesh["points"]).all():
            raise BakeError(f"'{obj.name}': its evaluated mesh has vertex coordinates "
                            "that are not finite numbers (NaN or infinite): fix the "
                            "mesh, its modifiers or its transform")
    if not np.isfinite(data["triangles"]).all():
        raise BakeError("the scene has geometry with coordinates that are not finite "
                        "numbers (NaN or infinite): fix or hide it")


def check_map_store(settings, scene, objects, instancers, with_directions, blend_filepath):
    """BakeError when a map of ``objects`` and of the ``instancers``' collections (and,
    ``with_directions``, their direction maps) may not be written where it goes
    (``map_images.check_store``: beside ``blend_filepath``, or packed when '')."""
    names = directional.with_directions(with_directions, {
        map_images.image_name(settings, obj, scene) for obj in objects} | {
        map_images.block_image_name(settings, e.instance_collection, scene)
        for e in instancers})
    try:
        map_images.check_store(blend_filepath, scene.name, names)
    except map_files.MapFileError as error:
        raise BakeError(str(error)) from None
