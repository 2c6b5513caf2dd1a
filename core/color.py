"""Rec. 709 luminance of linear RGB: the weights the bake ranks light by.

Nothing here imports Blender.
"""
import numpy as np

__all__ = ["LUMA", "luminance"]

#: Rec. 709 luminance weights of linear R, G, B.
LUMA = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb):
    """Rec.709 luminance of (..., 3) linear RGB."""
    return np.asarray(rgb, np.float64) @ LUMA
