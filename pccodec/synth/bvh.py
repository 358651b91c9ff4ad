"""BVH motion files: parser and forward kinematics, sampled at any frame rate.

A BVH joint's rotation turns the offsets of its children, so with every rotation at zero the
offsets alone give the rest pose. Rotations are composed in the order the CHANNELS line lists
them (intrinsic), e.g. "Zrotation Yrotation Xrotation" means R = Rz @ Ry @ Rx.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError

_MAX_JOINTS = 1024
_MAX_FRAMES = 10_000_000


@dataclass
class BvhClip:
    """A parsed BVH file. End sites are joints without channels, named `<parent>_End`."""

    names: tuple[str, ...]
    parents: tuple[int, ...]          # -1 for the root; every parent precedes its child
    offsets: np.ndarray               # J×3 rest offsets from the parent, in file units
    channels: tuple[tuple[str, ...], ...]
    motion: np.ndarray                # F×C channel values, in file order
    frame_time: float                 # seconds

    @property
    def duration(self) -> float:
        """Time of the last frame, in seconds."""
        return (self.motion.shape[0] - 1) * self.frame_time

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"BVH has no joint {name!r} (joints: {', '.join(self.names)})") \
                from None

    def rest_positions(self) -> np.ndarray:
        """World positions of the joints with every rotation at zero (J×3)."""
        pos = np.zeros((len(self.names), 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos


def read_bvh(path: str | Path) -> BvhClip:
    """Parse a BVH file; InputError names the line that is wrong."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii", errors="strict")
    except FileNotFoundError:
        raise InputError(f"{path}: no such BVH file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read BVH: {e}") from None
    tokens = text.split()
    pos = 0

    def take(what: str) -> str:
        nonlocal pos
        if pos >= len(tokens):
            raise InputError(f"{path}: BVH ends early, expected {what}")
        pos += 1
        return tokens[pos - 1]

    def number(what: str) -> float:
        tok = take(what)
        try:
            v = float(tok)
        except ValueError:
            raise InputError(f"{path}: expected a number for {what}, found {tok!r}") from None
        if not np.isfinite(v):
            raise InputError(f"{path}: {what} is not finite")
        return v

    if take("HIERARCHY") != "HIERARCHY":
        raise InputError(f"{path}: not a BVH file (no HIERARCHY)")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    stack: list[int] = []
    kw = take("ROOT")
    if kw != "ROOT":
        raise InputError(f"{path}: expected ROOT, found {kw!r}")
    pending = ("ROOT", take("root name"))
    while True:
        kind, name = pending
        if len(names) >= _MAX_JOINTS:
            raise InputError(f"{path}: more than {_MAX_JOINTS} joints")
        if take("{") != "{":
            raise InputError(f"{path}: expected '{{' after joint {name}")
        j = len(names)
        names.append(name)
        parents.append(stack[-1] if stack else -1)
        if take("OFFSET") != "OFFSET":
            raise InputError(f"{path}: joint {name} has no OFFSET")
        offsets.append([number(f"{name} offset") for _ in range(3)])
        chans: tuple[str, ...] = ()
        if kind != "End":
            if take("CHANNELS") != "CHANNELS":
                raise InputError(f"{path}: joint {name} has no CHANNELS")
            n = int(number(f"{name} channel count"))
            if not 0 <= n <= 6:
                raise InputError(f"{path}: joint {name} has {n} channels (at most 6)")
            chans = tuple(take(f"{name} channel name") for _ in range(n))
            for c in chans:
                if c not in ("Xposition", "Yposition", "Zposition",
                             "Xrotation", "Yrotation", "Zrotation"):
                    raise InputError(f"{path}: joint {name} has unknown channel {c!r}")
        channels.append(chans)
        stack.append(j)
        # Children follow, then closing braces pop back up the tree.
        while True:
            tok = take("JOINT, End, } or MOTION")
            if tok == "JOINT":
                pending = ("JOINT", take("joint name"))
                break
            if tok == "End":
                take("Site")
                pending = ("End", names[stack[-1]] + "_End")
                break
            if tok == "}":
                stack.pop()
                if not stack:
                    break
                continue
            raise InputError(f"{path}: unexpected {tok!r} in HIERARCHY")
        if not stack:
            break
    if take("MOTION") != "MOTION":
        raise InputError(f"{path}: expected MOTION after the hierarchy")
    if take("Frames:") != "Frames:":
        raise InputError(f"{path}: expected 'Frames:'")
    nframes = int(number("frame count"))
    if take("Frame") != "Frame" or take("Time:") != "Time:":
        raise InputError(f"{path}: expected 'Frame Time:'")
    frame_time = number("frame time")
    if not 0 < frame_time < 10:
        raise InputError(f"{path}: frame time {frame_time} s is not plausible")
    nchan = sum(len(c) for c in channels)
    if not 1 <= nframes <= _MAX_FRAMES:
        raise InputError(f"{path}: frame count {nframes} out of range")
    body = tokens[pos:]
    if len(body) < nframes * nchan:
        raise InputError(f"{path}: BVH motion is truncated ({len(body)} of "
                         f"{nframes * nchan} values)")
    try:
        motion = np.array(body[: nframes * nchan], dtype=np.float64).reshape(nframes, nchan)
    except ValueError:
        raise InputError(f"{path}: non-numeric value in BVH motion") from None
    if not np.all(np.isfinite(motion)):
        raise InputError(f"{path}: BVH motion contains NaN or infinity")
    if "LeftUpLeg" in names:
        names = [_CMU_ALIASES.get(n, n) if not n.endswith("_End") else
                 _CMU_ALIASES.get(n[:-4], n[:-4]) + "_End" for n in names]
    return BvhClip(tuple(names), tuple(parents), np.asarray(offsets, dtype=np.float64),
                   tuple(channels), motion, frame_time)


# The other naming of the CMU conversions (LeftUpLeg, Spine1, LeftForeArm, ...) mapped onto the
# one the retargeting uses (that of 131_01.bvh); same skeleton, same joint order.
_CMU_ALIASES = {
    **{f"{side}{a}": f"{side}{b}" for side in ("Left", "Right") for a, b in (
        ("UpLeg", "Hip"), ("Leg", "Knee"), ("Foot", "Ankle"), ("ToeBase", "Toe"),
        ("Shoulder", "Collar"), ("Arm", "Shoulder"), ("ForeArm", "Elbow"), ("Hand", "Wrist"))},
    "LeftFingerBase": "lhand", "RightFingerBase": "rhand", "LeftHandIndex1": "LFingers",
    "RightHandIndex1": "RFingers", "LowerBack": "lowerback", "Spine": "Chest",
    "Spine1": "Chest2", "Neck": "lowerneck", "Neck1": "Neck",
}


def _root_translation(clip: BvhClip, frame_idx: np.ndarray) -> np.ndarray:
    """Root position channels (F×3) at integer frames; zero where the file has none."""
    out = np.zeros((len(frame_idx), 3))
    col = 0
    for j, chans in enumerate(clip.channels):
        for k, c in enumerate(chans):
            if c.endswith("position") and clip.parents[j] < 0:
                out[:, "XYZ".index(c[0])] = clip.motion[frame_idx, col + k]
        col += len(chans)
    return out


def _local_rotations(clip: BvhClip, frame_idx: np.ndarray) -> Rotation:
    """Local joint rotations at integer frames, as one flattened (F·J) Rotation."""
    m = clip.motion[frame_idx]
    quats = np.zeros((len(frame_idx), len(clip.names), 4))
    quats[..., 3] = 1.0
    col = 0
    for j, chans in enumerate(clip.channels):
        rot_axes = "".join(c[0] for c in chans if c.endswith("rotation"))
        rot_cols = [col + k for k, c in enumerate(chans) if c.endswith("rotation")]
        if rot_axes:
            quats[:, j] = Rotation.from_euler(rot_axes.upper(), m[:, rot_cols],
                                              degrees=True).as_quat()
        col += len(chans)
    return Rotation.from_quat(quats.reshape(-1, 4))


def sample_clip(clip: BvhClip, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global joint rotations (T×J×3×3) and positions (T×J×3) at `times` (seconds).

    Between stored frames, local rotations are slerped and the root translation is lerped,
    so any output frame rate works. Times outside the clip raise InputError.
    """
    times = np.asarray(times, dtype=np.float64)
    if times.size and (times.min() < 0 or times.max() > clip.duration + 1e-9):
        raise InputError(f"BVH clip lasts {clip.duration:.3f} s; asked for "
                         f"{times.min():.3f}..{times.max():.3f} s")
    nf = clip.motion.shape[0]
    f = times / clip.frame_time
    f0 = np.clip(np.floor(f + 1e-9).astype(np.int64), 0, nf - 1)
    f1 = np.minimum(f0 + 1, nf - 1)
    a = np.clip(f - f0, 0.0, 1.0)
    nj = len(clip.names)
    r0, r1 = _local_rotations(clip, f0), _local_rotations(clip, f1)
    t0, t1 = _root_translation(clip, f0), _root_translation(clip, f1)
    aj = np.repeat(a, nj)
    local = r0 * Rotation.from_rotvec((r0.inv() * r1).as_rotvec() * aj[:, None])
    local_m = local.as_matrix().reshape(len(times), nj, 3, 3)
    root_t = t0 + (t1 - t0) * a[:, None]
    glob_r = np.empty_like(local_m)
    glob_p = np.empty((len(times), nj, 3))
    for j, p in enumerate(clip.parents):
        if p < 0:
            glob_r[:, j] = local_m[:, j]
            glob_p[:, j] = clip.offsets[j] + root_t
        else:
            glob_r[:, j] = glob_r[:, p] @ local_m[:, j]
            glob_p[:, j] = glob_p[:, p] + glob_r[:, p] @ clip.offsets[j]
    return glob_r, glob_p


def busiest_start(clip: BvhClip, length_s: float) -> float:
    """Start time (s) of the `length_s` window in which the root travels furthest
    horizontally (x, z): picks the walking part of a "start, walk, stop" clip."""
    if length_s > clip.duration + 1e-9:
        raise InputError(f"BVH clip lasts {clip.duration:.3f} s, shorter than the "
                         f"{length_s:.3f} s asked for")
    root_t = _root_translation(clip, np.arange(clip.motion.shape[0]))
    n = int(np.floor(length_s / clip.frame_time + 1e-9))
    step = root_t[n:, [0, 2]] - root_t[: len(root_t) - n, [0, 2]]
    # Candidate starts must leave room for the whole window, rounding included.
    last = int(np.floor((clip.duration - length_s) / clip.frame_time + 1e-9))
    travel = np.linalg.norm(step, axis=1)[: last + 1]
    return float(np.argmax(travel)) * clip.frame_time
