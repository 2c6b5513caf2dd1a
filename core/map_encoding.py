"""Float maps as 8-bit colour images: an exposure, then the sRGB transfer curve.

A map value ``v`` (linear, any range) is stored as ``srgb(clip(v * 2**exposure, 0, 1))``
in an 8-bit image; a reader that decodes sRGB textures (glTF colour textures, three.js
``SRGBColorSpace``) gets ``v * 2**exposure`` back, within half a code value of the curve
(at most 0.9 % relative above 18 % grey, 0.45 % at 1).  Why this encoding: ``docs/gltf.md``.
"""

import numpy as np


def srgb_from_linear(x):
    """The sRGB transfer function (IEC 61966-2-1) of linear values in [0, 1]."""
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def linear_from_srgb(s):
    """The inverse of :func:`srgb_from_linear`."""
    s = np.clip(np.asarray(s, np.float64), 0.0, 1.0)
    return np.where(s <= 0.04045, s / 12.92, np.power((s + 0.055) / 1.055, 2.4))


def encode(rgb, exposure=0.0):
    """(..., 3) linear map values -> (..., 3) float32 sRGB code values in [0, 1]
    (quantize with ``round(255 * c)``); ``exposure`` in stops."""
    scaled = np.asarray(rgb, np.float64) * (2.0 ** float(exposure))
    return srgb_from_linear(scaled).astype(np.float32)


def decode(codes, exposure=0.0):
    """(..., 3) sRGB code values in [0, 1] -> the linear map values they stand for."""
    return linear_from_srgb(codes) * (2.0 ** -float(exposure))


def clipped_fraction(rgb, exposure=0.0, mask=None):
    """The fraction of (masked) texels with a channel above 1 after the exposure: what
    an 8-bit image cannot hold."""
    scaled = np.asarray(rgb, np.float64) * (2.0 ** float(exposure))
    over = (scaled > 1.0).any(axis=-1)
    if mask is not None:
        over = over[np.asarray(mask, bool)]
    return float(over.mean()) if over.size else 0.0
