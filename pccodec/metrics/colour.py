"""RGB to YCbCr with the BT.709 matrix: pc_error's float form (`--mseSpace=1`) and an 8-bit form.

pc_error's colour PSNR converts each 8-bit RGB triple to Y, Cb, Cr in 0..1 (chroma offset by 0.5),
computed in double and stored as float32, with no rounding to 8 bits; the squared differences are
formed in float32 and the PSNR uses a peak of 1. `rgb_to_yuv_pc_error` is that conversion.
`rgb_to_ycbcr_bt709` is the 8-bit full-range version the colour coder's own benchmarks use.
"""
from __future__ import annotations

import numpy as np

# Rows give Y, Cb, Cr from R, G, B (0..255, full range); chroma is offset by 128.
BT709 = np.array([[0.2126, 0.7152, 0.0722],
                  [-0.1146, -0.3854, 0.5000],
                  [0.5000, -0.4542, -0.0458]])
_OFFSET = np.array([0.0, 128.0, 128.0])


def rgb_to_yuv_pc_error(rgb: np.ndarray) -> np.ndarray:
    """N×3 8-bit RGB → N×3 float32 Y, Cb, Cr in 0..1, bit for bit as pc_error's convertRGBtoYUV."""
    c = np.asarray(rgb, dtype=np.float64)
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    out = np.empty(c.shape, dtype=np.float32)
    # Same operation order as the C++ expressions, so the float64 values and their rounding agree.
    out[:, 0] = (0.2126 * r + 0.7152 * g + 0.0722 * b) / 255.0
    out[:, 1] = (-0.1146 * r - 0.3854 * g + 0.5000 * b) / 255.0 + 0.5000
    out[:, 2] = (0.5000 * r - 0.4542 * g - 0.0458 * b) / 255.0 + 0.5000
    return out


def rgb_to_ycbcr_bt709(rgb: np.ndarray) -> np.ndarray:
    """N×3 RGB (0..255, any numeric type) → N×3 8-bit Y, Cb, Cr (float64 holding integers).

    Values are rounded half up and clipped to 0..255. This is the colour coder's working space,
    not pc_error's metric (which does not round; see `rgb_to_yuv_pc_error`).
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    out = np.empty_like(rgb)
    for i in range(3):      # column by column: much faster than a matmul with a 3-wide inner axis
        row = BT709[i]
        out[:, i] = (rgb[:, 0] * row[0] + rgb[:, 1] * row[1] + rgb[:, 2] * row[2]
                     + (_OFFSET[i] + 0.5))
    np.floor(out, out=out)
    return np.clip(out, 0.0, 255.0, out=out)
