"""Baked results shown in Blender: a non-destructive hook-up of the maps' images
(made and stored by ``addon/map_images.py``).

:func:`hook_up` shows them through one Emission material
per image put on object-level slots (the user's materials untouched, what each
slot held recorded in ``obj["shadow_maps_hook"]``); :func:`restore`,
:func:`reapply` and :func:`clear` undo it.  Details and what still changes
Eevee's picture: ``docs/bake.md`` (Maps in Blender).
"""

import bpy

from . import (bake_scene, directional, display, display_mesh, light_groups, map_sampler,
               materials, mesh_layout, scene_io)
from .baked_state import (  # noqa: F401  (the record's read side, also results' API)
    DISPLAY_KIND_KEY, DISPLAY_SOURCE_KEY, DISPLAY_SPECULAR_KEY, HOOK_IMAGE_KEY, HOOK_KEY,
    HOOK_PREFIX, IMAGE_MODE_KEY, MODES, baked_image, has_bake, hook_record, image_mode,
    is_baked, is_hook_material, shown_materials, user_material, user_slot_materials)
from .display_mesh import alive


# ---------------------------------------------------------------- hook material

class MaterialIndex:
    """The hook and display materials by image, read in one pass over
    ``bpy.data.materials``: a bake hooking up N objects looks each image up in it
    (N passes over N materials made the writing quadratic: issue 32, finding 12)."""

    def __init__(self):
        self._by_image = {}
        for material in bpy.data.materials:
            image = material.get(HOOK_IMAGE_KEY)
            if image is not None:
                self.add(image, material)

        #: (kind, shapes...) -> [template material, its samplers, the images they show,
        #: the links cut from its outputs] or the exception its build raised
        self._templates = {}
        self._drops = []

    def of(self, image):
        return list(self._by_image.get(image.as_pointer(), ()))

    def made_like(self, key, images, build):
        """A new material for ``images`` (the map image first): the first call of a
        ``key`` and images' shapes (:func:`.map_sampler.shape`) builds a private
        template with ``build()`` (a material showing ``images``; what it raises is
        raised again for every later call of the same key), every call returns a copy
        of it, its lookups pointed at ``images`` first (:func:`.map_sampler.retarget`).

        Blender updates a node tree after each edit made from Python at a cost that
        grows with the materials in the file: building each of N materials' nodes
        made the writing quadratic (issue 32, finding 12); a copy and a few edits
        of one template do not."""
        full = (key,) + tuple(map_sampler.shape(i) for i in images)
        entry = self._templates.get(full)
        if isinstance(entry, Exception):
            raise entry
        if entry is None:
            try:
                with map_sampler.recording() as samplers:
                    template = build()
            except Exception as error:
                self._templates[full] = error
                raise
            template.name = TEMPLATE_NAME
            entry = self._templates[full] = [template, samplers, list(images),
                                             _cut_outputs(template.node_tree)]
        template, samplers, shown, cut = entry
        if [i.as_pointer() for i in shown] != [i.as_pointer() for i in images]:
            map_sampler.retarget(template.node_tree, samplers,
                                 {old.as_pointer(): new for old, new in zip(shown, images)})
            entry[2] = list(images)
        material = template.copy()
        material.use_fake_user = False
        tree = material.node_tree
        for from_node, k, to_node, j in cut:        # one update of the new tree each
            tree.links.new(tree.nodes[from_node].outputs[k], tree.nodes[to_node].inputs[j])
        return material

    def drop(self, material):
        """:func:`drop_if_unused` of ``material`` at :meth:`release`, with the others."""
        self._drops.append(material)

    def release(self):
        """At the end of a write: remove the templates of :meth:`made_like`, then the
        materials :meth:`drop` was given that nothing uses, and then their images
        nothing uses, all in one pass each (Blender's removal of one data-block walks
        the whole file: one removal per object made a rebake of N objects quadratic)."""
        templates = [e[0] for e in self._templates.values()
                     if not isinstance(e, Exception) and alive(e[0])]
        self._templates = {}
        drops, self._drops = self._drops, []
        materials = {m.as_pointer(): m for m in drops
                     if m is not None and alive(m) and is_hook_material(m) and m.users == 0}
        images = [m.get(HOOK_IMAGE_KEY) for m in materials.values()]
        bpy.data.batch_remove(templates + list(materials.values()))
        _remove_unused_images([i for i in images if i is not None])

    def add(self, image, material):
        self._by_image.setdefault(image.as_pointer(), []).append(material)


def _cut_outputs(tree):
    """Remove the links into ``tree``'s material outputs; returns them as [(from node
    name, output index, to node name, input index)]. Blender's update after an edit
    of a tree whose output it changes walks every node tree of the file (its cost
    grows with the materials); with nothing reaching the output it stays in the tree."""
    def index(sockets, socket):
        return [s.as_pointer() for s in sockets].index(socket.as_pointer())
    links = [l for l in tree.links if l.to_node.type == 'OUTPUT_MATERIAL']
    cut = [(l.from_node.name, index(l.from_node.outputs, l.from_socket), l.to_node.name,
            index(l.to_node.inputs, l.to_socket)) for l in links]
    for link in links:
        tree.links.remove(link)
    return cut


#: the name of :meth:`MaterialIndex.made_like`'s private templates (removed after a write)
TEMPLATE_NAME = "shadow_maps template"


def _candidates(image, index):
    return index.of(image) if index is not None else bpy.data.materials


def hook_material(image, index=None):
    """The hook material showing ``image`` (made once per image)."""
    for material in _candidates(image, index):
        if material.get(HOOK_IMAGE_KEY) == image and material.node_tree is not None:
            return material
    if index is not None and not light_groups.group_images(image):
        material = index.made_like(('HOOK',), [image], lambda: _new_hook(image))
    else:
        material = _new_hook(image)
    material.name = HOOK_PREFIX + image.name
    if index is not None:
        index.add(image, material)
    material[HOOK_IMAGE_KEY] = image
    return material


def _new_hook(image):
    """A new material showing ``image`` as emission (no hook record on it)."""
    material = bpy.data.materials.new(HOOK_PREFIX + image.name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    colour = light_groups.add_sum(tree, image, (-1100.0, 0.0))
    if colour is None:
        colour = map_sampler.add_bilinear(tree, image, (-450.0, 0.0))
    emission = tree.nodes.new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = 1.0
    emission.location = (-150, 0)
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    output.target = 'ALL'
    output.location = (100, 0)
    tree.links.new(colour, emission.inputs["Color"])
    tree.links.new(emission.outputs["Emission"], output.inputs["Surface"])
    return material


def _find_display(image, user, specular, index=None):
    for material in _candidates(image, index):
        if (material.get(HOOK_IMAGE_KEY) == image and material.get(DISPLAY_KIND_KEY)
                and material.get(DISPLAY_SOURCE_KEY) == user
                and bool(material.get(DISPLAY_SPECULAR_KEY, 0)) == bool(specular)
                and material.node_tree is not None):
            return material
    return None


def display_material(user, image, specular=False, warnings=None, index=None):
    """The lighting-mode display material of the user's material ``user`` (None: an
    empty slot) and the lighting ``image``: a copy of ``user`` whose diffuse BSDFs
    show the map times their own colour (:mod:`.display`), made once per (material,
    image, specular); set-ups it cannot reproduce fall back to the material's mean
    albedo × the map, with a line in ``warnings``."""
    found = _find_display(image, user, specular, index)
    if found is not None:
        return found
    label = "(no material)" if user is None else user.name
    material = None
    images = [image] + [d for d in (directional.direction_image(image),) if d is not None]
    templated = index is not None and not light_groups.group_images(image)
    if materials.uses_nodes(user):
        try:
            if templated:
                material = index.made_like(('COPY', user.as_pointer(), bool(specular)),
                                           images, lambda: _converted(user, image, specular))
            else:
                material = _converted(user, image, specular)
            kind = 'COPY'
        except display.Unsupported as error:
            where = f", node '{error.node.name}'" if error.node is not None else ""
            if warnings is not None:
                warnings.append(f"material '{user.name}'{where}: {error.reason}; its "
                                "lighting map is shown with its mean colour")
    if material is None:
        albedo = tuple(float(c) for c in materials.surface_of(user)["albedo"])
        if templated:
            material = index.made_like(('MEAN', albedo), images,
                                       lambda: _mean(image, albedo))
        else:
            material = _mean(image, albedo)
        kind = 'MEAN'
    material.name = f"{HOOK_PREFIX}{image.name} {label}"
    material[HOOK_IMAGE_KEY] = image
    material[DISPLAY_KIND_KEY] = kind
    material[DISPLAY_SPECULAR_KEY] = int(bool(specular))
    if user is not None:
        material[DISPLAY_SOURCE_KEY] = user
    if index is not None:
        index.add(image, material)
    return material


def _converted(user, image, specular):
    """A copy of the user's material showing the lighting ``image`` (:func:`.display.convert`;
    Unsupported: nothing is left)."""
    material = user.copy()
    material.use_fake_user = False
    try:
        display.convert(material, image, specular)
    except display.Unsupported:
        bpy.data.materials.remove(material)
        raise
    return material


def _mean(image, albedo):
    """A material showing the lighting ``image`` times the colour ``albedo``."""
    material = bpy.data.materials.new("shadow_maps display")
    display.build_mean(material, image, albedo)
    return material


def rename_materials(image, index=None):
    """Name the hook and display materials of ``image`` after its (new) name."""
    for material in _candidates(image, index):
        if material.get(HOOK_IMAGE_KEY) != image:
            continue
        if material.get(DISPLAY_KIND_KEY):
            source = material.get(DISPLAY_SOURCE_KEY)
            label = source.name if source is not None else "(no material)"
            material.name = f"{HOOK_PREFIX}{image.name} {label}"
        else:
            material.name = HOOK_PREFIX + image.name


def _object_level(slot):
    """(link, object-level material) of a slot, read without changing it."""
    link = slot.link
    if link == 'OBJECT':
        return link, slot.material
    slot.link = 'OBJECT'
    material = slot.material
    slot.link = link
    return link, material


def hook_up(obj, image, mode=None, specular=False, warnings=None, index=None):
    """Show ``image`` (on the ``ShadowMap`` UVs) on ``obj``.

    ``mode`` 'RADIANCE': the image holds outgoing radiance, shown by one Emission
    hook material per image; 'LIGHTING': it holds irradiance / pi, shown by a
    display material per (user material, image) that multiplies it with the
    material's own diffuse colour (``specular``: the specular lobes stay live);
    default: the image's own mode (:func:`image_mode`).  Unsupported node set-ups
    add a line to ``warnings`` (a list).  ``index``: a :class:`MaterialIndex` shared
    by the hook-ups of one bake.  How (materials, object-level slots, the record):
    docs/bake.md, Maps in Blender.

    Returns the material of the first slot.
    """
    if obj.type not in scene_io.BAKEABLE:
        raise ValueError(f"'{obj.name}' is not a mesh, curve or text")
    mode = image_mode(image) if mode is None else mode
    if mode not in MODES:
        raise ValueError(f"map mode must be one of {MODES}, not {mode!r}")
    record = hook_record(obj)
    old = shown_materials(record)
    if not is_baked(obj):
        added = 0
        if not obj.material_slots:
            obj.data.materials.append(None)
            added = 1
        links, materials = [], {}
        for k, slot in enumerate(obj.material_slots):
            link, mat = _object_level(slot)
            links.append(link)
            if mat is not None:
                materials[str(k)] = mat
        obj[HOOK_KEY] = {"image": image, "baked": 1, "links": links,
                         "materials": materials, "added_slots": added}
        record = obj[HOOK_KEY]
    record["image"] = image
    record["mode"] = mode
    record["specular"] = int(bool(specular))
    if mode == 'RADIANCE':
        material = hook_material(image, index)
        shown = [material] * len(obj.material_slots)
        record["material"] = material
        record["display"] = {}
    else:
        cache = {}
        shown = []
        for k in range(len(obj.material_slots)):
            user = user_material(obj, record, k)
            key = None if user is None else user.name_full
            if key not in cache:
                cache[key] = display_material(user, image, specular, warnings, index)
            shown.append(cache[key])
        if "material" in record:
            del record["material"]
        record["display"] = {str(k): m for k, m in enumerate(shown)}
    for slot, material in zip(obj.material_slots, shown):
        slot.link = 'OBJECT'
        slot.material = material
    for material in old:
        if material not in shown:
            if index is not None:
                index.drop(material)           # removed with the others at its release
            else:
                drop_if_unused(material)
    display_mesh.attach(obj)        # modifiers that change the topology: the helper's UVs
    return shown[0] if shown else None


def restore(obj):
    """Back to live lighting: every slot exactly as before ``hook_up``. Returns True if done.

    Lighting-mode display materials are dropped (made again from the user's
    materials, as they are then, by :func:`reapply`); the radiance hook material and
    the image stay with the record."""
    record = hook_record(obj)
    if record is None or not record.get("baked", 0):
        return False
    links = list(record.get("links", ()))
    materials = record.get("materials", {})
    for k, slot in enumerate(obj.material_slots):
        if k >= len(links):
            break
        slot.link = 'OBJECT'
        slot.material = materials.get(str(k))
        slot.link = links[k]
    added = int(record.get("added_slots", 0))
    mesh_materials = obj.data.materials
    if added and len(mesh_materials) == added and all(m is None for m in mesh_materials):
        mesh_materials.clear()      # clear() resizes the objects' slots too; pop() does not
    else:
        for _ in range(min(added, len(mesh_materials))):
            mesh_materials.pop()
    display_mesh.detach(obj)
    display = list(record.get("display", {}).values())
    record["baked"] = 0
    record["links"] = []
    record["materials"] = {}
    record["added_slots"] = 0
    record["display"] = {}
    for material in display:
        drop_if_unused(material)
    return True


def reapply(obj, specular=None, warnings=None):
    """Show the bake again after ``restore`` (in the mode its image was baked in;
    ``specular`` None: as last shown). Returns True when the image still exists."""
    record = hook_record(obj)
    if record is None or record.get("image") is None:
        return False
    if is_baked(obj):
        return True
    if specular is None:
        specular = bool(record.get("specular", 0))
    hook_up(obj, record["image"], mode=record.get("mode"), specular=specular,
            warnings=warnings)
    return True


def drop_if_unused(material):
    """Remove a hook (or display) material and then its image when nothing else
    uses them."""
    if material is None or not alive(material) or not is_hook_material(material):
        return
    image = material.get(HOOK_IMAGE_KEY)
    if material.users == 0:
        bpy.data.materials.remove(material)
    if image is not None and image.users == 0:
        _remove_image(image)


def _remove_unused_images(images):
    """:func:`_remove_image` of every image of ``images`` that nothing uses, in one
    pass (then their direction and light group images nothing uses, in another)."""
    unused = {i.as_pointer(): i for i in images if alive(i) and i.users == 0}
    parts = []
    for image in unused.values():
        parts += [gi for _, gi in light_groups.group_images(image)]
        parts.append(directional.direction_image(image))
    bpy.data.batch_remove(list(unused.values()))
    parts = {p.as_pointer(): p for p in parts if p is not None and alive(p)}
    bpy.data.batch_remove([p for p in parts.values() if p.users == 0])


def _remove_image(image):
    """Remove a bake's image, then its light groups' images nothing else uses."""
    parts = [gi for _, gi in light_groups.group_images(image)]
    directional.remove_image(image)
    for gi in parts:
        if alive(gi) and gi.users == 0:
            directional.remove_image(gi)


def _drop_default_settings(obj):
    """Remove ``obj["shadow_maps"]`` (the per-object settings' storage, which Blender
    creates as soon as the operators read ``obj.shadow_maps``) when it holds nothing
    but default values. A user's override (e.g. a texel size) is kept."""
    stored = obj.get("shadow_maps")
    if stored is None or not hasattr(obj, "shadow_maps"):
        return False
    properties = type(obj.shadow_maps).bl_rna.properties
    for key in stored.keys():
        prop = properties.get(key)
        if prop is None or getattr(prop, "default", None) is None:
            return False
        if getattr(prop, "is_array", False) or stored[key] != prop.default:
            return False
    del obj["shadow_maps"]
    return True


def clear(obj):
    """Remove everything Shadow Maps added to ``obj`` (docs/bake.md, Maps in Blender).

    Returns True if anything was removed."""
    changed = restore(obj)
    record = hook_record(obj)
    shown = image = None
    if record is not None:
        shown, image = shown_materials(record), record.get("image")
        del obj[HOOK_KEY]
        changed = True
    for material in shown or ():
        drop_if_unused(material)
    if image is not None and alive(image) and image.users == 0:
        _remove_image(image)
    if _drop_default_settings(obj):
        changed = True
    if display_mesh.remove(obj):
        changed = True
    if obj.type == 'MESH' and mesh_layout.remove_layout_data(obj.data):
        changed = True
    return changed


def clear_instancer(empty):
    """Remove what a bake of its collection instances put on an instancing empty
    (its UV shift and the collection record). Returns True if anything was there."""
    changed = False
    for key in (map_sampler.UV_SHIFT, bake_scene.INSTANCER_KEY):
        if key in empty.keys():
            del empty[key]
            changed = True
    if changed:
        empty.update_tag()
    return changed


def has_shadow_maps_data(obj):
    """True when ``clear`` would remove something from ``obj``."""
    if obj.type == 'EMPTY':
        return any(k in obj.keys() for k in (map_sampler.UV_SHIFT, bake_scene.INSTANCER_KEY))
    if hook_record(obj) is not None or display_mesh.helper_of(obj) is not None:
        return True
    if display_mesh.modifiers_of(obj):
        return True
    if obj.type != 'MESH':
        return False
    mesh = obj.data
    return (mesh.uv_layers.get(scene_io.UV_MAP) is not None
            or mesh.attributes.get(scene_io.FACE_ATTRIBUTE) is not None
            or mesh.color_attributes.get(scene_io.CLUSTER_COLOR_ATTRIBUTE) is not None
            or mesh_layout.LAYOUT_KEY in mesh.keys())


