"""Container and header syntax: round trips and every kind of malformed structure."""
import io
import struct

import pytest

from pccodec.bitstream import ids
from pccodec.bitstream.container import ChunkReader, ChunkWriter
from pccodec.bitstream.syntax import (FrameHeader, FrameIndex, IndexEntry, SequenceHeader,
                                      read_frame_header, read_frame_index,
                                      read_sequence_header, write_file_header,
                                      write_frame_header, write_frame_index,
                                      write_sequence_header)
from pccodec.errors import (BitstreamError, CorruptStreamError, LimitExceededError, NotSpcError,
                            TruncatedStreamError, UnsupportedVersionError)

SEQ = SequenceHeader(3, 30000, 1001, 10, (1.5, -2.0, 0.0), 0.25, ids.COLOUR_RGB8,
                     ids.TOOL_COLOUR | ids.TOOL_PREDICTED_FRAMES, ids.SKELETON_NONE)


def _stream(chunks):
    f = io.BytesIO()
    w = ChunkWriter(f)
    for t, p in chunks:
        w.chunk(t, p)
    return f.getvalue()


def _chunks(data):
    return list(ChunkReader(io.BytesIO(data)))


def test_sequence_header_roundtrip():
    assert read_sequence_header(write_sequence_header(SEQ)) == SEQ
    assert SEQ.fps == pytest.approx(29.97, abs=1e-3)


@pytest.mark.parametrize("mutate, err", [
    (lambda b: b[:-1], TruncatedStreamError),
    (lambda b: b + b"\0", CorruptStreamError),
    (lambda b: b[:12] + bytes([22]) + b[13:], LimitExceededError),          # grid_bits 22
    (lambda b: b[:15] + b"\x01" + b[16:], CorruptStreamError),              # reserved byte
    (lambda b: b[:4] + struct.pack("<I", 0) + b[8:], CorruptStreamError),   # fps 0/1001
    (lambda b: struct.pack("<I", 1 << 30) + b[4:], LimitExceededError),     # 2^30 frames
    (lambda b: b[:16] + struct.pack("<I", 1 << 31) + b[20:], CorruptStreamError),  # unknown tool
    (lambda b: b[:44] + struct.pack("<d", float("nan")), CorruptStreamError),
])
def test_sequence_header_rejects(mutate, err):
    with pytest.raises(err):
        read_sequence_header(mutate(write_sequence_header(SEQ)))


def test_frame_header_roundtrip_and_checks():
    fh = FrameHeader(2, ids.FRAME_PREDICTED, 2, 12345, 0)
    assert read_frame_header(write_frame_header(fh), 0, SEQ) == fh
    bad = [FrameHeader(2, 7, 2, 1, 2), FrameHeader(2, ids.FRAME_KEY, 2, 1, 1),
           FrameHeader(2, ids.FRAME_PREDICTED, 2, 1, 2)]
    for b in bad:
        with pytest.raises(CorruptStreamError):
            read_frame_header(write_frame_header(b), 0, SEQ)
    with pytest.raises(LimitExceededError):
        read_frame_header(write_frame_header(FrameHeader(0, 0, 0, 4_000_000_000, 0)), 0, SEQ)
    tiny = SequenceHeader(1, 30, 1, 1, (0, 0, 0), 1.0)
    with pytest.raises(CorruptStreamError):        # 9 points cannot fit a 2×2×2 grid
        read_frame_header(write_frame_header(FrameHeader(0, 0, 0, 9, 0)), 0, tiny)


def test_frame_index_roundtrip_and_range():
    idx = FrameIndex([IndexEntry(12, 100, 0, 0), IndexEntry(112, 50, 1, 1)])
    assert read_frame_index(write_frame_index(idx), 0, 1000) == idx
    with pytest.raises(CorruptStreamError):
        read_frame_index(write_frame_index(idx), 0, 150)       # entry past end of file
    with pytest.raises(CorruptStreamError):
        read_frame_index(write_frame_index(idx)[:-3], 0, 1000)


def test_chunks_roundtrip_and_skip_unknown_ancillary():
    data = _stream([(b"SHDR", b"abc"), (b"zzzz", b"skip me"), (b"GEOM", b"")])
    got = _chunks(data)
    assert [(c.type, c.payload) for c in got] == [(b"SHDR", b"abc"), (b"GEOM", b"")]
    assert got[0].offset == ids.FILE_HEADER_SIZE


def test_unknown_critical_chunk_rejected():
    with pytest.raises(CorruptStreamError, match="unknown critical"):
        _chunks(_stream([(b"ZZZZ", b"x")]))


def test_crc_mismatch():
    data = bytearray(_stream([(b"GEOM", b"payload")]))
    data[ids.FILE_HEADER_SIZE + 9] ^= 1
    with pytest.raises(CorruptStreamError, match="CRC"):
        _chunks(bytes(data))


def test_length_past_end_and_truncation():
    data = _stream([(b"GEOM", b"payload")])
    for cut in range(ids.FILE_HEADER_SIZE + 1, len(data)):
        with pytest.raises(TruncatedStreamError):
            _chunks(data[:cut])
    liar = bytearray(data)
    liar[ids.FILE_HEADER_SIZE + 4:ids.FILE_HEADER_SIZE + 8] = struct.pack("<I", 1 << 29)
    with pytest.raises(TruncatedStreamError):
        _chunks(bytes(liar))
    liar[ids.FILE_HEADER_SIZE + 4:ids.FILE_HEADER_SIZE + 8] = struct.pack("<I", 0xFFFFFFFF)
    with pytest.raises(LimitExceededError):
        _chunks(bytes(liar))


def test_lying_length_on_unsized_stream_does_not_allocate():
    """A pipe (no file size): a 2^29-byte length with 10 bytes behind it is truncation."""
    data = bytearray(_stream([(b"GEOM", b"payload")]))
    data[ids.FILE_HEADER_SIZE + 4:ids.FILE_HEADER_SIZE + 8] = struct.pack("<I", 1 << 29)

    class Pipe(io.RawIOBase):
        def __init__(self, b):
            self._b = io.BytesIO(b)

        def readable(self):
            return True

        def readinto(self, buf):
            n = self._b.readinto(buf)
            return n

        def fileno(self):
            raise OSError("no fd")

    with pytest.raises(TruncatedStreamError):
        list(ChunkReader(io.BufferedReader(Pipe(bytes(data)))))


def test_file_header_errors():
    with pytest.raises(NotSpcError):
        _chunks(b"PK\x03\x04 not an spc file")
    with pytest.raises(NotSpcError):
        _chunks(b"")
    with pytest.raises(TruncatedStreamError):
        _chunks(ids.MAGIC[:8] + b"\x01")
    with pytest.raises(UnsupportedVersionError):
        _chunks(write_file_header(major=ids.VERSION_MAJOR + 1))
    with pytest.raises(CorruptStreamError):
        _chunks(ids.MAGIC + bytes([ids.VERSION_MAJOR, 0, 1, 0]))
    # a newer *minor* version is readable
    assert _chunks(write_file_header(minor=ids.VERSION_MINOR + 1)) == []


def test_bad_chunk_type_bytes():
    data = bytearray(_stream([(b"GEOM", b"x")]))
    data[ids.FILE_HEADER_SIZE] = 0x00
    with pytest.raises(CorruptStreamError):
        _chunks(bytes(data))


def test_all_errors_are_bitstream_errors():
    for cls in (NotSpcError, UnsupportedVersionError, TruncatedStreamError, CorruptStreamError,
                LimitExceededError):
        assert issubclass(cls, BitstreamError)
    e = CorruptStreamError("CRC mismatch", offset=10, chunk="GEOM", frame=3)
    assert "frame 3" in str(e) and "chunk GEOM" in str(e) and "byte 10" in str(e)
