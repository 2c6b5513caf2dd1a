"""What a bake's maps hold: the *Maps* setting, with *Automatic* resolved.

*Automatic* (the default) makes lighting maps (irradiance / pi, multiplied at
display time with the material's own colour at full resolution) when the colour
of a baked object's material varies over its surface (an image texture, or any
node feeding the colour: procedural textures, attributes), and radiance maps
when every colour is constant: those are then exact, and shown by one Emission
material. One mode per bake: objects share atlas images (*Whole Scene*), and the
maps of one image are all of one kind. Measured on the textured checker: docs/bake.md.
"""

from . import materials

RADIANCE, LIGHTING = 'RADIANCE', 'LIGHTING'


def object_varies(obj):
    """True when a material of ``obj`` (its user's materials, also while it shows
    a bake) has an albedo colour that varies over the surface."""
    return any(materials.surface_of(m).get("varies", False)
               for m in materials.object_materials(obj))


def block_objects(instancers):
    """The objects of the collections the empties ``instancers`` instance."""
    out = []
    for empty in instancers or ():
        collection = getattr(empty, "instance_collection", None)
        if collection is not None:
            out += [o for o in collection.all_objects if o.type != 'EMPTY']
    return out


def resolve(settings, objects, instancers=()):
    """'RADIANCE' or 'LIGHTING' for a bake of ``objects`` (and the instances of
    ``instancers``) with ``settings``: the setting, or for 'AUTO' the materials'."""
    mode = getattr(settings, "map_mode", 'AUTO')
    if mode in (RADIANCE, LIGHTING):
        return mode
    every = list(objects) + block_objects(instancers)
    return LIGHTING if any(object_varies(o) for o in every) else RADIANCE
