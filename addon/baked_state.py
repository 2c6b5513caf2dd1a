"""What a bake left on objects, images and materials, read without changing anything.

The keys of the hook record (``obj["shadow_maps_hook"]``) and of the images and
materials a bake makes, and the functions that read them.  The bottom of the
display modules: :mod:`.results` writes these records, :mod:`.directional`,
:mod:`.map_images` and :mod:`.materials` read them from here.
"""

HOOK_KEY = "shadow_maps_hook"
HOOK_IMAGE_KEY = "shadow_maps_image"      # on a hook material: its image
HOOK_PREFIX = "ShadowMaps "
IMAGE_MODE_KEY = "shadow_maps_mode"       # on a baked image: 'RADIANCE' or 'LIGHTING'
#: on a lighting-mode display material: the user's material it shows (absent: none)
DISPLAY_SOURCE_KEY = "shadow_maps_source"
DISPLAY_KIND_KEY = "shadow_maps_display"  # 'COPY' (the user's nodes) or 'MEAN' (fallback)
DISPLAY_SPECULAR_KEY = "shadow_maps_specular"
MODES = ('RADIANCE', 'LIGHTING')


def is_hook_material(material):
    """True for the materials Shadow Maps made to show a bake (radiance hook or
    lighting display)."""
    return material is not None and material.get(HOOK_IMAGE_KEY) is not None


def hook_record(obj):
    """The hook record of ``obj`` (an IDProperty group), None when it never showed a bake."""
    return obj.get(HOOK_KEY)


def is_baked(obj):
    """True while ``obj`` shows its bake."""
    record = hook_record(obj)
    return record is not None and bool(record.get("baked", 0))


def has_bake(obj):
    """True when ``obj`` has a bake that ``reapply`` can show (its image exists)."""
    record = hook_record(obj)
    return record is not None and record.get("image") is not None


def user_material(obj, record, k):
    """The user's material of slot ``k`` while ``record`` (baked) holds what the
    slots held: the recorded object-level one, or the mesh's."""
    links = list(record.get("links", ()))
    if k < len(links) and links[k] == 'OBJECT':
        return record.get("materials", {}).get(str(k))
    mesh_materials = obj.data.materials
    return mesh_materials[k] if k < len(mesh_materials) else None


def shown_materials(record):
    """The hook and display materials a record refers to."""
    if record is None:
        return []
    out = [record.get("material")] + list(record.get("display", {}).values())
    return [m for m in out if m is not None]


def image_mode(image):
    """'RADIANCE' or 'LIGHTING': what a baked image holds (images of earlier
    versions: radiance)."""
    mode = image.get(IMAGE_MODE_KEY, 'RADIANCE') if image is not None else 'RADIANCE'
    return mode if mode in MODES else 'RADIANCE'


def user_slot_materials(obj):
    """The user's material per slot (what the slots hold without the hook)."""
    record = hook_record(obj)
    if record is None or not record.get("baked", 0):
        return [slot.material for slot in obj.material_slots]
    links = list(record.get("links", ()))
    materials = record.get("materials", {})
    mesh_materials = obj.data.materials
    n = len(obj.material_slots) - int(record.get("added_slots", 0))
    out = []
    for k in range(max(n, 0)):
        if k < len(links) and links[k] == 'OBJECT':
            out.append(materials.get(str(k)))
        else:
            out.append(mesh_materials[k] if k < len(mesh_materials) else None)
    return out


def baked_image(obj):
    """The image ``obj`` shows (or last showed) as its bake, or None."""
    record = hook_record(obj)
    return record.get("image") if record is not None else None
