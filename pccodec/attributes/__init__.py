"""Colour (attribute) coding: `colour_encoder.encode_colours`, `colour_decoder.decode_colours`.

The rules both sides share: `colour_syntax` (the COLR header), `colour_common` (voxel order),
`predictive_common` and `neighbour_search` (lossless), `raht_common` and `raht_mixing` (lossy).
`reference` is the plain-Python twin of the numba kernels, used by the tests.
"""
