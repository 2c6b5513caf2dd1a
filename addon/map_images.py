"""Baked maps as Blender images and files: packed float atlas images of the pages,
and where they are stored.

:func:`new_atlas_image` makes a packed float32 RGBA image of the OpenEXR pages
(several pages: UDIM tiles 1001 + k); :func:`store_images` writes them beside a
saved .blend (``//shadow_maps/<scene>/``, through :class:`core.map_files.MapFolder`)
or leaves them packed; :func:`write_images` writes them into a folder (the CLI's
``--out``).
"""

import contextlib
import os
import shutil
import tempfile

import bpy
import numpy as np

from ..core import map_files
from .baked_state import baked_image

FIRST_TILE = 1001


def image_name(settings, obj, scene):
    """The map image of ``obj``: the scene's (*Whole Scene* atlas) or its own."""
    return f"ShadowMap {scene.name}" if settings.atlas_scope == 'SCENE' else f"ShadowMap {obj.name}"


def block_image_name(settings, collection, scene):
    """The image of a collection's instances (its blocks): the scene's, or with
    *Per Object* one per instanced collection."""
    return (f"ShadowMap {scene.name}" if settings.atlas_scope == 'SCENE'
            else f"ShadowMap {collection.name} (instances)")


def _check_page(k, size, pixels):
    width, height = (int(v) for v in size)
    array = np.asarray(pixels, np.float32)
    if array.shape != (height, width, 4):
        raise ValueError(f"page {k}: pixels of shape {array.shape}, expected "
                         f"({height}, {width}, 4) for a {width}×{height} page")
    return width, height, array


#: scratch scenes made in this process (one per write of many pages, not one per page)
scratch_scenes = 0


class _Scratch:
    """A scratch scene (its image settings write the EXRs), page images by size and a
    temporary folder, shared by the pages written inside :func:`scratch`."""

    def __init__(self):
        global scratch_scenes
        scratch_scenes += 1
        self.scene = bpy.data.scenes.new("shadow_maps scratch scene")
        settings = self.scene.render.image_settings
        settings.file_format = 'OPEN_EXR'
        settings.color_mode = 'RGBA'
        settings.color_depth = '32'
        settings.exr_codec = 'ZIP'
        self.pages = {}
        self.folder = tempfile.mkdtemp(prefix="shadow_maps_")

    def page(self, width, height):
        page = self.pages.get((width, height))
        if page is None:
            page = self.pages[width, height] = bpy.data.images.new(
                "shadow_maps scratch page", width, height, alpha=True, float_buffer=True)
        return page

    def close(self):
        for page in self.pages.values():
            bpy.data.images.remove(page)
        bpy.data.scenes.remove(self.scene)
        shutil.rmtree(self.folder, ignore_errors=True)


_scratch = None


class _Handle:
    def __init__(self, own):
        self._own = own

    def close(self):
        global _scratch
        if self._own and _scratch is not None:
            made, _scratch = _scratch, None
            made.close()
        self._own = False


def open_scratch():
    """Start :func:`scratch` until the handle's ``close()`` (inside another: a handle
    that closes nothing)."""
    global _scratch
    if _scratch is not None:
        return _Handle(False)
    _scratch = _Scratch()
    return _Handle(True)


@contextlib.contextmanager
def scratch():
    """The pages written inside (:func:`new_atlas_image`, :func:`write_exr`) share one
    scratch scene, one page image per size and one temporary folder. Blender's removal
    of a data-block walks the whole file for its users: a scene and an image made and
    removed per page made writing the maps of N objects quadratic (issue 32, finding 12)."""
    handle = open_scratch()
    try:
        yield _scratch
    finally:
        handle.close()


def _write_exr(width, height, array, path):
    """Write one page as a linear float32 RGBA OpenEXR (ZIP) file.

    ``Image.save()`` of a generated float image writes sRGB-encoded values into the
    EXR (and flips the image to 'sRGB'), so ``save_render`` with a scratch scene's
    image settings is used instead: it writes scene-linear float32.
    """
    with scratch() as work:
        page = work.page(width, height)
        page.pixels.foreach_set(array.ravel())
        page.save_render(path, scene=work.scene)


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
    with scratch() as work:
        return _load_pages(name, checked, tiled, work.folder)


def _load_pages(name, checked, tiled, folder):
    stem = map_files.safe_filename(name)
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
        for k in range(len(checked)):
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(folder, f"{stem}.{FIRST_TILE + k}.exr" if tiled
                                       else f"{stem}.exr"))


def _is_packed(image):
    return image.packed_file is not None or len(image.packed_files) > 0


# ---------------------------------------------------------------- files on disk

def _tile_filename(stem, tile):
    """``<stem>.exr``, or ``<stem>.<tile>.exr`` for a UDIM tile number."""
    return f"{stem}.exr" if tile is None else f"{stem}.{tile}.exr"


def _loaded_files(image):
    """[(tile number or None, absolute path)] of the files an unpacked image loads."""
    source = bpy.path.abspath(image.filepath_raw)
    if image.source != 'TILED':
        return [(None, source)]
    return [(t.number, source.replace("<UDIM>", str(t.number))) for t in image.tiles]


def image_files(image, stem):
    """[(file name, EXR bytes)] of a baked image (packed data, or its files)."""
    if _is_packed(image):
        tiled = image.source == 'TILED'
        return [(_tile_filename(stem, packed.tile_number if tiled else None),
                 bytes(packed.packed_file.data)) for packed in image.packed_files]
    out = []
    for tile, path in _loaded_files(image):
        with open(path, "rb") as handle:
            out.append((_tile_filename(stem, tile), handle.read()))
    return out


def _file_pattern(image, stem):
    """An image's file path pattern: ``<stem>.<UDIM>.exr`` (tiles) or ``<stem>.exr``."""
    return f"{stem}.<UDIM>.exr" if image.source == 'TILED' else f"{stem}.exr"


def write_images(folder, images, progress=None):
    """Write {name: image} into a :class:`~..core.map_files.MapFolder` (names as
    planned; ``progress(done, total)`` after each file); returns {name: (stem, paths)}."""
    return folder.write_maps(images, lambda name, stem: image_files(images[name], stem),
                             progress)


def own_map_files():
    """Absolute paths of the files the open .blend's baked images are loaded from
    (UDIM tiles each): maps this .blend's earlier bakes wrote."""
    paths = set()
    for obj in bpy.data.objects:
        image = baked_image(obj)
        if image is None or _is_packed(image) or not image.filepath_raw:
            continue
        paths.update(path for _, path in _loaded_files(image))
    return paths


#: Scene property: the generation of the maps beside the .blend that it was saved
#: with (core/map_files.py, transactions).
GENERATION_KEY = "shadow_maps_generation"


def maps_folder(blend_filepath, scene_name):
    """The :class:`~..core.map_files.MapFolder` of a saved .blend's scene
    (``//shadow_maps/<scene>``), adopting the files this .blend's bakes load, with
    the generation the scene holds."""
    scene = bpy.data.scenes.get(scene_name)
    generation = scene.get(GENERATION_KEY) if scene is not None else None
    return map_files.MapFolder(map_files.scene_folder(blend_filepath, scene_name),
                               blend=os.path.basename(blend_filepath),
                               root=os.path.dirname(os.path.abspath(blend_filepath)),
                               adopt=own_map_files(),
                               generation=str(generation) if generation else None)


def check_store(blend_filepath, scene_name, names):
    """Refuse (MapFileError) before a bake when its maps could not be stored."""
    if not blend_filepath:
        return
    maps_folder(blend_filepath, scene_name).check_names(names)


def store_images(images, blend_filepath, scene_name, progress=None):
    """Keep {name: image} with the .blend: EXR files next to a saved one, else packed.

    The packed EXR data (from ``new_atlas_image``) is written out byte for byte, so
    the files are exactly the float32 linear pages; all files are written (or none,
    MapFileError / OSError) before any image changes.

    ``progress(done, total)``: called after each file is written.

    Returns {name: the image's (relative) file path, or '' when packed}.
    """
    for image in images.values():
        if not _is_packed(image):
            image.pack()
    if not blend_filepath:
        out = {}
        for name, image in images.items():
            # stays packed; the path is where "Unpack > Use Original" will write it
            filename = _file_pattern(image, map_files.map_stem(name))
            image.filepath_raw = (f"//shadow_maps/{map_files.safe_filename(scene_name)}/"
                                  f"{filename}")
            out[name] = ''
        return out
    folder = maps_folder(blend_filepath, scene_name)
    written = write_images(folder, images, progress)
    out = {}
    for name, image in images.items():
        path = os.path.join(folder.folder, _file_pattern(image, written[name][0]))
        relative = bpy.path.relpath(path) if bpy.data.filepath else path
        image.filepath_raw = relative
        image.unpack(method='REMOVE')
        image.reload()
        out[name] = relative
    return out


def store_image(image, blend_filepath, scene_name, name):
    """:func:`store_images` of one image. Returns its (relative) path, or '' when packed."""
    return store_images({name: image}, blend_filepath, scene_name)[name]
