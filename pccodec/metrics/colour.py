"""RGB to YCbCr with the BT.709 matrix, full range, as pc_error's `--mseSpace=1` does."""
from __future__ import annotations

import numpy as np

# Rows give Y, Cb, Cr from R, G, B (values 0..255, full range). The +128 chroma offset of the
# 8-bit form is left out: it cancels in every difference the metrics take.
BT709 = np.array([[0.2126, 0.7152, 0.0722],
                  [-0.1146, -0.3854, 0.5000],
                  [0.5000, -0.4542, -0.0458]])


def rgb_to_yuv_bt709(rgb: np.ndarray) -> np.ndarray:
    """N×3 RGB (0..255, any numeric type) → N×3 float64 Y, Cb, Cr on the same 0..255 scale."""
    return np.asarray(rgb, dtype=np.float64) @ BT709.T
