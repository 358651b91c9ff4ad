"""Real-time playback of a .spc stream: the clock, frame dropping and the displayed level of
detail, shared by spc-play's window and its headless mode (numpy only; the window is in
pccodec/cli/spc_play.py).

Bytes are fed to a StreamDecoder as a network would deliver them (in pieces), so playback
exercises the push decoder. Frame i is due at its presentation time after the first frame; a
decoded frame whose successor is already due is dropped (not shown), so a slow display keeps
the clock by showing fewer frames; but when the picture has not changed for STALE seconds a
late frame is shown anyway (counted as late), so that a decoder slower than the stream shows
every frame it can rather than freezing on the first. A display that cannot draw a frame within half a frame
interval shows every second point (then every fourth...), and returns to full detail when it
has time to spare.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from .byte_source import open_source
from .errors import InputError
from .sequence_common import DecodedFrame
from .stream_decoder import StreamDecoder

READ_SIZE = 1 << 16             # bytes handed to the decoder at a time
MAX_STRIDE = 64                 # the coarsest display: one point in 64
STALE = 0.25                    # seconds without a new picture before a late frame is shown


@dataclass
class PlaybackStats:
    frames_decoded: int = 0
    delivered: int = 0          # frames shown on time
    dropped: int = 0            # decoded, but late: their successor was already due
    late: int = 0               # shown although their successor was due (the picture was stale)
    seconds: float = 0.0        # wall time from the first frame's due time to the end
    cpu_seconds: float = 0.0
    first_frame_latency: float = 0.0   # start to first frame decoded
    stream_fps: float = 0.0
    decode_depth: int = 0       # the level of detail decoded (grid bits unless --max-depth)
    grid_bits: int = 0
    coarsest_stride: int = 1    # display level of detail: 1 in N points shown at worst
    loops: int = 0

    @property
    def delivered_fps(self) -> float:
        return self.delivered / self.seconds if self.seconds > 0 else 0.0

    def as_json(self) -> dict:
        out = asdict(self)
        out["delivered_fps"] = round(self.delivered_fps, 3)
        out["decoded_fps"] = round(self.frames_decoded / self.seconds, 3) if self.seconds else 0.0
        out["level_of_detail"] = {"decode_depth": self.decode_depth, "grid_bits": self.grid_bits,
                                  "coarsest_display_stride": self.coarsest_stride}
        for k in ("seconds", "cpu_seconds", "first_frame_latency", "stream_fps"):
            out[k] = round(out[k], 4)
        return out


class Player:
    """Plays a .spc file against the wall clock. `present(frame, stride)` draws a frame (one
    point in `stride`); `idle(seconds)` waits while keeping a window responsive and returns
    False to stop. Keys call pause(), seek_by(seconds) and toggle loop."""

    def __init__(self, path: str | Path, present: Callable[[DecodedFrame, int], None],
                 idle: Callable[[float], bool] = lambda s: (time.sleep(max(s, 0.0)), True)[1],
                 *, loop: bool = False, speed: float = 1.0, max_depth: int | None = None,
                 threads: int = 1, clock: Callable[[], float] = time.perf_counter) -> None:
        if not speed > 0:
            raise InputError("--speed must be > 0")
        self._f = open_source(path)                 # a file, or an http(s) URL
        self._present, self._idle, self._clock = present, idle, clock
        self.loop, self.speed, self.paused = loop, speed, False
        self.dec = StreamDecoder(max_depth=max_depth, threads=threads)
        self._max_depth = max_depth
        self._frames = None
        self._eof = False
        self._base: tuple[float, float] | None = None     # (wall clock, stream time) at a start
        self._pending_seek: float | None = None
        self.stride = 1
        self.stats = PlaybackStats()
        self.current: DecodedFrame | None = None
        self._started: float | None = None
        self._last_shown = float("-inf")

    def rate_now(self) -> float:
        """Frames delivered per second so far."""
        if self._started is None:
            return 0.0
        return self.stats.delivered / max(self._clock() - self._started, 1e-9)

    # --- keys ------------------------------------------------------------------------------
    def pause(self) -> None:
        self.paused = not self.paused
        if not self.paused and self.current is not None:
            self._base = (self._clock(), self.current.time)   # resume where it stopped

    def seek_by(self, seconds: float) -> None:
        now = self.current.time if self.current is not None else 0.0
        self._pending_seek = max(0.0, now + seconds)

    # --- the loop ----------------------------------------------------------------------------
    def _next_frame(self) -> DecodedFrame | None:
        """The next decoded frame, reading the file as needed; None at the end."""
        while True:
            if self._frames is None:
                self._frames = self.dec.frames_ready()
            frame = next(self._frames, None)
            if frame is not None:
                return frame
            self._frames = None
            if self._eof:
                return None
            data = self._f.read(READ_SIZE)
            if data:
                self.dec.feed(data)
            else:
                self._eof = True
                self.dec.close()

    def _restart_at(self, frame: int | None = None, time_s: float | None = None) -> None:
        off = self.dec.seek(frame=frame, time=time_s)
        self._f.seek(off)
        self._frames, self._eof, self._base = None, False, None

    def run(self) -> PlaybackStats:
        t0, c0 = self._clock(), time.process_time()
        try:
            while True:
                if self._pending_seek is not None:
                    target, self._pending_seek = self._pending_seek, None
                    try:
                        self._restart_at(time_s=target)
                    except InputError:          # not located yet: play on
                        pass
                while self.paused:
                    if not self._idle(0.03):
                        return self.stats
                frame = self._next_frame()
                if frame is None:
                    if not self.loop or len(self.dec) == 0:
                        break
                    self.stats.loops += 1
                    self._restart_at(frame=0)
                    continue
                now = self._clock()
                st = self.stats
                st.frames_decoded += 1
                if self._started is None:
                    self._started = now
                    st.first_frame_latency = now - t0
                    seq = self.dec.header
                    st.stream_fps, st.grid_bits = seq.fps, seq.grid_bits
                    st.decode_depth = (seq.grid_bits if self._max_depth is None
                                       else min(self._max_depth, seq.grid_bits))
                if self._base is None:
                    self._base = (now, frame.time)
                due = self._base[0] + (frame.time - self._base[1]) / self.speed
                interval = 1.0 / (st.stream_fps * self.speed) if st.stream_fps else 0.0
                late = now > due + interval and frame.index + 1 < len(self.dec)
                if late and now - self._last_shown < STALE:
                    st.dropped += 1               # its successor is due already
                    continue
                st.late += late
                if now < due and not self._idle(due - now):
                    break
                t_draw = self._clock()
                self._present(frame, self.stride)
                self._adapt(self._clock() - t_draw, interval)
                self.current = frame
                self._last_shown = self._clock()
                st.delivered += 1
        finally:
            end = self._clock()
            self.stats.seconds = end - (self._started if self._started is not None else t0)
            self.stats.cpu_seconds = time.process_time() - c0
            self._f.close()
        return self.stats

    def _adapt(self, draw_seconds: float, interval: float) -> None:
        """Display level of detail: fewer points when drawing eats the frame interval."""
        if not interval:
            return
        if draw_seconds > 0.5 * interval and self.stride < MAX_STRIDE:
            self.stride *= 2
        elif draw_seconds < 0.15 * interval and self.stride > 1:
            self.stride //= 2
        self.stats.coarsest_stride = max(self.stats.coarsest_stride, self.stride)
