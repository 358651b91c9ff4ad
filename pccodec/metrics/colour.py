"""RGB to 8-bit YCbCr with the BT.709 matrix, full range, as pc_error's `--mseSpace=1` does."""
from __future__ import annotations

import numpy as np

# Rows give Y, Cb, Cr from R, G, B (0..255, full range); chroma is offset by 128.
BT709 = np.array([[0.2126, 0.7152, 0.0722],
                  [-0.1146, -0.3854, 0.5000],
                  [0.5000, -0.4542, -0.0458]])
_OFFSET = np.array([0.0, 128.0, 128.0])


def rgb_to_ycbcr_bt709(rgb: np.ndarray) -> np.ndarray:
    """N×3 RGB (0..255, any numeric type) → N×3 8-bit Y, Cb, Cr (float64 holding integers).

    Values are rounded half up and clipped to 0..255: the colour errors of the anchors are only
    reproduced with the 8-bit rounding (see docs/metrics.md).
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    out = np.empty_like(rgb)
    for i in range(3):      # column by column: much faster than a matmul with a 3-wide inner axis
        row = BT709[i]
        out[:, i] = (rgb[:, 0] * row[0] + rgb[:, 1] * row[1] + rgb[:, 2] * row[2]
                     + (_OFFSET[i] + 0.5))
    np.floor(out, out=out)
    return np.clip(out, 0.0, 255.0, out=out)
