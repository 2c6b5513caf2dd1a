"""Read materials the way Cycles sees a diffuse surface; never modifies them.

:func:`surface_of` turns a material into a Lambertian albedo (linear RGB; above
1 only from Add shaders) plus an emitted radiance (linear RGB, colour ×
strength), with an optional albedo image and its UV map;
unsupported node set-ups fall back to a socket value or an image's mean colour
with a warning naming material and node.  The rules, node by node, and what
they ignore: ``docs/bake.md`` (Materials).
"""

import bpy
import numpy as np

from . import baked_state
from .images import image_mean

DEFAULT_ALBEDO = (0.8, 0.8, 0.8)


# ---------------------------------------------------------------- node graph walking

def linked_from(socket):
    """The (node, output socket) feeding ``socket``, through Reroutes; None if unlinked."""
    seen = 0
    while socket.is_linked and seen < 64:
        link = socket.links[0]
        if not link.is_valid or link.is_muted:
            return None
        node = link.from_node
        if node.type == 'REROUTE':
            socket = node.inputs[0]
            seen += 1
            continue
        return node, link.from_socket
    return None


def _value3(socket):
    value = np.asarray(socket.default_value[:], np.float64)
    return value[:3] if value.size >= 3 else np.repeat(value[:1], 3)


class _Reader:
    """One material's walk; collects warnings."""

    def __init__(self, material):
        self.material = material
        self.warnings = []
        self.varies = False     # an albedo colour fed by a texture or another node

    def warn(self, node, text):
        self.warnings.append(f"material '{self.material.name}', node '{node.name}': {text}")

    def scalar(self, node, name, default=0.0):
        socket = node.inputs.get(name)
        if socket is None:
            return default
        if socket.is_linked and linked_from(socket) is not None:
            self.warn(node, f"'{name}' is linked; its unlinked value is used")
        return float(socket.default_value)

    def colour(self, node, name, allow_image=True):
        """Returns (rgb (3,), image or None, uv_map)."""
        socket = node.inputs.get(name)
        if socket is None:
            return np.zeros(3), None, ''
        source = linked_from(socket)
        if source is None:
            return _value3(socket), None, ''
        from_node, from_socket = source
        if from_node.type == 'RGB':
            return _value3(from_node.outputs[0]), None, ''
        if allow_image:
            self.varies = True
        if from_node.type == 'TEX_IMAGE' and from_node.image is not None:
            image = from_node.image
            if from_socket.identifier != 'Color':
                self.warn(from_node, "its Alpha output is used as a colour; the socket value "
                          "is used instead")
                return _value3(socket), None, ''
            uv = self._uv_of(from_node)
            if uv is None or not allow_image:
                reason = ("its Vector input is neither unlinked nor a UV Map node"
                          if uv is None else "emission textures are not supported")
                self.warn(from_node, f"{reason}; the image's mean colour is used")
                return self._mean(from_node, image, socket), None, ''
            return self._mean(from_node, image, socket), image, uv
        self.warn(from_node, f"'{name}' is fed by an unsupported node "
                  f"({from_node.bl_idname}); the socket's default value is used")
        return _value3(socket), None, ''

    def _mean(self, node, image, socket):
        try:
            return image_mean(image)
        except (ValueError, RuntimeError) as error:
            self.warn(node, f"{error}; the socket's default value is used")
            return _value3(socket)

    def _uv_of(self, tex_node):
        vector = tex_node.inputs.get("Vector")
        if vector is None:
            return ''
        source = linked_from(vector)
        if source is None:
            return ''
        node, _ = source
        if node.type == 'UVMAP':
            return node.uv_map
        return None

    def shader(self, socket, depth=0):
        """dict(albedo, image, uv, factor, emission) of the shader feeding ``socket``."""
        none = dict(albedo=np.zeros(3), image=None, uv='', factor=1.0, emission=np.zeros(3))
        source = linked_from(socket)
        if source is None or depth > 32:
            return none
        node, _ = source
        kind = node.type
        if kind == 'BSDF_PRINCIPLED':
            rgb, image, uv = self.colour(node, "Base Color")
            weight = ((1.0 - self.scalar(node, "Metallic"))
                      * (1.0 - self.scalar(node, "Transmission Weight")))
            emission_rgb, _, _ = self.colour(node, "Emission Color", allow_image=False)
            emission = emission_rgb * self.scalar(node, "Emission Strength")
            return dict(albedo=rgb * weight, image=image, uv=uv, factor=weight,
                        emission=emission)
        if kind == 'BSDF_DIFFUSE':
            rgb, image, uv = self.colour(node, "Color")
            return dict(none, albedo=rgb, image=image, uv=uv)
        if kind == 'EMISSION':
            rgb, _, _ = self.colour(node, "Color", allow_image=False)
            return dict(none, emission=rgb * self.scalar(node, "Strength"))
        if kind in ('MIX_SHADER', 'ADD_SHADER'):
            if kind == 'MIX_SHADER':
                fac_socket = node.inputs[0]
                if fac_socket.is_linked and linked_from(fac_socket) is not None:
                    self.warn(node, "the factor is linked; its unlinked value is used")
                f = min(max(float(fac_socket.default_value), 0.0), 1.0)
                weights = (1.0 - f, f)
                a = self.shader(node.inputs[1], depth + 1)
                b = self.shader(node.inputs[2], depth + 1)
            else:
                weights = (1.0, 1.0)
                a = self.shader(node.inputs[0], depth + 1)
                b = self.shader(node.inputs[1], depth + 1)
            return self._combine(node, a, b, *weights)
        if kind == 'HOLDOUT':
            return none
        rgb_socket = node.inputs.get("Color")
        if rgb_socket is not None:
            rgb, _, _ = self.colour(node, "Color", allow_image=False)
            self.warn(node, f"{node.bl_idname} is read as a diffuse surface of its Color")
            return dict(none, albedo=rgb)
        self.warn(node, f"{node.bl_idname} is not supported; diffuse grey 0.8 is used")
        return dict(none, albedo=np.array(DEFAULT_ALBEDO))

    def _combine(self, node, a, b, wa, wb):
        out = dict(albedo=wa * a["albedo"] + wb * b["albedo"], image=None, uv='', factor=1.0,
                   emission=wa * a["emission"] + wb * b["emission"])
        has_a = a["image"] is not None and wa > 0.0
        has_b = b["image"] is not None and wb > 0.0
        a_reflects = bool(np.any(wa * a["albedo"] > 0.0))
        b_reflects = bool(np.any(wb * b["albedo"] > 0.0))
        if has_a and not has_b and not b_reflects:
            out.update(image=a["image"], uv=a["uv"], factor=a["factor"] * wa)
        elif has_b and not has_a and not a_reflects:
            out.update(image=b["image"], uv=b["uv"], factor=b["factor"] * wb)
        elif has_a or has_b:
            self.warn(node, "an image-textured albedo mixed with another reflecting shader; "
                      "the image's mean colour is used")
        return out


# ---------------------------------------------------------------- public

def uses_nodes(material):
    """True when ``material`` (None: no) is shaded by its node tree (Blender 5.0 has no
    ``use_nodes``: a tree is always used)."""
    if material is None or material.node_tree is None:
        return False
    return bpy.app.version >= (5, 0, 0) or bool(material.use_nodes)


def surface_of(material):
    """How Cycles shades ``material`` as a diffuse reflector plus emitter (docs/bake.md).

    Returns
    -------
    dict with
        ``albedo`` (3,) float64 linear RGB — the constant albedo (with an image, its
        mean colour × ``albedo_factor``: a fall-back and an estimate);
        ``albedo_image`` bpy.types.Image or None;
        ``albedo_factor`` float, multiplies the image's colours;
        ``uv_map`` str, the image's UV map ('' = the object's active render UV map);
        ``emission`` (3,) float64 linear RGB radiance;
        ``varies`` bool, the albedo colour is fed by an image or another node (it
        varies over the surface: Automatic maps are lighting maps, addon/map_mode.py);
        ``warning`` str, '' when the material was read exactly.
    """
    if material is None:
        return dict(albedo=np.array(DEFAULT_ALBEDO), albedo_image=None, albedo_factor=1.0,
                    uv_map='', emission=np.zeros(3), warning='', varies=False)
    if not uses_nodes(material):
        return dict(albedo=np.asarray(material.diffuse_color[:3], np.float64),
                    albedo_image=None, albedo_factor=1.0, uv_map='', emission=np.zeros(3),
                    warning='', varies=False)
    reader = _Reader(material)
    output = material.node_tree.get_output_node('CYCLES')
    if output is None:
        result = dict(albedo=np.zeros(3), image=None, uv='', factor=1.0, emission=np.zeros(3))
        reader.warnings.append(f"material '{material.name}' has no active Material Output; "
                               "it renders black")
    else:
        result = reader.shader(output.inputs["Surface"])
    return dict(albedo=np.asarray(result["albedo"], np.float64),
                albedo_image=result["image"], albedo_factor=float(result["factor"]),
                uv_map=result["uv"], emission=np.asarray(result["emission"], np.float64),
                warning="; ".join(dict.fromkeys(reader.warnings)), varies=reader.varies)


def object_materials(obj):
    """The user's material per slot of ``obj`` (None for an empty slot).

    While the object shows a bake (``results.hook_up``) its slots hold the hook
    material; the user's materials are read from the hook's record instead.
    An object without slots gives ``[None]``.
    """
    materials = baked_state.user_slot_materials(obj)
    return materials if materials else [None]
