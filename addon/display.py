"""Lighting-mode display: a copy of the user's material that shows a lighting map.

A lighting map holds irradiance / pi (``core/lighting_maps.py``).  :func:`convert` rewrites
the node tree of a *copy* of the user's material so that every Principled BSDF and
Diffuse BSDF on the active Eevee output's surface path has its diffuse part replaced
by an Emission of

    (its Base Color / Color input, linked or not) x (1 - Metallic) x (1 - Transmission)
    x the lighting texture (UV Map ``ShadowMap`` -> Image Texture, Linear, EXTEND),

so the user's textures, UVs and nodes are kept at full resolution and only the light
comes from the map.  A directional bake's lighting texture is also multiplied by the
factor that makes it follow the BSDF's shading normal (its *Normal* input: a Normal
Map or Bump node), :mod:`.directional`.  Without live specular a BSDF becomes that emission plus an
Emission of its own emission; with live specular (Principled) it becomes Add Shader
(that emission x (1 - F0), the BSDF with its diffuse removed): base colour black for
the dielectric part, and, where Metallic is not 0, a Mix by Metallic with a copy of the
BSDF at Metallic 1 for the metal part (coloured by the base colour, live).  F0 =
((IOR - 1) / (IOR + 1))² × 2 × Specular IOR Level is the share of light the specular
layer takes from the diffuse one at normal incidence, as both Cycles and Eevee layer it.

Set-ups the display cannot reproduce (a node group with a shader output; without live
specular, a shader node other than Principled, Diffuse, Emission, Mix, Add,
Transparent, Holdout) raise :class:`Unsupported`; the caller falls back to the
material's mean albedo × the lighting map (:func:`build_mean`), with a warning.
Never touches the user's material itself.  Rules and limits: docs/bake.md (Maps in
Blender).
"""

import bpy

from . import directional, map_sampler
from .materials import linked_from

#: shader nodes a display without live specular may keep (none of them is lit)
_UNLIT = {'EMISSION', 'MIX_SHADER', 'ADD_SHADER', 'BSDF_TRANSPARENT', 'HOLDOUT'}
_DIFFUSE = {'BSDF_PRINCIPLED', 'BSDF_DIFFUSE'}


class Unsupported(Exception):
    """A node set-up the display cannot reproduce: ``node`` and the reason."""

    def __init__(self, node, reason):
        super().__init__(reason)
        self.node = node
        self.reason = reason


def _source(socket):
    """The output socket feeding ``socket`` (through Reroutes), or None."""
    found = linked_from(socket)
    return None if found is None else found[1]


def _upstream(socket):
    """Every node feeding ``socket``, directly or not (muted links left out)."""
    out, todo, seen = [], [socket], set()
    while todo:
        sock = todo.pop()
        for link in sock.links:
            if not link.is_valid or link.is_muted:
                continue
            node = link.from_node
            if node.name in seen:
                continue
            seen.add(node.name)
            out.append(node)
            todo.extend(node.inputs)
    return out


def _shader_output(node):
    return any(o.type == 'SHADER' for o in node.outputs)


class _Builder:
    """Adds nodes to one tree, near a given node."""

    def __init__(self, tree):
        self.tree = tree
        self._light = None
        self._shading = None

    def node(self, kind, near, dx=-250, dy=0, **props):
        n = self.tree.nodes.new(kind)
        n.location = (near.location[0] + dx, near.location[1] + dy)
        for key, value in props.items():
            setattr(n, key, value)
        return n

    def light(self, image, near):
        """The lighting texture's Color output (one per tree)."""
        if self._light is None:
            self._light = map_sampler.add_bilinear(
                self.tree, image, (near.location[0] - 650, near.location[1] - 300),
                label="Shadow Maps lighting")
        return self._light

    def shaded_light(self, image, bsdf):
        """The lighting texture, followed by ``bsdf``'s shading normal where the
        image has a direction image (:mod:`.directional`)."""
        light = self.light(image, bsdf)
        dir_image = directional.direction_image(image)
        if dir_image is None:
            return light
        if self._shading is None:
            self._shading = directional.Shading(
                self.tree, dir_image, (bsdf.location[0] - 650, bsdf.location[1] - 1100))
        normal = bsdf.inputs.get("Normal")
        return self._shading.shade(light, _source(normal) if normal is not None else None,
                                   bsdf)

    def feed(self, target, socket, fallback=None):
        """Link what feeds ``socket`` into ``target`` (or copy its value)."""
        src = _source(socket) if socket is not None else None
        if src is not None:
            self.tree.links.new(src, target)
            return
        value = socket.default_value if socket is not None else fallback
        try:
            n = len(target.default_value)
        except TypeError:
            n = 0
        if n:
            v = list(value) if hasattr(value, "__len__") else [value] * n
            target.default_value = (v + [v[-1]] * n)[:n] if len(v) < n else v[:n]
        else:
            target.default_value = value[0] if hasattr(value, "__len__") else value

    def one_minus(self, socket, near, dy):
        m = self.node("ShaderNodeMath", near, -450, dy, operation='SUBTRACT', use_clamp=True)
        m.inputs[0].default_value = 1.0
        self.feed(m.inputs[1], socket, 0.0)
        return m.outputs[0]

    def times(self, a, b, near, dy):
        m = self.node("ShaderNodeMath", near, -300, dy, operation='MULTIPLY')
        for target, value in ((m.inputs[0], a), (m.inputs[1], b)):
            if hasattr(value, "links"):
                self.tree.links.new(value, target)
            else:
                target.default_value = value
        return m.outputs[0]

    def f0(self, bsdf):
        """((IOR - 1) / (IOR + 1))² × 2 × Specular IOR Level (clamped to [0, 1])."""
        ior = bsdf.inputs.get("IOR")
        level = bsdf.inputs.get("Specular IOR Level")
        sub = self.node("ShaderNodeMath", bsdf, -700, -500, operation='SUBTRACT')
        add = self.node("ShaderNodeMath", bsdf, -700, -560, operation='ADD')
        self.feed(sub.inputs[0], ior, 1.5)
        sub.inputs[1].default_value = 1.0
        self.feed(add.inputs[0], ior, 1.5)
        add.inputs[1].default_value = 1.0
        div = self.node("ShaderNodeMath", bsdf, -550, -520, operation='DIVIDE')
        self.tree.links.new(sub.outputs[0], div.inputs[0])
        self.tree.links.new(add.outputs[0], div.inputs[1])
        sq = self.node("ShaderNodeMath", bsdf, -450, -520, operation='MULTIPLY')
        self.tree.links.new(div.outputs[0], sq.inputs[0])
        self.tree.links.new(div.outputs[0], sq.inputs[1])
        lv = self.node("ShaderNodeMath", bsdf, -450, -600, operation='MULTIPLY')
        self.feed(lv.inputs[0], level, 0.5)
        lv.inputs[1].default_value = 2.0
        out = self.node("ShaderNodeMath", bsdf, -350, -560, operation='MULTIPLY', use_clamp=True)
        self.tree.links.new(sq.outputs[0], out.inputs[0])
        self.tree.links.new(lv.outputs[0], out.inputs[1])
        return out.outputs[0]

    def diffuse_emission(self, bsdf, colour_name, image, weights):
        """Emission of colour × Π weights × the lighting texture; returns its output."""
        mul = self.node("ShaderNodeVectorMath", bsdf, -250, -200, operation='MULTIPLY')
        self.feed(mul.inputs[0], bsdf.inputs.get(colour_name), (0.8, 0.8, 0.8))
        self.tree.links.new(self.shaded_light(image, bsdf), mul.inputs[1])
        colour = mul.outputs[0]
        weight = None
        for k, w in enumerate(weights):
            weight = w if weight is None else self.times(weight, w, bsdf, -380 - 40 * k)
        if weight is not None:
            scale = self.node("ShaderNodeVectorMath", bsdf, -100, -200, operation='SCALE')
            self.tree.links.new(colour, scale.inputs[0])
            self.tree.links.new(weight, scale.inputs["Scale"])
            colour = scale.outputs[0]
        emission = self.node("ShaderNodeEmission", bsdf, 0, -200)
        emission.inputs["Strength"].default_value = 1.0
        self.tree.links.new(colour, emission.inputs["Color"])
        return emission.outputs[0]

    def duplicate(self, node):
        """A copy of a node: its properties, input values and input links."""
        new = self.node(node.bl_idname, node, 0, -700)
        for prop in ("distribution", "subsurface_method"):
            if hasattr(node, prop):
                setattr(new, prop, getattr(node, prop))
        for a, b in zip(node.inputs, new.inputs):
            src = _source(a)
            if src is not None:
                self.tree.links.new(src, b)
            elif hasattr(a, "default_value"):
                try:
                    b.default_value = a.default_value
                except (TypeError, AttributeError):
                    pass
        return new

    def replace_outputs(self, node, socket):
        """Every link from ``node``'s shader output now starts at ``socket``."""
        links = [link for o in node.outputs if o.type == 'SHADER' for link in o.links]
        for link in links:
            to = link.to_socket
            self.tree.links.remove(link)
            self.tree.links.new(socket, to)


def _unlink(tree, socket):
    for link in list(socket.links):
        tree.links.remove(link)


def convert(material, image, specular):
    """Rewrite ``material``'s node tree (a copy of the user's) to show the lighting
    ``image``; Unsupported for set-ups it cannot reproduce."""
    tree = material.node_tree
    output = tree.get_output_node('EEVEE')
    if output is None:
        raise Unsupported(None, "it has no active Material Output")
    nodes = _upstream(output.inputs["Surface"])
    for node in nodes:
        if node.type == 'GROUP' and _shader_output(node):
            raise Unsupported(node, "a node group with a shader output is not converted")
        if (not specular and _shader_output(node) and node.type not in _DIFFUSE
                and node.type not in _UNLIT):
            raise Unsupported(node, f"{node.bl_idname} would stay lit by Eevee's lights")
    b = _Builder(tree)
    for node in nodes:
        if node.type == 'BSDF_DIFFUSE':
            b.replace_outputs(node, b.diffuse_emission(node, "Color", image, []))
        elif node.type == 'BSDF_PRINCIPLED':
            _principled(b, tree, node, image, specular)
    return material


def _principled(b, tree, node, image, specular):
    weights = [b.one_minus(node.inputs.get("Metallic"), node, -380),
               b.one_minus(node.inputs.get("Transmission Weight"), node, -420)]
    if specular:        # the diffuse layer under the specular one (as Cycles, Eevee)
        weights.append(_one_minus_output(b, b.f0(node), node))
    diffuse = b.diffuse_emission(node, "Base Color", image, weights)
    add = b.node("ShaderNodeAddShader", node, 250, -100)
    b.replace_outputs(node, add.outputs[0])
    tree.links.new(diffuse, add.inputs[0])
    if not specular:
        own = b.node("ShaderNodeEmission", node, 100, -350)
        b.feed(own.inputs["Color"], node.inputs.get("Emission Color"), (0, 0, 0, 1))
        b.feed(own.inputs["Strength"], node.inputs.get("Emission Strength"), 0.0)
        tree.links.new(own.outputs[0], add.inputs[1])
        return
    metallic = node.inputs.get("Metallic")
    metal = None
    if metallic is not None and (_source(metallic) is not None or metallic.default_value > 0):
        metal = b.duplicate(node)
        _unlink(tree, metal.inputs["Metallic"])
        metal.inputs["Metallic"].default_value = 1.0
    base = node.inputs["Base Color"]
    _unlink(tree, base)
    base.default_value = (0.0, 0.0, 0.0, 1.0)
    if metal is None:
        tree.links.new(node.outputs[0], add.inputs[1])
        return
    fac = _source(metallic)
    mix = b.node("ShaderNodeMixShader", node, 150, -600)
    if fac is not None:
        tree.links.new(fac, mix.inputs[0])
    else:
        mix.inputs[0].default_value = metallic.default_value
    _unlink(tree, metallic)
    metallic.default_value = 0.0
    tree.links.new(node.outputs[0], mix.inputs[1])
    tree.links.new(metal.outputs[0], mix.inputs[2])
    tree.links.new(mix.outputs[0], add.inputs[1])


def _one_minus_output(b, socket, near):
    m = b.node("ShaderNodeMath", near, -250, -520, operation='SUBTRACT', use_clamp=True)
    m.inputs[0].default_value = 1.0
    b.tree.links.new(socket, m.inputs[1])
    return m.outputs[0]


def build_mean(material, image, colour):
    """Make ``material``'s tree (a new material) an Emission of ``colour`` × the
    lighting ``image`` (the fallback display)."""
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    output.target = 'ALL'
    output.location = (300, 0)
    b = _Builder(tree)
    mul = b.node("ShaderNodeVectorMath", output, -500, 0, operation='MULTIPLY')
    mul.inputs[0].default_value = tuple(float(c) for c in colour[:3])
    tree.links.new(b.light(image, output), mul.inputs[1])
    emission = b.node("ShaderNodeEmission", output, -250, 0)
    emission.inputs["Strength"].default_value = 1.0
    tree.links.new(mul.outputs[0], emission.inputs["Color"])
    tree.links.new(emission.outputs[0], output.inputs["Surface"])
    return material
