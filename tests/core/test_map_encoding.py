"""8-bit sRGB encoding of float maps with an exposure (core/map_encoding.py)."""
import numpy as np

from shadow_maps.core import map_encoding


def test_encode_then_quantize_then_decode_is_within_half_a_code_value():
    values = np.linspace(0.0, 1.0, 10001)[:, None].repeat(3, axis=1)
    for exposure in (0.0, -2.0, 1.5):
        scaled = values * 2.0 ** -exposure          # values in range after the exposure
        codes = np.round(map_encoding.encode(scaled, exposure) * 255) / 255
        back = map_encoding.decode(codes, exposure)
        # the sRGB curve's step at code c is at most its slope × 0.5 / 255
        s = map_encoding.srgb_from_linear(values)
        slope = np.gradient(map_encoding.linear_from_srgb(s[:, 0]), s[:, 0])
        bound = (slope * 0.5 / 255 + 1e-7) * 2.0 ** -exposure
        assert np.all(np.abs(back[:, 0] - scaled[:, 0]) <= bound * 1.01)
        mid = (values[:, 0] > 0.18) & (values[:, 0] < 1.0)
        relative = np.abs(back[mid, 0] - scaled[mid, 0]) / scaled[mid, 0]
        assert relative.max() < 0.0092         # 0.9 % at 18 % grey, less above


def test_clipped_fraction_counts_texels_over_one_after_the_exposure():
    rgb = np.array([[0.5, 0.5, 0.5], [1.5, 0.2, 0.2], [3.0, 3.0, 3.0], [0.9, 0.9, 0.9]])
    assert map_encoding.clipped_fraction(rgb) == 0.5
    assert map_encoding.clipped_fraction(rgb, exposure=-1.0) == 0.25
    assert map_encoding.clipped_fraction(rgb, mask=[True, False, False, True]) == 0.0
    assert np.all(map_encoding.encode(rgb)[2] == 1.0)
