"""Directional lighting maps in Blender: the direction image beside a lighting map,
and the nodes that make a display material's baked light follow its shading normal.

A directional bake (*Directional*, ``--directional``; lighting maps only) writes,
beside each lighting image ``<name>``, an image ``<name>_dir`` whose RGB is the
world-space vector ``r`` of ``core/directional.py`` (alpha 1 where baked).  The
lighting image points to it (:data:`DIRECTION_KEY`); the direction image carries
``IMAGE_MODE_KEY = 'DIRECTION'``.  The display (:func:`shade`) multiplies the
lighting texture of each converted BSDF by

    (1 - r . n0) + max(0, r . n)

with ``n`` the normal the BSDF shades with (what feeds its *Normal* input: a Normal
Map or Bump node; unlinked: the Geometry node's normal) and ``n0`` the Geometry
node's normal.  A lighting image without a direction image is shown as it is.
"""

import bpy

from . import map_sampler

#: on a lighting image: its direction image (absent: not directional)
DIRECTION_KEY = "shadow_maps_direction"
#: a direction image's name: its lighting image's name and this
SUFFIX = "_dir"
MODE = 'DIRECTION'


def direction_name(name):
    """The direction image's name of the lighting image ``name``."""
    return name + SUFFIX


def direction_image(image):
    """The direction image of a lighting ``image``, or None."""
    if image is None:
        return None
    found = image.get(DIRECTION_KEY)
    return found if isinstance(found, bpy.types.Image) else None


def new_image(lighting, name, sizes, pages, mode_key):
    """A direction image of ``pages`` (list of (H, W, 4) float32) attached to the
    ``lighting`` image (packed, as :func:`results.new_atlas_image` makes it)."""
    from . import results
    image = results.new_atlas_image(name, sizes, pages)
    image[mode_key] = MODE
    lighting[DIRECTION_KEY] = image
    return image


def remove_image(image):
    """Remove ``image`` and then its direction image when nothing else uses it."""
    direction = direction_image(image)
    bpy.data.images.remove(image)
    if direction is not None:
        try:
            unused = direction.users == 0
        except ReferenceError:
            return
        if unused:
            bpy.data.images.remove(direction)


def session_pages(session, final=True):
    """The direction pages (list of (H, W, 4) float32) of a directional
    :class:`.bake_session.BakeSession`'s lighting maps as its ``pages(final)``
    makes them: direct light, hidden texels' donors, the indirect light so far."""
    from ..core import directional as core_directional
    result, ind = session.run.result(), getattr(session, "indirect", None)
    tx, irr = getattr(session, "visible", None), None
    if ind is not None:
        tx = ind.texels if hasattr(ind, "solver") else None
        if tx is not None:
            irr = ind.texel_irradiance(final and ind.final_irradiance is not None)
    light = core_directional.texel_light(result, tx, irr)
    return core_directional.pages(session.bake_input, result, light, tx)


def _node(tree, kind, x, y, **props):
    n = tree.nodes.new(kind)
    n.location = (x, y)
    n.hide = True
    for key, value in props.items():
        setattr(n, key, value)
    return n


class Shading:
    """The direction lookup of one tree (made once) and the factor per normal."""

    def __init__(self, tree, image, location):
        self.tree = tree
        self.image = image
        self.location = location
        self._r = None
        self._f = None

    def _vector(self):
        if self._r is None:
            x, y = self.location
            self._r = map_sampler.add_bilinear(self.tree, self.image, (x, y),
                                               label="Shadow Maps direction")
            geometry = _node(self.tree, "ShaderNodeNewGeometry", x + 250, y - 60)
            dot = _node(self.tree, "ShaderNodeVectorMath", x + 400, y - 60,
                        operation='DOT_PRODUCT')
            self.tree.links.new(self._r, dot.inputs[0])
            self.tree.links.new(geometry.outputs["Normal"], dot.inputs[1])
            self._f = dot.outputs["Value"]
        return self._r, self._f

    def factor(self, normal, near):
        """The factor's output socket for the normal socket ``normal`` (None: the
        geometry's normal, factor 1 but for rounding)."""
        r, f = self._vector()
        x, y = near.location[0] - 450, near.location[1] - 800
        if normal is None:
            geometry = _node(self.tree, "ShaderNodeNewGeometry", x - 150, y)
            normal = geometry.outputs["Normal"]
        dot = _node(self.tree, "ShaderNodeVectorMath", x, y, operation='DOT_PRODUCT')
        self.tree.links.new(r, dot.inputs[0])
        self.tree.links.new(normal, dot.inputs[1])
        lit = _node(self.tree, "ShaderNodeMath", x + 100, y, operation='MAXIMUM')
        self.tree.links.new(dot.outputs["Value"], lit.inputs[0])
        lit.inputs[1].default_value = 0.0
        diff = _node(self.tree, "ShaderNodeMath", x + 200, y, operation='SUBTRACT')
        self.tree.links.new(lit.outputs[0], diff.inputs[0])
        self.tree.links.new(f, diff.inputs[1])
        out = _node(self.tree, "ShaderNodeMath", x + 300, y, operation='ADD')
        self.tree.links.new(diff.outputs[0], out.inputs[0])
        out.inputs[1].default_value = 1.0
        clamp = _node(self.tree, "ShaderNodeMath", x + 400, y, operation='MAXIMUM')
        self.tree.links.new(out.outputs[0], clamp.inputs[0])
        clamp.inputs[1].default_value = 0.0
        return clamp.outputs[0]

    def shade(self, light, normal, near):
        """``light`` (a colour socket) times :meth:`factor`."""
        scale = _node(self.tree, "ShaderNodeVectorMath", near.location[0] - 350,
                      near.location[1] - 250, operation='SCALE')
        self.tree.links.new(light, scale.inputs[0])
        self.tree.links.new(self.factor(normal, near), scale.inputs["Scale"])
        return scale.outputs[0]
