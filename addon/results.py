"""Baked results back into Blender: atlas images, storage, and a non-destructive hook-up.

Images
------
``new_atlas_image`` makes a packed float RGBA image from OpenEXR pages (linear,
**float32**, RGBA, ZIP — lossless; written with ``save_render`` and a scratch scene
because ``Image.save()`` of a generated float image writes sRGB-encoded values into
the EXR). One page is a plain image (source 'FILE'); several pages make a UDIM image
(source 'TILED'), page k = tile 1001 + k, each tile its own size (the ``ShadowMap``
UV map already shifts page k by (k % 10, k // 10)). Blender 4.5 has no Python access
to the pixels of tiles after the first, hence the files: they are written to a
temporary folder as ``<name>.<tile>.exr``, loaded as one image, packed and deleted.

``store_image`` keeps an image with the .blend:

- saved .blend: the packed EXR data written byte for byte next to it,
  ``//shadow_maps/<scene>/<name>.exr`` (or ``<name>.<UDIM>.exr`` for tiles), relative
  paths, then unpacked. File names are unique per image: a name that is not a safe
  file name as it stands (``a/b``) gets 8 hex digits of its hash (``a_b 1f3e...``), and
  a name already used in the folder by another image or .blend file gets one too.
  ``MapFolder`` never writes through a symbolic link, and never replaces a file it
  did not write: the folder's hidden record ``.shadow_maps.json`` lists each file
  written (image, .blend, SHA-256); a file of a map's name that is not listed, or
  changed since, is refused with a message naming it (a file not listed that the
  open .blend's own baked images load is taken as the add-on's: maps written before
  the record existed). Files go to a temporary file
  in the folder, then ``os.replace``; all of a bake's files before any image changes.
- never-saved .blend (``bpy.data.filepath == ''``): left packed, and saved inside the
  .blend whenever the user saves it (baking never requires saving first).

Hook-up (baked lighting)
------------------------
``hook_up`` never edits the user's materials or the mesh's material list: one hook
material per image, ``"ShadowMaps <image>"`` (UV Map "ShadowMap" → Image Texture,
linear, EXTEND → Emission strength 1 → Material Output), is put on every material
slot of the object as an object-level override (slot link 'OBJECT'). What each slot
held before — its link and its object-level material (a 'DATA' slot can hold one
too) — is recorded in the object's custom property ``shadow_maps_hook``
(an ID-property group: ``image``, ``material``, ``baked`` 0/1, ``links`` list,
``materials`` {slot index: material}, ``added_slots``). An object without slots
gets one empty mesh slot (``added_slots`` = 1), removed again on restore.

An Emission-only shader is not lit by lamps or the world, in Eevee or Cycles, so
nothing is counted twice on baked objects (objects left unbaked *are* lit by the
baked surfaces' emission). What still changes Eevee's picture, and is left to the
user (never changed silently): view transform / look / exposure / gamma (display
only; the scene-linear render values stay exact), the film filter size (blurs
texels), motion blur, depth of field, volumes in front of the surface, compositor
glare (and ``eevee.use_bloom`` in Eevee Legacy, Blender 4.1 and older). Eevee samples
image textures as half float (``Image.use_half_precision``, Blender's default, kept):
the render matches the float32 maps to 1.5e-3 relative (measured in
``tests/blender/test_results.py``).

``restore`` puts every slot back exactly (link, object-level material), keeps the
hook material and the image (the record keeps them alive) so ``reapply`` can show
the bake again. ``clear`` restores, then removes everything Shadow Maps added to
the object: the record, the hook material and the image when no other object or
material still uses them, the ``ShadowMap`` UV map, the ``shadow_map_face`` and
``shadow_map_cluster`` attributes, ``mesh["shadow_maps_layout"]``, and the object's
``obj["shadow_maps"]`` settings storage when it holds only defaults (Blender creates
it when an operator merely reads ``obj.shadow_maps``; a user's override is kept).
The UV map / colour attribute that was active before is not re-activated. Image files
already written to ``//shadow_maps/`` are kept on disk (other saved versions of the
.blend may point at them); only the datablocks go.
"""

import contextlib
import hashlib
import json
import os
import shutil
import tempfile

import bpy
import numpy as np

from . import scene_io

HOOK_KEY = "shadow_maps_hook"
HOOK_IMAGE_KEY = "shadow_maps_image"      # on a hook material: its image
HOOK_PREFIX = "ShadowMaps "
FIRST_TILE = 1001


# ---------------------------------------------------------------- images

def _check_page(k, size, pixels):
    width, height = (int(v) for v in size)
    array = np.asarray(pixels, np.float32)
    if array.shape != (height, width, 4):
        raise ValueError(f"page {k}: pixels of shape {array.shape}, expected "
                         f"({height}, {width}, 4) for a {width}×{height} page")
    return width, height, array


def _write_exr(width, height, array, path):
    """Write one page as a linear float32 RGBA OpenEXR (ZIP) file.

    ``Image.save()`` of a generated float image writes sRGB-encoded values into the
    EXR (and flips the image to 'sRGB'), so ``save_render`` with a scratch scene's
    image settings is used instead: it writes scene-linear float32.
    """
    page = bpy.data.images.new("shadow_maps scratch page", width, height, alpha=True,
                               float_buffer=True)
    scratch = bpy.data.scenes.new("shadow_maps scratch scene")
    try:
        settings = scratch.render.image_settings
        settings.file_format = 'OPEN_EXR'
        settings.color_mode = 'RGBA'
        settings.color_depth = '32'
        settings.exr_codec = 'ZIP'
        page.pixels.foreach_set(array.ravel())
        page.save_render(path, scene=scratch)
    finally:
        bpy.data.scenes.remove(scratch)
        bpy.data.images.remove(page)


write_exr = _write_exr  # public: one page to a float32 linear EXR file


def new_atlas_image(name, pages, pixels):
    """A float RGBA image of the atlas pages (packed); a UDIM image when there are several.

    Parameters
    ----------
    name : str
    pages : list of (W, H)
    pixels : list of (H, W, 4) float32, row 0 at the bottom, linear radiance

    Returns
    -------
    bpy.types.Image, source 'FILE' (one page) or 'TILED' (tiles 1001 + k), packed
    float32 linear EXR data; ``store_image`` decides where it lives.
    """
    if not pages or len(pages) != len(pixels):
        raise ValueError("one pixel array per page is needed, and at least one page")
    checked = [_check_page(k, size, px) for k, (size, px) in enumerate(zip(pages, pixels))]
    tiled = len(checked) > 1
    folder = tempfile.mkdtemp(prefix="shadow_maps_")
    stem = safe_filename(name)
    try:
        for k, (width, height, array) in enumerate(checked):
            filename = f"{stem}.{FIRST_TILE + k}.exr" if tiled else f"{stem}.exr"
            _write_exr(width, height, array, os.path.join(folder, filename))
        first = f"{stem}.{FIRST_TILE}.exr" if tiled else f"{stem}.exr"
        image = bpy.data.images.load(os.path.join(folder, first), check_existing=False)
        try:
            if tiled:
                image.source = 'TILED'
                image.filepath = os.path.join(folder, f"{stem}.<UDIM>.exr")
                numbers = sorted(tile.number for tile in image.tiles)
                if numbers != list(range(FIRST_TILE, FIRST_TILE + len(checked))):
                    raise RuntimeError(f"'{name}': Blender found tiles {numbers}")
            image.name = name
            image.pack()
        except Exception:
            bpy.data.images.remove(image)
            raise
        return image
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def image_folder(blend_filepath, scene_name):
    """Absolute folder of a scene's stored maps: ``<blend dir>/shadow_maps/<scene>``."""
    return os.path.join(os.path.dirname(os.path.abspath(blend_filepath)), "shadow_maps",
                        safe_filename(scene_name))


def safe_filename(name):
    """``name`` usable as a file or folder name on every system (spaces are kept)."""
    cleaned = "".join("_" if c in '<>:"/\\|?*' or ord(c) < 32 else c for c in name)
    cleaned = cleaned.strip(" .")
    return cleaned or "_"


def _is_packed(image):
    return image.packed_file is not None or len(image.packed_files) > 0


# ---------------------------------------------------------------- files on disk

#: The record of the files Shadow Maps wrote into a folder (hidden, JSON): file name
#: -> {"blend": .blend file name ('' never saved), "image": image name, "sha256"}.
MANIFEST = ".shadow_maps.json"
MANIFEST_FORMAT = "shadow_maps files"


class MapFileError(Exception):
    """A map file that must not be written (a link, a user's file); one line, with
    what to do."""


def map_stem(name):
    """The file stem of image ``name``: the name itself when it is a safe file name,
    else its safe form plus 8 hex digits of the name's SHA-1, so that names which
    differ only in unsafe characters (``a/b`` and ``a_b``) never share a file."""
    safe = safe_filename(name)
    if safe == name and len(safe.encode()) <= 120:
        return safe
    digest = hashlib.sha1(name.encode("utf-8")).hexdigest()[:8]
    return f"{safe[:80].rstrip(' .')} {digest}"


def _sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _no_link(path):
    if os.path.islink(path):
        raise MapFileError(f"{path} is a symbolic link: Shadow Maps never writes through "
                           f"links; remove the link (or choose another folder) and bake again")


class MapFolder:
    """One folder Shadow Maps writes maps into (``//shadow_maps/<scene>`` or ``--out``).

    Never writes through a symbolic link (the folder's own components below ``root``,
    each file); never replaces a file it did not write: the folder's :data:`MANIFEST`
    records every file written with its SHA-256, and a file of a map's name that is
    not recorded, or has changed since, is refused. Files are written to a temporary
    file in the folder first and moved into place with ``os.replace`` (which replaces
    a link itself, never its target).
    """

    def __init__(self, folder, blend="", root=None, adopt=()):
        self.folder = os.path.abspath(folder)
        self.blend = blend
        self.root = os.path.abspath(root) if root else None
        #: absolute paths of files this .blend's own bakes show (a folder written before
        #: the record existed, or whose record was deleted): not a user's file
        self.adopt = {os.path.normcase(os.path.abspath(p)) for p in adopt}

    # -- checks (nothing written)
    def _check_folder(self):
        path = self.folder
        if self.root is not None:
            rel = os.path.relpath(path, self.root)
            parts = [] if rel == "." else rel.split(os.sep)
            for k in range(1, len(parts) + 1):
                _no_link(os.path.join(self.root, *parts[:k]))
        if os.path.lexists(path) and not os.path.isdir(path):
            raise MapFileError(f"{path} is not a folder: choose another path for the maps")

    def _manifest_path(self):
        return os.path.join(self.folder, MANIFEST)

    def manifest(self):
        """{file name: entry} of what Shadow Maps wrote here ({} when nothing)."""
        path = self._manifest_path()
        if not os.path.lexists(path):
            return {}
        _no_link(path)
        try:
            with open(path, encoding="utf-8") as handle:
                data = json.load(handle)
            files = data["files"] if data.get("format") == MANIFEST_FORMAT else None
            if not isinstance(files, dict):
                raise ValueError("not a Shadow Maps record")
        except (OSError, ValueError, KeyError, AttributeError, TypeError) as error:
            raise MapFileError(f"{path}: unreadable record of the maps ({error}); delete it "
                               "(files it listed are then treated as your own)") from None
        return {k: v for k, v in files.items() if isinstance(v, dict)}

    def _owner(self, entry):
        return entry.get("blend", ""), entry.get("image", "")

    def plan(self, names):
        """File stems of images ``names`` here: {name: stem}, unique per image
        (case-insensitively) against each other and against files written here for
        other images or other .blend files."""
        self._check_folder()
        record = self.manifest()
        others = {}            # stem (casefold) -> owner, from the record
        for filename, entry in record.items():
            stem = entry.get("stem") or self._stem_of(filename)
            others.setdefault(stem.casefold(), self._owner(entry))
        taken, out = {}, {}
        # names that are safe file names first, so that they keep their own name when
        # they can (in sorted order: of "Cube" and "cube", "Cube"); then the others
        ordered = sorted(set(names), key=lambda n: (map_stem(n) != n, n))
        for name in ordered:
            owner = (self.blend, name)
            candidates = [name] if map_stem(name) == name else []
            base = safe_filename(name)[:80].rstrip(" .") or "_"
            digest = hashlib.sha1(name.encode("utf-8")).hexdigest()[:8]
            candidates += [f"{base} {digest}"] + [f"{base} {digest}-{k}" for k in range(2, 100)]
            for candidate in candidates:
                key = candidate.casefold()
                if key in taken or others.get(key, owner) != owner:
                    continue
                taken[key] = name
                out[name] = candidate
                break
            else:
                raise MapFileError(f"{self.folder}: no free file name for '{name}'")
        return out

    def check(self, filenames):
        """Refuse (MapFileError) when any of ``filenames`` may not be written here."""
        self._check_folder()
        record = self.manifest()
        for filename in filenames:
            path = os.path.join(self.folder, filename)
            if not os.path.lexists(path):
                continue
            _no_link(path)
            if not os.path.isfile(path):
                raise MapFileError(f"{path} is in the way of a map (not a file): move it "
                                   "away and bake again")
            entry = record.get(filename)
            if entry is None and os.path.normcase(path) in self.adopt:
                continue
            if entry is None:
                raise MapFileError(f"{path} was not written by Shadow Maps: move or rename "
                                   "it, then bake again (it is never overwritten)")
            if entry.get("sha256") != _sha256(path):
                raise MapFileError(f"{path} has changed since Shadow Maps wrote it: move or "
                                   "rename it (or delete it), then bake again")

    def check_stems(self, stems):
        """:meth:`check` for every file a map of these stems may use (``<stem>.exr``,
        ``<stem>.<tile>.exr``), before the bake knows its page count."""
        wanted = {f"{stem}.exr" for stem in stems}
        if os.path.isdir(self.folder):
            for filename in os.listdir(self.folder):
                if any(filename.startswith(stem + ".") and filename.endswith(".exr")
                       and filename[len(stem) + 1:-4].isdigit() for stem in stems):
                    wanted.add(filename)
        self.check(sorted(wanted))

    # -- writing
    def write(self, files):
        """Write ``files`` [(file name, bytes, image name)] (all or none: temporary
        files first, then each moved into place), then the record. Returns the paths."""
        self.check([filename for filename, _, _ in files])
        os.makedirs(self.folder, exist_ok=True)
        self._check_folder()
        staged = []
        try:
            for filename, data, image in files:
                fd, temp = tempfile.mkstemp(prefix=".shadow_maps_", suffix=".tmp",
                                            dir=self.folder)
                staged.append((temp, filename, image, hashlib.sha256(data).hexdigest()))
                with os.fdopen(fd, "wb") as handle:
                    handle.write(data)
        except BaseException:
            for temp, *_ in staged:
                with contextlib.suppress(OSError):
                    os.unlink(temp)
            raise
        record = self.manifest()
        paths = []
        for temp, filename, image, digest in staged:
            path = os.path.join(self.folder, filename)
            os.replace(temp, path)
            record[filename] = {"blend": self.blend, "image": image,
                                "stem": self._stem_of(filename), "sha256": digest}
            paths.append(path)
        self._write_manifest(record)
        return paths

    @staticmethod
    def _stem_of(filename):
        stem = filename[:-4] if filename.endswith(".exr") else filename
        head, dot, tail = stem.rpartition(".")
        return head if dot and tail.isdigit() else stem

    def _write_manifest(self, record):
        fd, temp = tempfile.mkstemp(prefix=".shadow_maps_", suffix=".tmp", dir=self.folder)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as handle:
                json.dump({"format": MANIFEST_FORMAT, "version": 1,
                           "files": dict(sorted(record.items()))}, handle, indent=1)
            os.replace(temp, self._manifest_path())
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(temp)
            raise

    def image_files(self, image, stem):
        """[(file name, EXR bytes)] of a baked image (packed data, or its files)."""
        tiled = image.source == 'TILED'
        out = []
        if _is_packed(image):
            for packed in image.packed_files:
                filename = f"{stem}.{packed.tile_number}.exr" if tiled else f"{stem}.exr"
                out.append((filename, bytes(packed.packed_file.data)))
        else:
            source = bpy.path.abspath(image.filepath_raw)
            for tile in ([t.number for t in image.tiles] if tiled else [None]):
                src = source.replace("<UDIM>", str(tile)) if tile is not None else source
                with open(src, "rb") as handle:
                    out.append((f"{stem}.{tile}.exr" if tiled else f"{stem}.exr",
                                handle.read()))
        return out

    def write_images(self, images):
        """Write {name: image} here (names as planned); returns {name: (stem, paths)}."""
        stems = self.plan(images)
        files = [(filename, data, name) for name, image in images.items()
                 for filename, data in self.image_files(image, stems[name])]
        paths = self.write(files)
        by_name = {name: (stems[name], []) for name in images}
        for (_, _, name), path in zip(files, paths):
            by_name[name][1].append(path)
        return by_name


def own_map_files():
    """Absolute paths of the files the open .blend's baked images are loaded from
    (UDIM tiles each): maps this .blend's earlier bakes wrote."""
    paths = set()
    for obj in bpy.data.objects:
        image = baked_image(obj)
        if image is None or _is_packed(image) or not image.filepath_raw:
            continue
        source = bpy.path.abspath(image.filepath_raw)
        if image.source == 'TILED':
            paths.update(source.replace("<UDIM>", str(t.number)) for t in image.tiles)
        else:
            paths.add(source)
    return paths


def maps_folder(blend_filepath, scene_name):
    """The :class:`MapFolder` of a saved .blend's scene (``//shadow_maps/<scene>``)."""
    return MapFolder(image_folder(blend_filepath, scene_name),
                     blend=os.path.basename(blend_filepath),
                     root=os.path.dirname(os.path.abspath(blend_filepath)),
                     adopt=own_map_files())


def check_store(blend_filepath, scene_name, names):
    """Refuse (MapFileError) before a bake when its maps could not be stored."""
    if not blend_filepath:
        return
    folder = maps_folder(blend_filepath, scene_name)
    folder.check_stems(folder.plan(names).values())


def store_images(images, blend_filepath, scene_name):
    """Keep {name: image} with the .blend: EXR files next to a saved one, else packed.

    The packed EXR data (from ``new_atlas_image``) is written out byte for byte, so
    the files are exactly the float32 linear pages; all files are written (or none,
    MapFileError / OSError) before any image changes.

    Returns {name: the image's (relative) file path, or '' when packed}.
    """
    for image in images.values():
        if not _is_packed(image):
            image.pack()
    if not blend_filepath:
        out = {}
        for name, image in images.items():
            # stays packed; the path is where "Unpack > Use Original" will write it
            stem = map_stem(name)
            filename = f"{stem}.<UDIM>.exr" if image.source == 'TILED' else f"{stem}.exr"
            image.filepath_raw = f"//shadow_maps/{safe_filename(scene_name)}/{filename}"
            out[name] = ''
        return out
    folder = maps_folder(blend_filepath, scene_name)
    written = folder.write_images(images)
    out = {}
    for name, image in images.items():
        stem = written[name][0]
        filename = f"{stem}.<UDIM>.exr" if image.source == 'TILED' else f"{stem}.exr"
        path = os.path.join(folder.folder, filename)
        relative = bpy.path.relpath(path) if bpy.data.filepath else path
        image.filepath_raw = relative
        image.unpack(method='REMOVE')
        image.reload()
        out[name] = relative
    return out


def store_image(image, blend_filepath, scene_name, name):
    """:func:`store_images` of one image. Returns its (relative) path, or '' when packed."""
    return store_images({name: image}, blend_filepath, scene_name)[name]


# ---------------------------------------------------------------- hook material

def _hook_material(image):
    """The hook material showing ``image`` (made once per image)."""
    for material in bpy.data.materials:
        if material.get(HOOK_IMAGE_KEY) == image and material.node_tree is not None:
            return material
    material = bpy.data.materials.new(HOOK_PREFIX + image.name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    material[HOOK_IMAGE_KEY] = image
    tree = material.node_tree
    tree.nodes.clear()
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = scene_io.UV_MAP
    uv.location = (-700, 0)
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    texture.interpolation = 'Linear'
    texture.extension = 'EXTEND'
    texture.location = (-450, 0)
    emission = tree.nodes.new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = 1.0
    emission.location = (-150, 0)
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    output.target = 'ALL'
    output.location = (100, 0)
    tree.links.new(uv.outputs["UV"], texture.inputs["Vector"])
    tree.links.new(texture.outputs["Color"], emission.inputs["Color"])
    tree.links.new(emission.outputs["Emission"], output.inputs["Surface"])
    tree.nodes.active = texture
    return material


def is_hook_material(material):
    return material is not None and material.get(HOOK_IMAGE_KEY) is not None


def _record(obj):
    return obj.get(HOOK_KEY)


def is_baked(obj):
    """True while ``obj`` shows its bake."""
    record = _record(obj)
    return record is not None and bool(record.get("baked", 0))


def has_bake(obj):
    """True when ``obj`` has a bake that ``reapply`` can show (its image exists)."""
    record = _record(obj)
    return record is not None and record.get("image") is not None


def _object_level(slot):
    """(link, object-level material) of a slot, read without changing it."""
    link = slot.link
    if link == 'OBJECT':
        return link, slot.material
    slot.link = 'OBJECT'
    material = slot.material
    slot.link = link
    return link, material


def hook_up(obj, image):
    """Show ``image`` (radiance, on the ``ShadowMap`` UVs) on ``obj``; see module doc.

    Returns the hook material.
    """
    if obj.type != 'MESH':
        raise ValueError(f"'{obj.name}' is not a mesh")
    material = _hook_material(image)
    record = _record(obj)
    old_material = record.get("material") if record is not None else None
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
        obj[HOOK_KEY] = {"image": image, "material": material, "baked": 1, "links": links,
                         "materials": materials, "added_slots": added}
    else:
        record["image"] = image
        record["material"] = material
    for slot in obj.material_slots:
        slot.link = 'OBJECT'
        slot.material = material
    if old_material is not None and old_material != material:
        drop_if_unused(old_material)
    return material


def restore(obj):
    """Back to live lighting: every slot exactly as before ``hook_up``. Returns True if done."""
    record = _record(obj)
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
    record["baked"] = 0
    record["links"] = []
    record["materials"] = {}
    record["added_slots"] = 0
    return True


def reapply(obj):
    """Show the bake again after ``restore``. Returns True when the image still exists."""
    record = _record(obj)
    if record is None or record.get("image") is None:
        return False
    if is_baked(obj):
        return True
    hook_up(obj, record["image"])
    return True


def user_slot_materials(obj):
    """The user's material per slot (what the slots hold without the hook)."""
    record = _record(obj)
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


def drop_if_unused(material):
    """Remove a hook material and then its image when nothing else uses them."""
    if material is None or not is_hook_material(material):
        return
    image = material.get(HOOK_IMAGE_KEY)
    if material.users == 0:
        bpy.data.materials.remove(material)
    if image is not None and image.users == 0:
        bpy.data.images.remove(image)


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
    """Remove everything Shadow Maps added to ``obj`` (see module doc). Returns True if
    anything was removed."""
    changed = restore(obj)
    record = _record(obj)
    material = image = None
    if record is not None:
        material, image = record.get("material"), record.get("image")
        del obj[HOOK_KEY]
        changed = True
    if material is not None:
        drop_if_unused(material)
    elif image is not None and image.users == 0:
        bpy.data.images.remove(image)
    if _drop_default_settings(obj):
        changed = True
    if obj.type == 'MESH':
        mesh = obj.data
        layer = mesh.uv_layers.get(scene_io.UV_MAP)
        if layer is not None:
            mesh.uv_layers.remove(layer)
            changed = True
        for name in (scene_io.FACE_ATTRIBUTE,):
            attribute = mesh.attributes.get(name)
            if attribute is not None:
                mesh.attributes.remove(attribute)
                changed = True
        colors = mesh.color_attributes.get(scene_io.CLUSTER_COLOR_ATTRIBUTE)
        if colors is not None:
            mesh.color_attributes.remove(colors)
            changed = True
        if scene_io.LAYOUT_KEY in mesh.keys():
            del mesh[scene_io.LAYOUT_KEY]
            changed = True
        mesh.update()
    return changed


def baked_objects(objects):
    """The objects that carry a bake record (shown or not)."""
    return [o for o in objects if _record(o) is not None]


def has_shadow_maps_data(obj):
    """True when ``clear`` would remove something from ``obj``."""
    if _record(obj) is not None:
        return True
    if obj.type != 'MESH':
        return False
    mesh = obj.data
    return (mesh.uv_layers.get(scene_io.UV_MAP) is not None
            or mesh.attributes.get(scene_io.FACE_ATTRIBUTE) is not None
            or mesh.color_attributes.get(scene_io.CLUSTER_COLOR_ATTRIBUTE) is not None
            or scene_io.LAYOUT_KEY in mesh.keys())


def baked_image(obj):
    """The image ``obj`` shows (or last showed) as its bake, or None."""
    record = _record(obj)
    return record.get("image") if record is not None else None


def export_image_files(image, folder, blend=""):
    """Copy a baked image's EXR file(s) into ``folder``; returns the paths written.

    Packed images are written from their packed data, saved ones copied from disk,
    byte for byte in both cases (UDIM tiles as ``<name>.<tile>.exr``); the folder's
    rules are :class:`MapFolder`'s (no links, no file Shadow Maps did not write).
    """
    return MapFolder(folder, blend=blend).write_images({image.name: image})[image.name][1]
