"""A push decoder for players: bytes go in as they arrive, in any split; decoded frames come out.

    dec = pccodec.StreamDecoder()
    for chunk in network:
        dec.feed(chunk)
        for frame in dec.frames_ready():
            show(frame.positions, frame.colours, frame.joints, frame.time)
    dec.close()             # end of input: raises the typed error of a cut-off stream

It is the sequence decoder (SpcReader) reading a file object that holds only the bytes fed so
far: a read past them stops the attempt (`_NeedMore`), the reader goes back to the frame's start
and tries again once a further chunk is complete. No second decoder, so every check, error class
and decoded bit is the one `pccodec.open` gives (tests/test_stream_decoder.py feeds the whole
conformance suite through it in random splits). Memory: the unparsed tail (bytes of frames whose
chunks are not all in yet) and the references in flight; consumed bytes are dropped.

Decoder side: imports only numpy/numba code (no encoder module, scipy, open3d or trimesh).
"""
from __future__ import annotations

import bisect
import struct
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Iterator

from .bitstream import ids
from .bitstream.syntax import SequenceHeader
from .errors import CorruptStreamError, InputError, PccodecError
from .sequence_common import DecodedFrame, reference_reach
from .sequence_decoder import MAX_FRAME_THREADS, SpcReader, _done, _kept


class _NeedMore(Exception):
    """Internal: the bytes a read asks for have not arrived yet (never leaves this module)."""


class _ArrivedBytes:
    """A read-only file object over the bytes fed so far, at absolute stream offsets. Until the
    input has ended, a read past them raises _NeedMore instead of returning short, so that the
    chunk reader cannot mistake "not yet" for "end of stream"."""

    def __init__(self) -> None:
        self.base = 0                     # stream offset of _buf[0]
        self._buf = bytearray()
        self._pos = 0
        self.ended = False

    @property
    def end(self) -> int:
        return self.base + len(self._buf)

    def append(self, data: bytes) -> None:
        self._buf += data

    def read(self, n: int) -> bytes:
        avail = self.end - self._pos
        if n > avail and not self.ended:
            raise _NeedMore
        start = self._pos - self.base
        out = bytes(self._buf[start:start + min(n, avail)])
        self._pos += len(out)
        return out

    def seek(self, offset: int, whence: int = 0) -> int:
        if whence != 0:
            raise OSError("a stream still arriving has no end to seek to")
        self._pos = offset
        return offset

    def tell(self) -> int:
        return self._pos

    def restart(self, offset: int) -> None:
        """Forget everything: the next bytes fed are those from stream offset `offset`."""
        self._buf.clear()
        self.base = self._pos = offset
        self.ended = False

    def release(self, upto: int) -> None:
        """Forget the bytes before `upto` (they have been parsed)."""
        del self._buf[:upto - self.base]
        self.base = upto


class StreamDecoder:
    """Push decoding of a .spc stream. `feed(bytes)` in any split, `frames_ready()` yields the
    frames whose bytes are complete (in order, decoded), `close()` ends the input.

    Errors are pccodec's typed ones, as from `pccodec.open`: a corrupt frame i is raised by
    `frames_ready()` after frames 0..i-1 have been yielded; a stream cut off is found only at
    `close()` (until then its bytes may still come), which raises the error unless frames are
    still waiting, in which case the next `frames_ready()` yields them and then raises it. A
    failed decoder stays failed: later calls raise the same error.

    Seeking: `seek(frame=i)` or `seek(time=t)` once the position of the GOP is known (its key
    frame has arrived, or the frame index at the end of the stream has) returns the byte offset
    from which the caller feeds the stream again; the frames from i on come out.

    max_depth: level of detail, as for `pccodec.open`. threads > 1: up to that many frames
    decode at once (as `pccodec.open(..., threads=N)`; same frames, more memory)."""

    def __init__(self, max_depth: int | None = None, threads: int = 1) -> None:
        if max_depth is not None and not (isinstance(max_depth, int) and max_depth >= 0):
            raise InputError("max_depth must be an integer >= 0")
        if not (isinstance(threads, int) and 1 <= threads <= MAX_FRAME_THREADS):
            raise InputError(f"threads must be 1..{MAX_FRAME_THREADS}")
        self._max_depth, self.threads = max_depth, threads
        self._src = _ArrivedBytes()
        self._reader: SpcReader | None = None
        self._scan = 0                    # offset of the first chunk not yet complete
        self._tried = -1                  # _scan when the last parse attempt ran out of bytes
        self._next = 0                    # next frame to read
        self._start = 0                   # first frame to yield (after a seek)
        self._first = 0                   # frame the current pass began reading at
        self._seen: list[tuple[int, int, int, int]] = []   # this pass: offset, size, type, pts
        self._known: list[tuple[int, int, int, int]] = []  # every frame located so far
        self._tail_read = False
        self._pending: deque[Future] = deque()
        self._failure: PccodecError | None = None         # found in stream order, not raised yet
        self._error: BaseException | None = None          # raised: the decoder is dead
        self._pool: ThreadPoolExecutor | None = None

    # --- what a player asks --------------------------------------------------------------
    @property
    def header(self) -> SequenceHeader | None:
        """The sequence header (None until it has arrived)."""
        return None if self._reader is None else self._reader.header

    @property
    def fps(self) -> float | None:
        return None if self._reader is None else self._reader.fps

    def __len__(self) -> int:
        """Frames the sequence header announces (0 until it has arrived)."""
        return 0 if self._reader is None else len(self._reader)

    @property
    def frames_located(self) -> int:
        """How many frames' positions are known (seek targets): all once the index arrived."""
        return len(self._known)

    @property
    def buffered_bytes(self) -> int:
        """Bytes held: the unparsed tail."""
        return self._src.end - self._src.base

    @property
    def done(self) -> bool:
        """The whole stream has been read and checked, and every frame handed out."""
        return self._tail_read and self._src.ended and not self._pending and \
            self._failure is None

    # --- input -----------------------------------------------------------------------------
    def feed(self, data: bytes) -> None:
        """Hand over the next bytes of the stream (any length, including 0)."""
        self._raise_if_dead()
        if self._src.ended:
            raise InputError("feed() after close()")
        self._src.append(bytes(data))
        self._advance_scan()

    def close(self) -> None:
        """End of input. Raises the stream's typed error if it is cut off (or its tail is
        wrong) and no frame is waiting before the error; else frames_ready() raises it."""
        self._raise_if_dead()
        if not self._src.ended:
            self._src.ended = True
            self._tried = -1
            self._fill()
        if not self._pending and self._failure is not None:
            self._die(self._failure)
        if self._pool is not None and not self._pending:
            self._pool.shutdown(wait=True)
            self._pool = None

    def frames_ready(self) -> Iterator[DecodedFrame]:
        """Every frame that the bytes fed so far complete, decoded, in order."""
        self._raise_if_dead()
        while True:
            self._fill()
            if not self._pending:
                break
            try:
                frame = self._pending.popleft().result()
            except PccodecError as e:
                self._die(e)
            yield frame
        if self._failure is not None:
            # Before close() a reader never sees an end, so this error is final.
            self._die(self._failure)

    def seek(self, frame: int | None = None, time: float | None = None) -> int:
        """Restart at frame `frame` (or the last frame presented at or before `time` seconds).
        Returns the stream offset from which to feed() again: the key frame of its GOP.
        InputError when that frame's position is not known yet."""
        self._raise_if_dead()
        if self._reader is None:
            raise InputError("seek before the sequence header has arrived")
        if (frame is None) == (time is None):
            raise InputError("seek by frame or by time (one of them)")
        if time is not None:
            ticks = time * self._reader.header.fps_num / self._reader.header.fps_den
            pts = [k[3] for k in self._known]
            if not self._known or (ticks > pts[-1] and len(self._known) < len(self)):
                raise InputError(f"time {time} s lies beyond the frames located so far")
            frame = max(0, bisect.bisect_right(pts, ticks + 1e-9) - 1)
        if not 0 <= frame < len(self):
            raise InputError(f"frame {frame} out of range (0..{len(self) - 1})")
        if frame >= len(self._known):
            raise InputError(f"frame {frame}'s position is not known yet (frames 0.."
                             f"{len(self._known) - 1} are)")
        key = frame
        while key > 0 and self._known[key][2] != ids.FRAME_KEY:
            key -= 1
        self._drop_pending()
        offset = self._known[key][0]
        self._src.restart(offset)
        self._reader._reader.seek(offset)
        self._reader._key = None          # as SpcReader.frames() does at a new start
        self._scan, self._tried = offset, -1
        self._next, self._start, self._first = key, frame, key
        self._seen, self._tail_read, self._failure = [], False, None
        return offset

    # --- machinery ---------------------------------------------------------------------------
    def _raise_if_dead(self) -> None:
        if self._error is not None:
            raise self._error

    def _die(self, e: BaseException) -> None:
        self._drop_pending()
        self._error = _kept(e)
        raise self._error

    def _drop_pending(self) -> None:
        for f in self._pending:
            f.cancel()
        self._pending.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _advance_scan(self) -> None:
        """Move past every chunk that has arrived whole (only its 8-byte head is looked at; a
        head the chunk reader will reject makes everything count as arrived, to be rejected)."""
        src = self._src
        if self._scan < ids.FILE_HEADER_SIZE:
            if src.end < ids.FILE_HEADER_SIZE:
                return
            self._scan = ids.FILE_HEADER_SIZE
        while src.end - self._scan >= 8:
            i = self._scan - src.base
            ctype = bytes(src._buf[i:i + 4])
            (length,) = struct.unpack("<I", src._buf[i + 4:i + 8])
            if (length > ids.MAX_CHUNK_SIZE
                    or not all(65 <= c <= 90 or 97 <= c <= 122 for c in ctype)):
                self._scan = 1 << 62
                return
            if src.end < self._scan + ids.CHUNK_OVERHEAD + length:
                return
            self._scan += ids.CHUNK_OVERHEAD + length

    def _attempt(self, step) -> bool:
        """Run one parsing step; False (and the reader back where it was) if bytes are
        missing."""
        rd = self._reader._reader if self._reader is not None else None
        pos = self._src.tell() if rd is None else rd.pos
        try:
            step()
            return True
        except _NeedMore:
            if rd is not None:
                rd.seek(pos)
            else:
                self._src.seek(pos)
            self._tried = self._scan
            return False

    def _fill(self) -> None:
        """Read and start decoding frames while their bytes are here and the in-flight limit
        allows; record the first stream error in stream order."""
        while (self._failure is None and len(self._pending) < self.threads
               and (self._scan != self._tried or self._src.ended)):
            try:
                if not self._step():
                    return
            except PccodecError as e:
                self._failure = _kept(e)
                return

    def _step(self) -> bool:
        """One unit of work: open the stream, read a frame, or read the tail."""
        if self._reader is None:
            def open_stream() -> None:
                self._src.seek(0)
                self._reader = SpcReader(self._src, max_depth=self._max_depth)
            if not self._attempt(open_stream):
                self._reader = None
                return False
            return True
        rd = self._reader
        if self._next < len(rd):
            got: list = []
            if not self._attempt(lambda: got.append(rd._read_frame_chunks(self._next))):
                return False
            fc = got[0]
            entry = (fc.offset, fc.size, fc.header.frame_type, fc.header.pts)
            i = self._next
            if i < len(self._known):
                if self._known[i] != entry:
                    raise CorruptStreamError("frame disagrees with where the stream located it "
                                             "before", offset=fc.offset, frame=i)
            else:
                self._known.append(entry)
            self._seen.append(entry)
            job = rd._prepare(fc)
            self._next += 1
            self._src.release(rd._reader.pos)
            if i >= self._start:
                self._pending.append(self._submit(job))
            return True
        if not self._tail_read:
            got = []
            if not self._attempt(lambda: got.append(rd._read_tail(self._seen, self._first))):
                return False
            self._tail_read = True
            self._known = [(e.offset, e.size, e.frame_type, e.pts) for e in got[0].entries]
            self._src.release(rd._reader.pos)
        if self._src.end > rd._reader.pos:
            raise CorruptStreamError("data after the end chunk", offset=rd._reader.pos)
        return False

    def _submit(self, job) -> Future:
        if self.threads > 1 and reference_reach(self._reader.header.tools) != 1:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="spc-stream")
            return self._pool.submit(job)
        try:
            return _done(job())
        except PccodecError as e:
            f: Future = Future()
            f.set_exception(_kept(e))
            return f
