"""Ground-truth sequences: a posed character sampled like a capture, plus its true skeleton.

`make_sequence` poses the MakeHuman body with a BVH clip (or a skinned glTF character with its
own animation), fits the whole sequence into one 2^bits voxel grid, samples the posed surface
each frame, and writes `frame_NNNN.ply`, `skeleton.json` (docs/skeleton-format.md) and a PNG.
Coordinates: y up, the body faces +z in its rest pose; skeleton positions are in voxel units.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..datasets import REPO_ROOT
from ..errors import InputError
from ..motion.skeleton_io import SkeletonSequence, write_skeleton_json
from ..ply import write_ply
from . import surface
from .patterns import body_colours

DEFAULT_BVH = REPO_ROOT / "assets" / "cmu-mocap" / "131_01.bvh"
DEFAULT_GLB = REPO_ROOT / "assets" / "cesiumman" / "CesiumMan.glb"
MAKEHUMAN_DIR = REPO_ROOT / "assets" / "makehuman"
MAX_FRAMES = 10_000       # 5.5 minutes at 30 fps; posed frames are made on demand


@dataclass
class PosedCharacter:
    """A character posed over all frames, in metres (y up)."""

    name: str
    faces: np.ndarray                     # T×3
    rest_vertices: np.ndarray             # V×3, for the fixed sampling
    vertices: Callable[[int], np.ndarray]  # frame -> V×3 posed surface
    joints: np.ndarray                    # F×20×3 ground-truth joints
    colour: Callable[[np.ndarray, np.ndarray], np.ndarray]   # (tri, bary) -> N×3 uint8
    start_s: float = 0.0


@dataclass
class SequenceFiles:
    """What make_sequence wrote, and the grid it used."""

    ply_paths: list[Path]
    skeleton_path: Path
    png_path: Path | None
    units_per_metre: float
    point_counts: list[int] = field(default_factory=list)


def pose_makehuman(bvh: str | Path, times: np.ndarray, height_m: float = 1.75,
                   makehuman_dir: str | Path = MAKEHUMAN_DIR, start_s: float = 0.0
                   ) -> PosedCharacter:
    """The MakeHuman body driven by a BVH clip at `times` (seconds from the clip start)."""
    from .bvh import read_bvh
    from .makehuman import joints20, load_makehuman, retarget, skin_vertices

    body = load_makehuman(makehuman_dir, height_m)
    clip = read_bvh(bvh)
    rot, head = retarget(body, clip, times)

    def colour(tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        rest = surface.interpolate(body.vertices, body.faces, tri, bary)
        # The region of the corner nearest the sample, so region borders follow mesh edges.
        corner = body.faces[tri, np.argmax(bary, axis=1)]
        return body_colours(rest, body.regions[corner])

    return PosedCharacter("makehuman+" + Path(bvh).name, body.faces, body.vertices,
                          lambda f: skin_vertices(body, rot[f], head[f]),
                          joints20(body, rot, head), colour, start_s)


def pose_gltf(glb: str | Path, times: np.ndarray, start_s: float = 0.0) -> PosedCharacter:
    """A skinned glTF character with its first animation (looped) at `times`."""
    from .gltf import load_gltf

    ch = load_gltf(glb)
    joints = np.stack([ch.joints20(ch.global_matrices(float(t))) for t in times])
    rest = ch.skin(ch.global_matrices_rest())
    return PosedCharacter(Path(glb).name, ch.faces, rest,
                          lambda f: ch.skin(ch.global_matrices(float(times[f]))),
                          joints, ch.colours, start_s)


def turned(char: PosedCharacter, frames: int, rotate_seed: int | None, roll_deg: float
           ) -> tuple[PosedCharacter, np.ndarray]:
    """`char` rolled about z by 0..roll_deg over the frames (about its joints' centre), then
    turned by the random rotation of `rotate_seed`; also where the world's +y went."""
    from scipy.spatial.transform import Rotation

    turn = (Rotation.random(random_state=rotate_seed).as_matrix() if rotate_seed is not None
            else np.eye(3))
    angles = np.radians(roll_deg) * np.arange(frames) / max(frames - 1, 1)
    rots = [turn @ Rotation.from_euler("z", a).as_matrix() for a in angles]
    centres = char.joints.mean(axis=1)

    def move(f: int, p: np.ndarray) -> np.ndarray:
        return (p - centres[f]) @ rots[f].T + centres[f]

    joints = np.stack([move(f, char.joints[f]) for f in range(frames)])
    out = PosedCharacter(char.name, char.faces, char.rest_vertices,
                         lambda f: move(f, char.vertices(f)), joints, char.colour, char.start_s)
    return out, turn @ np.array([0.0, 1.0, 0.0])


def fit_grid(lo: np.ndarray, hi: np.ndarray, bits: int, margin_m: float
             ) -> tuple[float, np.ndarray]:
    """Voxels per metre and offset that place the box lo..hi (metres), centred, in the grid."""
    lo = lo - margin_m
    hi = hi + margin_m
    side = 1 << bits
    # Keep 2 % of the grid free on every side so noise and rounding stay inside.
    usable = (side - 1) * 0.96
    scale = usable / float(np.max(hi - lo))
    offset = (side - 1) / 2.0 - 0.5 * (lo + hi) * scale
    return scale, offset


def preview_frames(frames: int, count: int = 4) -> list[int]:
    """The frames shown in the preview picture: evenly spread, first and last included."""
    return sorted(set(np.linspace(0, frames - 1, min(count, frames)).round().astype(int).tolist()))


def make_sequence(source: str = "makehuman", *, out_dir: str | Path,
                  bvh: str | Path | None = None, glb: str | Path | None = None,
                  frames: int = 60, fps: float = 30.0, start: float | None = None,
                  bits: int = 10, density: float = 3.0, seed: int = 0,
                  fixed_sampling: bool = False, noise_mm: float = 0.0, height_m: float = 1.75,
                  png: str | Path | bool = True, rotate_seed: int | None = None,
                  roll_deg: float = 0.0,
                  progress: Callable[[int], None] | None = None) -> SequenceFiles:
    """Write a ground-truth sequence into `out_dir` and return the paths written.

    source: "makehuman" (driven by `bvh`, default the bundled CMU 131_01 clip) or "gltf"
    (`glb`, default the bundled CesiumMan). start: seconds into the clip; None picks the
    window where the BVH root travels furthest (0 for glTF). density: surface samples per
    square voxel before voxelisation (3 fills ~77 % of the voxels a dense sampling would,
    and looks closed; see docs/ground-truth-sequences.md). noise_mm: Gaussian position
    noise (σ, mm). fixed_sampling: one surface sampling for all frames (points move with the
    skin) instead of new random samples every frame. png: True for `out_dir/preview.png`,
    a path, or False. rotate_seed: turn the whole sequence by a random rotation drawn from
    this seed (a capture in any orientation). roll_deg: also roll the body about its facing
    axis (z) by up to this angle over the sequence, about its centre, growing linearly from 0
    at the first frame (a body lying down, turning upside down). progress: called once per
    frame written.
    """
    if source not in ("makehuman", "gltf"):
        raise InputError(f"source must be 'makehuman' or 'gltf', not {source!r}")
    if not 1 <= frames <= MAX_FRAMES:
        raise InputError(f"frames must be 1..{MAX_FRAMES}, got {frames}")
    if not 0 < fps <= 1000:
        raise InputError(f"fps must be in (0, 1000], got {fps}")
    if not 4 <= bits <= 16:
        raise InputError(f"bits must be 4..16, got {bits}")
    if not 0 < density <= 1000:
        raise InputError(f"density must be in (0, 1000] samples per square voxel, got {density}")
    if not 0 <= noise_mm <= 100:
        raise InputError(f"noise must be 0..100 mm, got {noise_mm}")
    if not 0 <= seed < 2**63:
        raise InputError(f"seed must be 0..2^63-1, got {seed}")
    if start is not None and start < 0:
        raise InputError(f"start must be >= 0 s, got {start}")
    if not -3600 <= roll_deg <= 3600:
        raise InputError(f"roll must be -3600..3600 degrees, got {roll_deg}")
    if rotate_seed is not None and not 0 <= rotate_seed < 2**32:
        raise InputError(f"rotation seed must be 0..2^32-1, got {rotate_seed}")
    out = Path(out_dir)
    length_s = (frames - 1) / fps
    if source == "makehuman":
        from .bvh import busiest_start, read_bvh

        bvh = Path(bvh) if bvh is not None else DEFAULT_BVH
        if start is None:
            start = busiest_start(read_bvh(bvh), length_s)
        times = start + np.arange(frames) / fps
        char = pose_makehuman(bvh, times, height_m, start_s=start)
    else:
        start = 0.0 if start is None else start
        times = start + np.arange(frames) / fps
        char = pose_gltf(glb if glb is not None else DEFAULT_GLB, times, start)
    up = np.array([0.0, 1.0, 0.0])
    if rotate_seed is not None or roll_deg:
        char, up = turned(char, frames, rotate_seed, roll_deg)

    noise_m = noise_mm / 1000.0
    # First pass: the bounding box of the whole sequence, so all frames share one grid.
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for f in range(frames):
        v = char.vertices(f)
        lo, hi = np.minimum(lo, v.min(axis=0)), np.maximum(hi, v.max(axis=0))
    scale, offset = fit_grid(lo, hi, bits, 4.0 * noise_m)
    out.mkdir(parents=True, exist_ok=True)
    fixed = None
    if fixed_sampling:
        rng = np.random.default_rng([seed, 1 << 32])
        areas = surface.triangle_areas(char.rest_vertices, char.faces)
        n = int(np.ceil(density * areas.sum() * scale * scale))
        tri, bary = surface.sample_triangles(rng, areas, n)
        fixed = (tri, bary)

    paths: list[Path] = []
    counts: list[int] = []
    shown = preview_frames(frames) if png is not False else []
    clouds: list[tuple[np.ndarray, np.ndarray]] = []
    for f in range(frames):
        rng = np.random.default_rng([seed, f])
        verts = char.vertices(f)
        if fixed is None:
            areas = surface.triangle_areas(verts, char.faces)
            n = int(np.ceil(density * areas.sum() * scale * scale))
            tri, bary = surface.sample_triangles(rng, areas, n)
        else:
            tri, bary = fixed
        pts = surface.interpolate(verts, char.faces, tri, bary)
        if noise_m > 0:
            pts = pts + rng.normal(0.0, noise_m, pts.shape)
        vox, first = surface.voxelise(pts, scale, offset, bits)
        vcol = char.colour(tri[first], bary[first])
        path = out / f"frame_{f:04d}.ply"
        write_ply(path, vox, vcol)
        paths.append(path)
        counts.append(len(vox))
        if f in shown:
            clouds.append((vox, vcol))
        if progress is not None:
            progress(f)

    joints_vox = char.joints * scale + offset
    skel_path = out / "skeleton.json"
    extra = {
        "source": char.name, "frames": [p.name for p in paths], "fps": fps,
        "start_s": round(float(char.start_s), 6), "bits": bits,
        "up_axis": "+y" if up[1] == 1.0 else [round(float(v), 6) for v in up],
        "rotate_seed": rotate_seed, "roll_deg": roll_deg,
        "seed": seed, "density": density, "fixed_sampling": fixed_sampling,
        "noise_mm": noise_mm, "generator": "tools/make_sequence.py (pccodec.synth)",
        # Standing (rest-pose) height, so that errors can be scaled to a 1.75 m body.
        "body_height_m": round(float(np.ptp(char.rest_vertices[:, 1])), 4),
    }
    write_skeleton_json(skel_path, SkeletonSequence(joints_vox, scale, extra=extra))
    png_path = None
    if png is not False:
        from .render import render_preview

        png_path = out / "preview.png" if png is True else Path(png)
        render_preview(png_path, clouds, joints_vox[shown], shown,
                       title=f"{char.name}: {frames} frames at {fps:g} fps, {bits}-bit grid")
    return SequenceFiles(paths, skel_path, png_path, scale, counts)
