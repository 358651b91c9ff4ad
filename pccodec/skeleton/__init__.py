"""Skeleton extraction from consecutive point clouds (the STC model). Encoder side only.

`extract_skeletons(frames)` runs the whole pipeline; `FrameExtractor` is the per-frame path.
See docs/skeleton-extraction.md.
"""
from .extract import FrameExtractor, Stages, extract_skeletons, extract_stages

__all__ = ["FrameExtractor", "Stages", "extract_skeletons", "extract_stages"]
