"""Every on-wire identifier of the .spc format, in one place.

WARNING: these values are frozen once a stream has been written with them. Never change or
reuse one; add new identifiers instead and bump the minor (compatible) or major version.
"""
MAGIC = b"\x89SPC\r\n\x1a\n"      # PNG-style: catches text-mode and 7-bit transfer damage
VERSION_MAJOR = 1
VERSION_MINOR = 8                  # the newest minor this code writes
MINOR_BASE = 0                     # streams that use none of the later additions stay 1.0
MINOR_COLOUR_RAHT_LOD = 1          # first minor with colour method 2 (lossy RAHT, skipped levels)
MINOR_COLOUR_RAHT_MIX = 2          # first minor with colour method 3 (method 2, mixed zero flags)
MINOR_BLOCK_MOTION = 3             # first minor with TOOL_BLOCK_MOTION (chunk BLKM)
MINOR_PREVIOUS_REFERENCE = 4       # first minor with TOOL_PREVIOUS_REFERENCE
MINOR_CONTEXT_CARRY = 5            # first minor with TOOL_CONTEXT_CARRY
MINOR_MOTION_STEPS = 6             # first minor with TOOL_MOTION_STEPS, TOOL_INTERLEAVED_REFERENCE
MINOR_COLOUR_INTER = 7             # first minor with colour ref_mode 3 (inter RAHT)
MINOR_FAST_CODING = 8              # first minor with TOOL_FAST_CODING (docs/fast-profile.md)
FILE_HEADER_SIZE = 12              # magic(8) major(1) minor(1) reserved(2)

# Chunk types: four ASCII letters. As in PNG, an upper-case first letter marks a *critical*
# chunk (a decoder that does not know it must stop); lower-case marks an *ancillary* chunk that
# a decoder skips when it does not know it.
CHUNK_SEQUENCE_HEADER = b"SHDR"
CHUNK_FRAME_HEADER = b"FHDR"
CHUNK_GEOMETRY = b"GEOM"
CHUNK_COLOUR = b"COLR"
CHUNK_SKELETON = b"SKEL"           # a frame's own skeleton: key frames, chained predicted frames
CHUNK_BONE_MOTION = b"MOTN"
CHUNK_BLOCK_MOTION = b"BLKM"         # predicted frames of TOOL_BLOCK_MOTION streams
CHUNK_FRAME_INDEX = b"FIDX"
CHUNK_END = b"SEND"
CHUNK_METADATA = b"meta"           # ancillary: UTF-8 JSON, informative only

KNOWN_CHUNKS = frozenset({CHUNK_SEQUENCE_HEADER, CHUNK_FRAME_HEADER, CHUNK_GEOMETRY,
                          CHUNK_COLOUR, CHUNK_SKELETON, CHUNK_BONE_MOTION, CHUNK_BLOCK_MOTION,
                          CHUNK_FRAME_INDEX, CHUNK_END, CHUNK_METADATA})
CHUNK_OVERHEAD = 12                # type(4) length(4) crc(4)
END_CHUNK_SIZE = CHUNK_OVERHEAD + 8


def is_critical(chunk_type: bytes) -> bool:
    return 65 <= chunk_type[0] <= 90


# Frame types (frame_header.frame_type).
FRAME_KEY = 0
FRAME_PREDICTED = 1
FRAME_TYPE_NAMES = {FRAME_KEY: "key", FRAME_PREDICTED: "predicted"}

# Attribute schema (sequence_header.colour_format).
COLOUR_NONE = 0
COLOUR_RGB8 = 1

# sequence_header.tools bit flags: coding tools in use in this stream.
TOOL_COLOUR = 1 << 0
TOOL_PREDICTED_FRAMES = 1 << 1
TOOL_SKELETON_MOTION = 1 << 2
TOOL_GEOMETRY_TOLERANCE = 1 << 3
TOOL_BLOCK_MOTION = 1 << 4        # predicted frames carry block offsets (from minor 3)
TOOL_PREVIOUS_REFERENCE = 1 << 5  # a predicted frame may be predicted from the frame before it
TOOL_CONTEXT_CARRY = 1 << 6       # a predicted frame's geometry coder starts from the state its
                                  # reference frame's geometry payload ended with (from minor 5)
TOOL_MOTION_STEPS = 1 << 7        # bone motion on encoder-chosen steps, w derived (from minor 6)
TOOL_INTERLEAVED_REFERENCE = 1 << 8   # with bit 5: also the frame two before (from minor 6)
TOOL_FAST_CODING = 1 << 9         # the fast profile's GEOM and COLR coding (from minor 8)
TOOLS_KNOWN = (TOOL_COLOUR | TOOL_PREDICTED_FRAMES | TOOL_SKELETON_MOTION | TOOL_GEOMETRY_TOLERANCE
               | TOOL_BLOCK_MOTION | TOOL_PREVIOUS_REFERENCE | TOOL_CONTEXT_CARRY
               | TOOL_MOTION_STEPS | TOOL_INTERLEAVED_REFERENCE | TOOL_FAST_CODING)
TOOL_MIN_MINOR = {TOOL_BLOCK_MOTION: MINOR_BLOCK_MOTION,      # tools legal only from a minor
                  TOOL_PREVIOUS_REFERENCE: MINOR_PREVIOUS_REFERENCE,
                  TOOL_CONTEXT_CARRY: MINOR_CONTEXT_CARRY,
                  TOOL_MOTION_STEPS: MINOR_MOTION_STEPS,
                  TOOL_INTERLEAVED_REFERENCE: MINOR_MOTION_STEPS,
                  TOOL_FAST_CODING: MINOR_FAST_CODING}

# sequence_header.skeleton_model.
SKELETON_NONE = 0
SKELETON_STC20 = 1

# Format limits every decoder enforces (docs/bitstream.md, "Limits").
MAX_GRID_BITS = 21                 # Morton codes of a 2^21 grid fit in 63 bits
MAX_POINTS_PER_FRAME = 1 << 24     # the geometry decoder needs ~140 bytes per node of a level
MAX_FRAMES = 1 << 24
MAX_CHUNK_SIZE = 1 << 30
# Point budget of a frame, from what the decoder has actually received: num_points may not
# exceed POINT_BUDGET_BASE + POINTS_PER_GEOMETRY_BYTE × (GEOM payload bytes) (+ the prediction's
# voxel count for a predicted frame). Bounds the octree decoder's memory by the input's size.
POINT_BUDGET_BASE = 1 << 16
POINTS_PER_GEOMETRY_BYTE = 1024
