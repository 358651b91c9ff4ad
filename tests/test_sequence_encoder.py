"""The sequence encoder's own rules: the stream's minor version, the chunks each frame writes."""
import pytest

from pccodec.attributes.colour_syntax import METHOD_PREDICTIVE, METHOD_RAHT_MIX
from pccodec.bitstream import ids
from pccodec.bitstream.syntax import SequenceHeader
from pccodec.sequence_encoder import _check_layout, stream_minor


def test_stream_minor_is_the_newest_addition_in_use():
    # the minors bitstream.md §2.1 gives each tool and colour method
    assert stream_minor(0, None) == 0
    assert stream_minor(ids.TOOL_COLOUR | ids.TOOL_PREDICTED_FRAMES, METHOD_PREDICTIVE) == 0
    assert stream_minor(ids.TOOL_COLOUR, METHOD_RAHT_MIX) == 2
    assert stream_minor(ids.TOOL_BLOCK_MOTION, METHOD_RAHT_MIX) == 3
    assert stream_minor(ids.TOOL_BLOCK_MOTION | ids.TOOL_PREVIOUS_REFERENCE, None) == 4
    assert stream_minor(ids.TOOL_CONTEXT_CARRY | ids.TOOL_BLOCK_MOTION, METHOD_PREDICTIVE) == 5
    assert stream_minor(ids.TOOL_INTERLEAVED_REFERENCE, None) == 6
    assert stream_minor(ids.TOOL_MOTION_STEPS | ids.TOOL_CONTEXT_CARRY, METHOD_RAHT_MIX) == 6
    predicted = ids.TOOL_COLOUR | ids.TOOL_PREDICTED_FRAMES
    assert stream_minor(predicted, METHOD_RAHT_MIX) == ids.MINOR_COLOUR_INTER
    assert stream_minor(predicted, METHOD_RAHT_MIX, colour_inter=False) == 2


def test_frame_chunks_are_checked_against_the_layout():
    tools = (ids.TOOL_COLOUR | ids.TOOL_PREDICTED_FRAMES | ids.TOOL_SKELETON_MOTION
             | ids.TOOL_BLOCK_MOTION)
    seq = SequenceHeader(2, 30, 1, 8, (0.0, 0.0, 0.0), 1.0, ids.COLOUR_RGB8, tools,
                         ids.SKELETON_STC20)
    c = {t: b"" for t in (ids.CHUNK_FRAME_HEADER, ids.CHUNK_BONE_MOTION, ids.CHUNK_BLOCK_MOTION,
                          ids.CHUNK_GEOMETRY, ids.CHUNK_COLOUR, ids.CHUNK_SKELETON)}
    key = [ids.CHUNK_FRAME_HEADER, ids.CHUNK_GEOMETRY, ids.CHUNK_COLOUR, ids.CHUNK_SKELETON]
    _check_layout(seq, ids.FRAME_KEY, [(t, c[t]) for t in key])
    predicted = [ids.CHUNK_FRAME_HEADER, ids.CHUNK_BONE_MOTION, ids.CHUNK_BLOCK_MOTION,
                 ids.CHUNK_GEOMETRY, ids.CHUNK_COLOUR]
    _check_layout(seq, ids.FRAME_PREDICTED, [(t, c[t]) for t in predicted])
    for bad in (predicted[:-1], predicted + [ids.CHUNK_SKELETON],
                [predicted[0], predicted[2], predicted[1]] + predicted[3:]):
        with pytest.raises(RuntimeError, match="layout"):
            _check_layout(seq, ids.FRAME_PREDICTED, [(t, c[t]) for t in bad])
