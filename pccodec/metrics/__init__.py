"""Rate–distortion metrics computed as MPEG's pc_error does (encoder/tool side; uses scipy)."""
from .colour import rgb_to_ycbcr_bt709
from .distortion import (COLOUR_PEAK, DEFAULT_PEAK, Direction, Metrics, compute_metrics,
                         geometry_psnr, psnr)
from .duplicates import prepare_cloud
from .normals import estimate_normals, transfer_normals

__all__ = ["COLOUR_PEAK", "DEFAULT_PEAK", "Direction", "Metrics", "compute_metrics",
           "estimate_normals", "geometry_psnr", "prepare_cloud", "psnr", "rgb_to_ycbcr_bt709",
           "transfer_normals"]
