"""Pixels of Blender images as linear RGB arrays, in bulk (``foreach_get``).

Read by the material reader (:mod:`.materials`: mean colours) and the scene
collection (:mod:`.scene_io`: albedo textures); never modifies an image.
"""

import numpy as np


def srgb_to_linear(values):
    """The sRGB transfer function inverted (IEC 61966-2-1). Array in, float32 out."""
    v = np.asarray(values, np.float32)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4).astype(np.float32)


def image_pixels(image):
    """Pixels of an image as linear RGB, in bulk.

    Blender keeps float images (EXR, HDR, float generated) in scene linear already,
    whatever their colour-space setting says about the file. Byte images (8-bit
    PNG, JPEG, ...) come out of ``image.pixels`` as byte/255 in the image's colour
    space: 'sRGB' is converted to linear here; 'Non-Color', 'Linear Rec.709' and
    every other space are returned as stored.

    Returns
    -------
    (H, W, 3) float32, row 0 at the bottom (Blender's order).
    """
    width, height = image.size[:]
    channels = image.channels
    if width * height == 0:
        raise ValueError(f"image '{image.name}' has no pixels (missing file?)")
    flat = np.empty(width * height * channels, np.float32)
    image.pixels.foreach_get(flat)
    flat = flat.reshape(height, width, channels)
    if channels >= 3:
        rgb = flat[..., :3]
    else:                               # grey (+ alpha)
        rgb = np.repeat(flat[..., :1], 3, axis=2)
    if not image.is_float and image.colorspace_settings.name == 'sRGB':
        rgb = srgb_to_linear(rgb)
    return np.ascontiguousarray(rgb, dtype=np.float32)


def image_mean(image):
    """Mean linear RGB of an image. (3,) float64."""
    return image_pixels(image).reshape(-1, 3).mean(axis=0).astype(np.float64)
