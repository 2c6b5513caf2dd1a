"""Directional lighting maps in Blender: the direction image beside a lighting map,
and the nodes that make a display material's baked light follow its shading normal.

A directional bake (*Directional*, ``--directional``; lighting maps only) writes,
beside each lighting image ``<name>``, an image ``<name>_dir`` whose RGB is the
world-space vector ``r`` of ``core/directional.py`` (alpha 1 where baked).  The
lighting image points to it (:data:`DIRECTION_KEY`); the direction image carries
``IMAGE_MODE_KEY = 'DIRECTION'``.  The display (:meth:`Shading.shade`) multiplies
the lighting texture of each converted BSDF by

    (1 - r . n0) + max(0, r . n) G

with ``n`` the normal the BSDF shades with (what feeds its *Normal* input: a Normal
Map or Bump node; unlinked: the Geometry node's normal, and the factor is 1),
``n0`` the Geometry node's normal and ``G`` Cycles' bump shadowing term of a
diffuse closure (:meth:`Shading._terminator`; it darkens a bumped surface lit at a
grazing angle: 1.96 % of the mean on the test's wall lit 31 degrees above its plane).
A lighting image without a direction image is shown as it is.
"""

import bpy

from . import baked_state, map_images, map_sampler
from ..core import directional as core_directional

#: on a lighting image: its direction image (absent: not directional)
DIRECTION_KEY = "shadow_maps_direction"
#: a direction image's name: its lighting image's name and this
SUFFIX = "_dir"
MODE = 'DIRECTION'


def direction_name(name):
    """The direction image's name of the lighting image ``name``."""
    return name + SUFFIX


def wanted(settings, lighting=None):
    """True when a bake with ``settings`` (the scene's) makes direction images;
    ``lighting``: the bake makes lighting maps (default: the Maps setting says
    Lighting; Automatic is resolved by the caller, addon/map_mode.py)."""
    if lighting is None:
        lighting = getattr(settings, "map_mode", 'RADIANCE') == 'LIGHTING'
    return bool(lighting) and bool(getattr(settings, "directional", False))


def with_directions(directional, names):
    """The set of image ``names`` and, when ``directional``, their direction images'."""
    names = set(names)
    return names | {direction_name(n) for n in names} if directional else names


def add_image(images, name, sizes, data, pages, final):
    """Add to {name: image} the direction image of ``images[name]``, made of the
    direction pages ``data`` (all of the atlas) numbered ``pages`` (as its lighting
    image's, ``sizes``); a name that says new or preview as the bake's do."""
    dname = direction_name(name)
    images[dname] = new_image(images[name], dname + (" (new)" if final else " (preview)"),
                              sizes, [data[p] for p in pages])


def direction_image(image):
    """The direction image of a lighting ``image``, or None."""
    if image is None:
        return None
    found = image.get(DIRECTION_KEY)
    return found if isinstance(found, bpy.types.Image) else None


def new_image(lighting, name, sizes, pages):
    """A direction image of ``pages`` (list of (H, W, 4) float32) attached to the
    ``lighting`` image (packed, as :func:`map_images.new_atlas_image` makes it)."""
    image = map_images.new_atlas_image(name, sizes, pages)
    image[baked_state.IMAGE_MODE_KEY] = MODE
    if lighting.get(map_sampler.TWO_SIDED_KEY):
        image[map_sampler.TWO_SIDED_KEY] = 1
    lighting[DIRECTION_KEY] = image
    return image


def remove_image(image):
    """Remove ``image`` and then its direction image when nothing else uses it."""
    remove_images([image])


def remove_images(images):
    """Remove ``images`` (a list), then their direction images that nothing else uses,
    in two ``batch_remove`` calls (each removal walks the whole file for users)."""
    if not images:
        return
    directions = {d.name_full: d for d in map(direction_image, images) if d is not None}
    bpy.data.batch_remove(images)
    unused = []
    for direction in directions.values():
        try:
            if direction.users == 0:
                unused.append(direction)
        except ReferenceError:
            pass
    if unused:
        bpy.data.batch_remove(unused)


def session_pages(session, final=True):
    """The direction pages (list of (H, W, 4) float32) of a directional
    :class:`.bake_session.BakeSession`'s lighting maps as its ``pages(final)``
    makes them: direct light, hidden texels' donors, the indirect light so far."""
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
        self.x, self.y = location
        self.count = 0
        self._r = None

    def _new(self, kind, **props):
        n = _node(self.tree, kind, self.x + 40 * (self.count % 10), self.y - 30 * self.count,
                  **props)
        self.count += 1
        return n

    def _op(self, kind, op, *args, out=0):
        n = self._new(kind, operation=op)
        for k, v in enumerate(args):
            if isinstance(v, (int, float)):
                n.inputs[k].default_value = float(v)
            else:
                self.tree.links.new(v, n.inputs[k])
        return n.outputs[out]

    def math(self, op, *args):
        return self._op("ShaderNodeMath", op, *args)

    def dot(self, a, b):
        return self._op("ShaderNodeVectorMath", 'DOT_PRODUCT', a, b, out="Value")

    def _vector(self):
        """(r, n0, f = r . n0, cos of the light at n0) sockets, made once."""
        if self._r is None:
            self._r = map_sampler.add_bilinear(self.tree, self.image, (self.x - 300, self.y),
                                               label="Shadow Maps direction")
            self._n0 = self._new("ShaderNodeNewGeometry").outputs["Normal"]
            self._f = self.dot(self._r, self._n0)
            d = self._op("ShaderNodeVectorMath", 'NORMALIZE', self._r)
            self._cos_i = self.math('MAXIMUM', self.dot(d, self._n0), 1e-3)
        return self._r, self._n0, self._f, self._cos_i

    def _terminator(self, normal):
        """Cycles' bump shadowing term of a diffuse closure (Conty Estevez et al. 2019,
        "A Microfacet-Based Shadowing Function to Solve the Bump Terminator Problem"):
        ``2 / (1 + sqrt(1 + a2 tan2_i))``, ``a2 = min(tan2_d / 8, 1)``, ``tan2_d`` of the
        angle between ``normal`` and ``n0``, ``tan2_i`` of the light's at ``n0``."""
        _, n0, _, cos_i = self._vector()
        ci2 = self.math('MULTIPLY', cos_i, cos_i)
        tan2_i = self.math('DIVIDE', self.math('SUBTRACT', 1.0, ci2), ci2)
        cd = self.math('MAXIMUM', self.math('ABSOLUTE', self.dot(normal, n0)), 1e-3)
        cd2 = self.math('MINIMUM', self.math('MULTIPLY', cd, cd), 1.0)
        tan2_d = self.math('DIVIDE', self.math('SUBTRACT', 1.0, cd2), cd2)
        a2 = self.math('MINIMUM', self.math('MULTIPLY', tan2_d, 0.125), 1.0)
        root = self.math('SQRT', self.math('ADD', 1.0, self.math('MULTIPLY', a2, tan2_i)))
        return self.math('DIVIDE', 2.0, self.math('ADD', 1.0, root))

    def factor(self, normal):
        """``(1 - f) + max(0, r . n) G``: the factor's output socket for the normal
        socket ``normal`` (None: the geometry's normal, factor 1 but for rounding)."""
        r, n0, f, _ = self._vector()
        if normal is None:
            normal = n0
        lit = self.math('MAXIMUM', self.dot(r, normal), 0.0)
        if normal is not n0:
            lit = self.math('MULTIPLY', lit, self._terminator(normal))
        out = self.math('ADD', self.math('SUBTRACT', lit, f), 1.0)
        return self.math('MAXIMUM', out, 0.0)

    def shade(self, light, normal, near):
        """``light`` (a colour socket) times :meth:`factor`."""
        scale = _node(self.tree, "ShaderNodeVectorMath", near.location[0] - 350,
                      near.location[1] - 250, operation='SCALE')
        self.tree.links.new(light, scale.inputs[0])
        self.tree.links.new(self.factor(normal), scale.inputs["Scale"])
        return scale.outputs[0]
