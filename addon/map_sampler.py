"""Shader nodes that read a map bilinearly from its four nearest texels, unfiltered.

Eevee samples a *Linear* image texture through mipmaps with anisotropic
filtering (Blender's default 2×): where a face is small on screen or seen at a
grazing angle the footprint reaches across a chart's margin into the next chart
of the atlas (the wall under a window read +101 % from the sunlit outer face's
chart beside it).  Four *Closest* lookups at the texel centres around the point,
blended by the point's fractions, are mip level 0's bilinear filter and never
reach further than one texel: the margin covers it.  ``docs/bake.md`` (Maps in
Blender).
"""

import contextlib

from . import scene_io

#: Pages of different sizes (UDIM tiles) get one size comparison each, up to this
#: many; an image of more pages falls back to a plain *Linear* lookup.
MAX_PAGES = 32


def _page_sizes(image):
    """[(tile offset k, width, height)] of the image's pages."""
    if image.source == 'TILED':
        return [(t.number - 1001, int(t.size[0]), int(t.size[1])) for t in image.tiles]
    return [(0, int(image.size[0]), int(image.size[1]))]


class _Param(float):
    """A constant of the lookup that depends on the image's pages (a page's size or
    tile offset); ``key`` names it in :func:`_values`."""

    def __new__(cls, value, key):
        obj = float.__new__(cls, value)
        obj.key = key
        return obj


class Sampler:
    """One lookup :func:`add_bilinear` made: its image, the names of its image nodes and
    of the sockets that hold its image's page constants ((node, input, key))."""

    def __init__(self, image, textures, params):
        self.image, self.textures, self.params = image, textures, params
        self.values = _values(_page_sizes(image)) if params else {}


#: the samplers made inside :func:`recording` (None: not recording)
_records = None
#: how many lookups :func:`add_bilinear` has built in this process (each is about 33
#: node edits; a bake's writing builds one per shape, not one per object)
built = 0


@contextlib.contextmanager
def recording():
    """Collect the :class:`Sampler` of every :func:`add_bilinear` call inside."""
    global _records
    outer, _records = _records, []
    try:
        yield _records
    finally:
        _records = outer


def _fallback(pages):
    return len(pages) > MAX_PAGES or any(w <= 0 or h <= 0 for _, w, h in pages)


def shape(image):
    """What decides the nodes of an image's lookup (not their values): two images of
    the same shape get lookups that differ only in their images and page constants."""
    pages = _page_sizes(image)
    form = ('LINEAR',) if _fallback(pages) else (
        len(pages), len({p[1] for p in pages}) == 1, len({p[2] for p in pages}) == 1)
    return (bool(image.get(TWO_SIDED_KEY)), bool(image.get(INSTANCED_KEY))) + form


def _values(pages):
    """{key: value} of the page constants of a lookup of ``pages`` (:class:`_Param`)."""
    out = {}
    for axis in (0, 1):
        out['size', axis] = float(pages[0][1 + axis])
    for i, (k, *wh) in enumerate(pages):
        out['tile', i] = float(k)
        for axis in (0, 1):
            out['page', i, axis] = float(wh[axis])
    return out


def retarget(tree, samplers, images):
    """Point the lookups ``samplers`` (made in ``tree`` or in the tree it was copied
    from) at ``images`` ({old image's ``as_pointer()``: new image} of the same
    :func:`shape`): their image nodes and page constants; a few edits instead of
    building the nodes again."""
    for sampler in samplers:
        image = images[sampler.image.as_pointer()]
        values = _values(_page_sizes(image))
        nodes = tree.nodes
        for name in sampler.textures:
            nodes[name].image = image
        for name, k, key in sampler.params:
            if sampler.values.get(key) != values[key]:     # (unchanged: no edit)
                nodes[name].inputs[k].default_value = values[key]
        sampler.image, sampler.values = image, values


class _Nodes:
    def __init__(self, tree, x, y):
        self.tree, self.x, self.y = tree, x, y
        self.count = 0
        self.textures, self.params = [], []

    def new(self, kind, **props):
        n = self.tree.nodes.new(kind)
        n.location = (self.x - 40 * (self.count % 12), self.y - 30 * self.count)
        n.hide = True
        self.count += 1
        for key, value in props.items():
            setattr(n, key, value)
        return n

    def math(self, op, a, b=None):
        n = self.new("ShaderNodeMath", operation=op)
        for k, v in ((0, a), (1, b)):
            if v is None:
                continue
            if isinstance(v, (int, float)):
                n.inputs[k].default_value = float(v)
                if isinstance(v, _Param):
                    self.params.append((n.name, k, v.key))
            else:
                self.tree.links.new(v, n.inputs[k])
        return n.outputs[0]

    def size(self, tile, pages, axis):
        """The page size along ``axis`` (0: width) of the tile index ``tile``."""
        sizes = [p[1 + axis] for p in pages]
        if len(set(sizes)) == 1 or tile is None:
            return _Param(sizes[0], ('size', axis))
        out = None
        for i, (k, *wh) in enumerate(pages):
            is_k = self.math('COMPARE', tile, _Param(k, ('tile', i)))   # 1 where tile == k
            is_k.node.inputs[2].default_value = 0.5
            term = self.math('MULTIPLY', is_k, _Param(wh[axis], ('page', i, axis)))
            out = term if out is None else self.math('ADD', out, term)
        return out


#: Image property: 1 when the bake gave faces a back map (`scene_io.BACK_UV_MAP`).
TWO_SIDED_KEY = "shadow_maps_two_sided"
#: Image property: 1 when it holds collection instances' blocks (core/instances.py):
#: the lookup adds the instancing object's UV shift (:data:`UV_SHIFT`, read by an
#: Attribute node of type *Instancer*; 0 on every other object).
INSTANCED_KEY = "shadow_maps_instanced"
#: custom property of an instancing empty: (du, dv, 0) added to its instances' UVs
UV_SHIFT = "shadow_maps_uv_shift"


def add_bilinear(tree, image, location=(-700.0, 0.0), label="Shadow Maps"):
    """Add to ``tree`` a bilinear, unfiltered lookup of ``image`` on the
    ``ShadowMap`` UVs; returns its colour output socket (linear RGB). Inside
    :func:`recording` its :class:`Sampler` is recorded (for :func:`retarget`)."""
    global built
    built += 1
    x, y = location
    b = _Nodes(tree, x, y)
    colour = _build(b, tree, image, label)
    if _records is not None:
        _records.append(Sampler(image, b.textures, b.params))
    return colour


def _build(b, tree, image, label):
    uv = b.new("ShaderNodeUVMap", uv_map=scene_io.UV_MAP)
    if image.get(TWO_SIDED_KEY):
        # faces baked on both sides: the back's chart where Eevee sees the back
        back = b.new("ShaderNodeUVMap", uv_map=scene_io.BACK_UV_MAP)
        geo = b.new("ShaderNodeNewGeometry")
        mix = b.new("ShaderNodeMix", data_type='VECTOR', factor_mode='UNIFORM')
        tree.links.new(geo.outputs["Backfacing"], mix.inputs["Factor"])
        tree.links.new(uv.outputs["UV"], mix.inputs[4])
        tree.links.new(back.outputs["UV"], mix.inputs[5])
        uv = mix
        uv_out = mix.outputs[1]
    else:
        uv_out = uv.outputs["UV"]
    if image.get(INSTANCED_KEY):
        # collection instances: the instance's block (the first instance's UVs + its
        # instancer's shift; objects not instanced have no such property: + 0)
        shift = b.new("ShaderNodeAttribute", attribute_type='INSTANCER',
                      attribute_name=UV_SHIFT)
        add = b.new("ShaderNodeVectorMath", operation='ADD')
        tree.links.new(uv_out, add.inputs[0])
        tree.links.new(shift.outputs["Vector"], add.inputs[1])
        uv_out = add.outputs[0]
    pages = _page_sizes(image)
    if _fallback(pages):
        tex = b.new("ShaderNodeTexImage", image=image, interpolation='Linear',
                    extension='EXTEND', label=label)
        b.textures.append(tex.name)
        tree.links.new(uv_out, tex.inputs["Vector"])
        tree.nodes.active = tex
        return tex.outputs["Color"]
    sep = b.new("ShaderNodeSeparateXYZ")
    tree.links.new(uv_out, sep.inputs[0])
    u, v = sep.outputs[0], sep.outputs[1]
    tile = b.math('FLOOR', u) if len(pages) > 1 else None
    W, H = b.size(tile, pages, 0), b.size(tile, pages, 1)
    px = b.math('SUBTRACT', b.math('MULTIPLY', u, W), 0.5)
    py = b.math('SUBTRACT', b.math('MULTIPLY', v, H), 0.5)
    x0, y0 = b.math('FLOOR', px), b.math('FLOOR', py)
    fx, fy = b.math('SUBTRACT', px, x0), b.math('SUBTRACT', py, y0)
    colours = {}
    for dx in (0, 1):
        su = b.math('DIVIDE', b.math('ADD', x0, 0.5 + dx), W)
        for dy in (0, 1):
            sv = b.math('DIVIDE', b.math('ADD', y0, 0.5 + dy), H)
            comb = b.new("ShaderNodeCombineXYZ")
            tree.links.new(su, comb.inputs[0])
            tree.links.new(sv, comb.inputs[1])
            tex = b.new("ShaderNodeTexImage", image=image, interpolation='Closest',
                        extension='EXTEND', label=label)
            b.textures.append(tex.name)
            tree.links.new(comb.outputs[0], tex.inputs["Vector"])
            colours[dx, dy] = tex.outputs["Color"]
            if dx == dy == 0:
                tree.nodes.active = tex          # the node image tools show

    def lerp(a, c, f):
        mix = b.new("ShaderNodeMix", data_type='VECTOR', factor_mode='UNIFORM')
        mix.clamp_factor = False
        tree.links.new(f, mix.inputs["Factor"])
        tree.links.new(a, mix.inputs[4])
        tree.links.new(c, mix.inputs[5])
        return mix.outputs[1]

    bottom = lerp(colours[0, 0], colours[1, 0], fx)
    top = lerp(colours[0, 1], colours[1, 1], fx)
    return lerp(bottom, top, fy)
