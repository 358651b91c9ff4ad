"""Named encoder presets: each one a table of coding-tool settings, the only place they live.

`EncoderOptions`, `pccodec.encode()` and `spc-encode` all take their defaults from here
(`balanced`). An option given explicitly overrides its preset's value; an option that would
contradict what a preset promises (`lossless` with a tolerance) is an `InputError`, never a
silent override. Why each preset holds what it holds, with the figures: docs/encoder-presets.md.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from .errors import InputError


@dataclass(frozen=True)
class ToolSettings:
    """Every coding-tool setting a preset fixes (the encoder-side meaning of each option is in
    `spc-encode --help`; the bitstream tools they use are in docs/bitstream.md)."""

    reference: str = "previous"          # lossless geometry: "key" | "previous" | "interleaved"
    reference_with_tolerance: str = "key"   # lossy geometry: only "key" is allowed
    block_motion: bool = True
    block_size: int | None = None        # None: 32 lossless, 16 with a tolerance
    context_carry: bool = True
    motion_steps: bool = True
    colour_inter: bool = True            # lossy predicted colour: inter RAHT (bitstream 1.7)
    motion: str = "skeleton"             # "skeleton" | "none"
    prune: int = 4
    gop_threshold: float = 0.98
    max_gop: int = 32
    lossless_only: bool = False          # refuse a tolerance, lossy colour or a target
    profile: str = "default"             # "default" | "fast": the fast-decoding profile's
                                         # geometry and colour coding (docs/fast-profile.md)

    def as_dict(self) -> dict:
        return asdict(self)


DEFAULT_PRESET = "balanced"

PRESETS: dict[str, ToolSettings] = {
    # The fewest bits for lossless sequences (frame-before references): the default.
    "balanced": ToolSettings(),
    # Two reference chains that decode two frames at once (frame threads), a few % more bits.
    "fast-decode": ToolSettings(reference="interleaved"),
    # balanced, with a guarantee: geometry and colour lossless on the grid, or an error.
    "lossless": ToolSettings(lossless_only=True),
}

PRESET_HELP = {
    "balanced": "fewest bits for lossless geometry; decodes a GOP's frames one after another",
    "fast-decode": "two interleaved reference chains: two frames decode at once, a few % more "
                   "bits",
    "lossless": "balanced, and refuses any option that would lose geometry or colour",
}

# The options a preset sets; every other encode() argument has a fixed default.
TOOL_OPTIONS = tuple(f.name for f in fields(ToolSettings)
                     if f.name not in ("reference_with_tolerance", "lossless_only"))


def preset(name: str) -> ToolSettings:
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"unknown preset {name!r} (one of {', '.join(PRESETS)})") from None


@dataclass(frozen=True)
class Resolved:
    """What the encoder will use: the preset's table with the explicit options laid over it."""

    name: str
    tools: ToolSettings
    reference: str                       # the one that applies to this stream's geometry
    overridden: tuple[str, ...]          # options given explicitly that differ from the preset

    def metadata(self) -> dict:
        """The `meta` chunk's record of how the stream was written (spc-info prints it)."""
        t = self.tools.as_dict()
        t["reference"] = self.reference
        del t["reference_with_tolerance"], t["lossless_only"]
        return {"preset": self.name, "settings": t, "overridden": list(self.overridden)}


def resolve(name: str | None, explicit: dict, *, lossy_geometry: bool, lossy_colour: bool,
            target: bool) -> Resolved:
    """Lay the explicitly given tool options (None = not given) over preset `name`.

    `lossy_geometry` (a tolerance, or a target that may choose one) picks the reference the
    preset gives lossy geometry; it, `lossy_colour` and `target` are what `lossless` refuses.
    """
    name = name or DEFAULT_PRESET
    base = preset(name)
    given = {k: v for k, v in explicit.items() if v is not None}
    unknown = sorted(set(given) - set(TOOL_OPTIONS))
    if unknown:
        raise TypeError(f"encode() got unexpected keyword arguments {unknown}")
    if base.lossless_only:
        what = ("a rate or quality target" if target else "a tolerance" if lossy_geometry
                else "lossy colour" if lossy_colour else None)
        if what:
            raise InputError(f"--preset {name} keeps geometry and colour lossless: {what} "
                             "would lose them (drop it, or use --preset balanced)")
    tools = replace(base, **given)
    if "reference" in given:
        reference = given["reference"]
    else:
        reference = tools.reference_with_tolerance if lossy_geometry else tools.reference
    overridden = tuple(sorted(k for k, v in given.items() if getattr(base, k) != v))
    return Resolved(name, tools, reference, overridden)
