"""Colour (attribute) coding: `colour_encoder.encode_colours`, `colour_decoder.decode_colours`.

`colour_common` holds every rule both sides share; `reference` is the plain-Python twin of the
numba kernels, used by the tests.
"""
