"""What every spc-* command shares: one-line errors, progress bars, JSON output."""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Callable

from ..errors import PccodecError


def run(prog: str, body: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser,
        argv: list[str] | None) -> int:
    """Parse, run, and turn a PccodecError into `prog: error: message` and exit status 1 (a bad
    option into one such line and status 2)."""
    # A bad option is an input error like any other: one line, not argparse's usage block.
    parser.error = lambda message: parser.exit(2, f"{prog}: error: {message} "
                                                  f"(see {prog} --help)\n")
    args = parser.parse_args(argv)
    try:
        return body(args)
    except PccodecError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


class Progress:
    """A tqdm bar per stage on a terminal; silent with --quiet or when stderr is not a TTY."""

    def __init__(self, quiet: bool) -> None:
        self.enabled = not quiet and sys.stderr.isatty()
        self._bars: dict[str, object] = {}

    def __call__(self, stage: str, done: int, total: int, status: str = "") -> None:
        if not self.enabled:
            return
        from tqdm import tqdm
        bar = self._bars.get(stage)
        if bar is None:
            bar = self._bars[stage] = tqdm(total=total, desc=stage, unit="frame", leave=False)
        bar.n = done
        if status:          # frames/s, running bitrate, distance to a target (spc-encode)
            bar.set_postfix_str(status, refresh=False)
        bar.refresh()
        if done >= total:
            bar.close()

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()


def print_json(obj: object) -> None:
    print(json.dumps(obj, indent=2, default=float))


def formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.RawDescriptionHelpFormatter(prog, max_help_position=32)


def default_threads() -> int:
    """Threads a CLI uses unless told: the CPU count, at most 4 (each costs a frame's memory)."""
    return max(1, min(os.cpu_count() or 1, 4))
