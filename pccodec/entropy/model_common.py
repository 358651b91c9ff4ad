"""Constants of the adaptive binary context model, shared by encoder, decoder and reference.

A context holds two probability estimates of "bit is 1" in 1/65536 units, a fast one and a slow
one, plus a use count that shortens the adaptation windows while the context is young. The coded
probability is their mean, clamped away from 0 and 1. Changing any value here changes the
bitstream: these are normative (docs/bitstream.md, "Context model").
"""
PROB_BITS = 16
PROB_ONE = 1 << PROB_BITS          # probability 1.0
PROB_HALF = PROB_ONE >> 1
PROB_MIN = 32                      # clamp: a wrong guess never costs more than ~11 bits
PROB_MAX = PROB_ONE - PROB_MIN
FAST_SHIFT = 4                     # window ~16 symbols
SLOW_SHIFT = 7                     # window ~128 symbols
COUNT_MAX = 255

# Fields of one context row in a model array (uint16, shape (n_contexts, 4), the fourth unused:
# 8-byte rows never straddle a cache line). Both estimates stay within 0..65535 (an update
# moves them toward 0 or 65536 without reaching 65536) and the count within 0..COUNT_MAX.
F_FAST, F_SLOW, F_COUNT = 0, 1, 2

# Range coder geometry.
RANGE_TOP = 1 << 24                # renormalise when range drops below this
RANGE_INIT = 0xFFFFFFFF
FLUSH_BYTES = 5
INIT_BYTES = 5                     # the decoder primes itself with this many bytes
OVERRUN_SLACK = 8                  # bytes a decoder may read past the end before it is corrupt
