"""Context carry (bitstream 1.5, TOOL_CONTEXT_CARRY): a predicted frame's geometry coder starts
from the state its reference frame's payload ended with."""
import numpy as np
import pytest

import pccodec
from pccodec.bitstream import ids
from pccodec.ply import read_ply


def _geometry_bytes(path):
    with pccodec.open(path) as r:
        return [len(r.frame_chunks(i).chunks[ids.CHUNK_GEOMETRY].payload) for i in range(len(r))]


@pytest.mark.parametrize("reference", ["key", "previous"])
def test_carried_state_saves_bits_and_decodes_losslessly(small_walk, tmp_path, reference):
    kw = dict(skeleton=small_walk.skeleton_path, gop_threshold=1, geometry_only=True,
              reference=reference, motion_steps=False)     # the same motion in both streams
    pccodec.encode(small_walk.ply_paths, tmp_path / "on.spc", **kw)
    pccodec.encode(small_walk.ply_paths, tmp_path / "off.spc", context_carry=False, **kw)
    on, off = _geometry_bytes(tmp_path / "on.spc"), _geometry_bytes(tmp_path / "off.spc")
    assert on[0] == off[0]                                  # the key frame is coded as before
    # no predicted frame loses (a small one may start fresh instead), and together they gain
    assert all(a <= b for a, b in zip(on[1:], off[1:])) and sum(on[1:]) < sum(off[1:])
    with pccodec.open(tmp_path / "on.spc", threads=2) as r:
        assert r.version == (1, 5) and r.header.tools & ids.TOOL_CONTEXT_CARRY
        decoded = [f for f in r]
        frames = [f.voxels.copy() for f in decoded]
        for f, p in zip(decoded, small_walk.ply_paths):
            src = np.unique(read_ply(p).positions, axis=0)
            assert np.array_equal(np.unique(f.positions, axis=0), src)
        # any frame decoded alone (from its key frame) is the frame decoded in order
        for i in range(len(r) - 1, -1, -1):
            assert np.array_equal(r[i].voxels, frames[i])
    with pccodec.open(tmp_path / "off.spc") as r:
        assert not r.header.tools & ids.TOOL_CONTEXT_CARRY and r.version < (1, 5)
