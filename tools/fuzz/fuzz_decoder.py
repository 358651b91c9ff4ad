#!/usr/bin/env python3
"""atheris (libFuzzer) target for the .spc decoder: any input must decode or raise a
pccodec.errors.PccodecError, never another exception, a hang or a crash.

Half of the mutations have their chunk CRCs recomputed (tools/spc_mutate.fix_crcs) so that the
fuzzer reaches the payload decoders instead of stopping at the CRC check. Inputs whose length
is a multiple of 3 are also decoded at level of detail 3, and inputs whose length is a multiple
of 5 with three frame threads.

  mkdir -p /tmp/spc-corpus && cp conformance/valid/*.spc /tmp/spc-corpus/
  timeout 3700 .venv/bin/python tools/fuzz/fuzz_decoder.py /tmp/spc-corpus \\
      -max_total_time=3600 -timeout=10 -rss_limit_mb=1024 -artifact_prefix=/tmp/spc-crash-

Each artifact (/tmp/spc-crash-*) is a reproducer: run this script with the file as its only
argument to replay it, fix the decoder, then freeze it as an invalid stream with
tools/make_conformance.py --add-invalid FILE --name fuzz-... --error CLASS --description ...
"""
import sys
from pathlib import Path

import atheris

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools"))


def _import_numba_modules() -> None:
    """Import the modules holding numba kernels before instrumenting: atheris rewrites Python
    bytecode, which numba cannot compile. (Compiled kernels get no coverage feedback.)"""
    import importlib
    for path in sorted((REPO / "pccodec").rglob("*.py")):
        if "njit" in path.read_text(encoding="utf-8") and "encoder" not in path.name:
            importlib.import_module(".".join(path.relative_to(REPO).with_suffix("").parts))


_import_numba_modules()
with atheris.instrument_imports(include=["pccodec", "spc_mutate"]):
    import spc_mutate
    from pccodec.conformance import decode_everything
    from pccodec.errors import PccodecError


def test_one_input(data: bytes) -> None:
    try:
        decode_everything(data, max_depth=3 if len(data) % 3 == 0 else None,
                          threads=3 if len(data) % 5 == 0 else 1)
    except PccodecError:
        pass


def custom_mutator(data: bytes, max_size: int, seed: int) -> bytes:
    data = atheris.Mutate(data, max_size)
    return spc_mutate.fix_crcs(data) if seed & 1 else data


def main() -> None:
    atheris.Setup(sys.argv, test_one_input, custom_mutator=custom_mutator)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
