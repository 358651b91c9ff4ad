"""Geometry coding: the lossless octree coder (docs/geometry-coding.md).

`octree_common` holds what both sides share (traversal, neighbour window, context formulas);
`octree_encoder` and `octree_decoder` are the two halves; `reference` is the plain-Python twin.
"""
