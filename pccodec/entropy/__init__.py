"""Entropy coding: the binary range coder and its adaptive context models (docs/bitstream.md §7).

`rangecoder.py` holds the numba kernels that every coding tool (octree geometry, colour, motion)
calls from its own kernels; `reference.py` is the plain-Python reference they are checked against.
"""
