"""The initial 20-joint skeleton of one normalised frame (encoder side).

Input: the downsampled frame in normalised coordinates (up = +y, feet at 0, height 1).
Steps, after the STC paper's section 3.2, adapted to a level-set segmentation:

1. Patches: geodesic level sets from the top of the head (segmentation.py); the shortest-path
   tree of the patch graph from the head patch.
2. Pseudo-skeleton: every patch's centroid; tree edges join adjacent patches.
3. Extremities: tree leaves ranked by persistence (how far they stick out of the part of the
   tree already chosen); the four most persistent are the hands and feet, the root is the head.
4. CShoulder, Waist, Head: with the tree collapsed to its branching nodes, the Waist is where the
   two feet meet (degree three: torso + two legs, the lowest such node), CShoulder is the
   branching node nearest the head (maximum degree, ties: the highest), Head is the
   degree-one part adjacent to CShoulder (the root branch).
5. L/R Shoulder: the CShoulder patch (the geodesic band just below the neck) is cut into three
   parts of equal size across the body; the left and right parts' centroids.
6. Completion: each component's chain of patch centroids is resampled at the standard model's
   proportions (arc length measured along the chain), which fixes the joint count per
   component. Where a limb touches the torso its chain ends early; the chain's straight end
   (a forearm, a shin) is then extended to the standard length, or an elbow is put at arm's
   length behind and below the shoulder-wrist line. The paper's own rule (merge the shortest
   edge, split the longest) was measured worse and removed (docs/skeleton-extraction.md).
7. Inside the body: joints of thick parts (trunk, head, hips, knees) deeper than a few
   centimetres below the surface are moved toward it (onto_body).

Every step that can fail falls back to a proportional template and records a warning.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from ..motion.skeleton_model import JOINT_INDEX, NUM_JOINTS
from . import segmentation as seg

J = JOINT_INDEX
# A foot spread along its toe direction at least as much as vertically (std) lies on the
# floor and is read for the sequence's facing: walking feet 0.8-1.7, feet pointed down in a
# jump 0.5-0.65 (the tuned 13_13 jump excerpt).
FLAT_FOOT = 1.0


@dataclass
class Params:
    """Tunables, in normalised units (1 = body height)."""

    grid: float = 0.01            # downsampling cell (paper: 0.03 of the unit box)
    k: int = 8                    # neighbours per point
    max_edge: float = 0.025       # longer neighbour links are not surface
    level_width: float = 0.02     # geodesic level-set width
    min_persistence: float = 0.2   # a limb sticks out at least this far (shoulders: ~0.15)
    # Proportions along chains (body heights), after standard anthropometry.
    head_frac: float = 0.34       # Head joint at this fraction of the top-to-neck distance
    cshoulder_below_neck: float = -0.02
    deep_neck: float = 0.28       # a neck base deeper than this (typical: 0.18-0.22) is checked
    shoulder_band: float = 0.08   # geodesic depth of the CShoulder patch below the neck
    shoulder_band_above: float = 0.0
    hand_from_tip: float = 0.035
    wrist_from_tip: float = 0.095
    forearm: float = 0.135
    upper_arm: float = 0.15
    max_off_surface: float = 0.035  # arm joints further than this from every point: a bad fit
    # An arm chain whose tip ring has this fraction of the next rings' size (a fingertip's has
    # a tenth) and which spans less than this fraction of an arm starts at the wrist.
    cut_tip_ratio: float = 0.5
    cut_arm_frac: float = 0.72
    foot_from_tip: float = 0.012
    toe_depth: float = 0.06
    ankle_from_tip: float = 0.09
    shin: float = 0.222
    # Shins are scaled by the body's leg length (geodesic from crotch to toes) against this,
    # MakeHuman's: a big-headed body (CesiumMan's head is 21 % of its height, MakeHuman's 13 %)
    # has shorter legs for its height, and its knees were 3-5 cm too high. 0 turns it off.
    leg_geodesic: float = 0.50
    knee_forward: float = 0.015   # knee joint in front of the leg chain (all three test bodies)
    hip_below_waist: float = 0.018
    waist_above_crotch: float = 0.085
    spine_frac: float = 0.6       # Spine between CShoulder (0) and Waist (1), along the trunk
    trunk_back: float = 0.02      # spine and skull joints lie behind the trunk's centroids
    # Joints of thick parts end at most max_depth below the surface (4.5 cm on a 1.75 m body;
    # inf turns this off); each frame puts them at most frame_depth deep, leaving room for
    # the adjustment's averaging over time.
    max_depth: float = 0.026
    frame_depth: float = 0.021
    shoulder_spread: float = 1.15  # the shoulder parts' centroids lie inside the joints
    # Facing: the feet's, unless the torso's differs by more than torso_turn degrees (below).
    torso_elongation: float = 1.5
    torso_turn: float = 30.0
    # A hand touching the head: the arm's shoulder half joins the trunk at most this far
    # below the neck base.
    loop_join_band: float = 0.2


@dataclass
class FrameSkeleton:
    joints: np.ndarray                  # 20×3 normalised
    forward: np.ndarray                 # unit horizontal facing direction used for left/right
    warnings: list[str] = field(default_factory=list)
    found: set[str] = field(default_factory=set)   # limb components seen in this frame
    leg_length: float | None = None     # longer leg's crotch-to-toe geodesic, both legs found
    # The feet's facing without the previous frame's (None without feet): whether a sequence
    # was read facing the wrong way from its first frames on (extract.py) is decided by these.
    own_forward: np.ndarray | None = None


class _Tree:
    """Shortest-path tree of the patch graph rooted at the head patch."""

    def __init__(self, pg: seg.PatchGraph) -> None:
        p = len(pg.size)
        w = np.linalg.norm(pg.centroid[pg.edges[:, 0]] - pg.centroid[pg.edges[:, 1]], axis=1)
        g = coo_matrix((np.maximum(w, 1e-9), (pg.edges[:, 0], pg.edges[:, 1])), shape=(p, p))
        self.d, self.pred = dijkstra(g.tocsr(), directed=False, indices=pg.root,
                                     return_predecessors=True)
        self.pg = pg
        self.root = pg.root
        # Farthest geodesic distance below each patch: a limb's true tip, whichever finger
        # or toe its own leaf happens to be.
        self.reach = pg.dist.copy()
        for n in np.argsort(-np.where(np.isfinite(self.d), self.d, -1.0)):
            par = self.pred[n]
            if par >= 0:
                self.reach[par] = max(self.reach[par], self.reach[n])

    def path(self, n: int) -> list[int]:
        """Patches from n up to the root (inclusive)."""
        out = []
        while n >= 0:
            out.append(int(n))
            n = self.pred[n]
        return out

    def leaves(self) -> np.ndarray:
        is_leaf = np.isfinite(self.d)
        is_leaf[self.pred[self.pred >= 0]] = False
        is_leaf[self.root] = False
        return np.flatnonzero(is_leaf)

    def extremities(self, count: int, min_persistence: float) -> list[tuple[int, float]]:
        """Up to `count` leaves, most persistent first: (leaf, persistence)."""
        chosen = np.zeros(len(self.d), dtype=bool)
        chosen[self.root] = True
        out: list[tuple[int, float]] = []
        leaves = list(self.leaves())
        paths = {l: self.path(l) for l in leaves}
        for _ in range(count):
            best = None
            for l in leaves:
                p = paths[l]
                k = next(i for i, n in enumerate(p) if chosen[n])
                pers = self.d[l] - self.d[p[k]]
                if best is None or pers > best[0]:
                    best = (pers, l, p[:k])
            if best is None or best[0] < min_persistence:
                break
            out.append((best[1], float(best[0])))
            chosen[best[2]] = True
            leaves.remove(best[1])
        return out


def _chain_at(pts: np.ndarray, s: np.ndarray, target: float, reach: float = 0.1) -> np.ndarray:
    """Point at arc length `target` on a polyline with increasing arc lengths `s`.

    Beyond the chain's end the line fitted to its last `reach` of length is extended: a limb
    that runs into the torso is straight there (a forearm, a shin), so its axis carries on.
    """
    if len(s) == 1 or s[-1] <= 0:
        return pts[-1].copy()
    if target <= s[-1]:
        return np.array([np.interp(target, s, pts[:, d]) for d in range(3)])
    sel = s >= s[-1] - reach
    if sel.sum() < 2:
        sel[-2:] = True
    c = pts[sel] - pts[sel].mean(axis=0)
    v = np.linalg.svd(c, full_matrices=False)[2][0]
    if v @ (pts[-1] - pts[sel][0]) < 0:
        v = -v
    return pts[-1] + v * (target - s[-1])


def _two_bone(a: np.ndarray, c: np.ndarray, la: float, lc: float, hint: np.ndarray,
              ) -> np.ndarray:
    """Middle joint b with |b-a| = la, |b-c| = lc (as near as the distance |a-c| allows), on
    the side of the line a-c where `hint` lies: an elbow between shoulder and wrist."""
    ac = c - a
    dist = float(np.linalg.norm(ac))
    if dist < 1e-9:
        return hint.copy()
    u = ac / dist
    dist = min(dist, la + lc)
    x = (la * la - lc * lc + dist * dist) / (2 * dist)
    h = np.sqrt(max(la * la - x * x, 0.0))
    v = (hint - a) - u * ((hint - a) @ u)
    nv = float(np.linalg.norm(v))
    return a + u * x + (v / nv * h if nv > 1e-9 else 0.0)


# Joints found as centroids of rings (inside the body) that can lie deeper than max_depth in a
# thick part; of those, the spine's and the skull's move toward the back.
_DEEP_JOINTS = ("Head", "CShoulder", "Spine", "Waist", "LShoulder", "RShoulder", "LHip", "RHip",
                "LKnee", "RKnee", "LAnkle", "RAnkle")
_BACK_JOINTS = ("Head", "CShoulder", "Spine", "Waist")


def _toward_surface(q: np.ndarray, kd: cKDTree, joint: np.ndarray, max_depth: float,
                    back: np.ndarray | None = None, across: np.ndarray | None = None,
                    ) -> np.ndarray:
    """`joint` (inside the body), when deeper than `max_depth` below the surface, moved toward
    the surface until it is `max_depth` from it: straight toward its nearest point (across the
    body's thin direction); along `back` when given (the spine lies near the back, and one
    direction every frame keeps the trunk's bone lengths steady); or toward the nearest point
    but square to the direction `across` (a bone that must keep its length)."""
    d0 = float(kd.query(joint)[0])
    if d0 <= max_depth:
        return joint
    near = q[kd.query_ball_point(joint, d0 + 0.1)]
    rel = near - joint
    dist = np.linalg.norm(rel, axis=1)
    if back is None:
        back = rel[int(np.argmin(dist))]
        if across is None:
            return joint + back * (1.0 - max_depth / float(dist.min()))
        a = across / max(float(np.linalg.norm(across)), 1e-12)
        back = back - a * (back @ a)
    back = back / max(float(np.linalg.norm(back)), 1e-12)
    along = rel @ back
    off = np.linalg.norm(rel - np.outer(along, back), axis=1)
    # The first place along `back` where a surface point is max_depth away.
    ok = (along > 0) & (off < max_depth)
    if not ok.any():
        return joint
    t = along[ok] - np.sqrt(max_depth ** 2 - off[ok] ** 2)
    return joint + back * max(float(t.min()), 0.0)


def onto_body(q: np.ndarray, kd: cKDTree, joints: np.ndarray, forward: np.ndarray,
              max_depth: float) -> np.ndarray:
    """`joints` (20×3) with the thick parts' joints no deeper than `max_depth` below the
    surface of the frame `q` (kd: its tree); spine, skull and hip joints move backwards."""
    out = joints.copy()
    for name in _DEEP_JOINTS:
        j = out[J[name]]
        if name in _BACK_JOINTS:
            out[J[name]] = _toward_surface(q, kd, j, max_depth, -forward)
        elif name.endswith("Hip"):
            # Backwards (the hip joints sit behind the groin), square to the short Waist-hip
            # bone, which a few millimetres along it would lengthen by several per cent; the
            # nearest point's direction changed from frame to frame (hips 5 cm jitter).
            a = j - out[J["Waist"]]
            a = a / max(float(np.linalg.norm(a)), 1e-12)
            out[J[name]] = _toward_surface(q, kd, j, max_depth, -forward + a * (forward @ a))
        elif name.endswith("Knee"):
            # Square to the leg's axis (hip to ankle), which keeps thigh and shin lengths.
            side = name[0]
            out[J[name]] = _toward_surface(q, kd, j, max_depth,
                                           across=out[J[side + "Ankle"]] - out[J[side + "Hip"]])
        elif name.endswith("Ankle"):
            # Square to the shin (a boot or a trouser leg is thick at the ankle).
            side = name[0]
            out[J[name]] = _toward_surface(q, kd, j, max_depth, across=j - out[J[side + "Knee"]])
        else:
            out[J[name]] = _toward_surface(q, kd, j, max_depth)
    return out


def template(forward: np.ndarray) -> np.ndarray:
    """A standing skeleton of height 1 facing `forward`: the fallback of last resort."""
    f = np.array([forward[0], 0.0, forward[2]])
    f = f / np.linalg.norm(f) if np.linalg.norm(f) > 1e-9 else np.array([0.0, 0.0, 1.0])
    left = np.cross([0.0, 1.0, 0.0], f)
    # (lateral, height, forward) per joint, in body heights.
    table = {
        "CShoulder": (0, .82, 0), "LShoulder": (.11, .81, 0), "LElbow": (.14, .63, 0),
        "LWrist": (.15, .48, .02), "LHand": (.15, .43, .02), "Head": (0, .92, 0),
        "Spine": (0, .70, 0), "Waist": (0, .55, 0), "LHip": (.05, .52, 0),
        "LKnee": (.055, .285, .01), "LAnkle": (.06, .045, 0), "LFoot": (.06, .01, .09),
    }
    out = np.zeros((NUM_JOINTS, 3))
    for name, (lat, hgt, fwd) in table.items():
        out[J[name]] = left * lat + np.array([0.0, hgt, 0.0]) + f * fwd
        if name[0] == "L":
            out[J["R" + name[1:]]] = -left * lat + np.array([0.0, hgt, 0.0]) + f * fwd
    return out


def _pick_root(q: np.ndarray) -> int:
    # Top of the head: the highest point near the body's vertical axis (raised hands are
    # usually off to the side).
    hz = np.hypot(q[:, 0], q[:, 2])
    for r in (0.1, 0.2, np.inf):
        cand = np.flatnonzero(hz < r)
        if len(cand) >= 10:
            return int(cand[np.argmax(q[cand, 1])])
    return int(np.argmax(q[:, 1]))


def _limb_chain(tree: _Tree, leaf: int, stop: set[int], tip_depth: float = 0.06,
                ) -> tuple[np.ndarray, np.ndarray, int]:
    """Centroids from the leaf up to (excluding) the first patch in `stop`, their arc length
    from the limb's farthest tip (geodesic), and the patch where the chain meets `stop`."""
    path = tree.path(leaf)
    k = next((i for i, n in enumerate(path) if n in stop), len(path) - 1)
    nodes = path[: max(k, 1)]
    d = tree.pg.dist[nodes]
    deep = np.flatnonzero(d[0] - d >= tip_depth)
    k0 = int(deep[0]) if len(deep) else len(nodes) - 1
    s = np.maximum.accumulate(np.maximum(tree.reach[nodes[k0]] - d, 0.0))
    return tree.pg.centroid[nodes], s, path[k]


def _clean_chain(sizes: np.ndarray) -> int:
    """How many chain nodes (from the tip) still look like one limb: a ring that suddenly
    grows to several times the limb's usual size has run into the torso."""
    if len(sizes) < 4:
        return len(sizes)
    typical = np.median(sizes[: max(3, len(sizes) // 3)])
    big = np.flatnonzero(sizes > 3.0 * max(typical, 1))
    return int(big[0]) if len(big) and big[0] >= 2 else len(sizes)


def _cut_tip(sizes: np.ndarray, visible: float, p: Params) -> bool:
    """Whether an arm's chain (ring sizes from the tip) ends in a cut, not a hand: its tip
    ring is about as big as the rings above it (a fingertip's is a few points), and the arm
    seen from its tip to the shoulder (`visible`) is short of a whole arm. Then the hand lies
    on the body and the chain starts at the wrist."""
    if len(sizes) < 4:
        return False
    return bool(sizes[0] >= p.cut_tip_ratio * np.median(sizes[1:6]) and
                visible < p.cut_arm_frac * (p.wrist_from_tip + p.forearm + p.upper_arm))


def _elbow_leaf(tree: _Tree, arm: list[int], k_wrist: int, shoulder: np.ndarray,
                wrist: np.ndarray, below: float, p: Params) -> np.ndarray | None:
    """The centroid of a leaf that can be the elbow: one whose branch does not join the arm's
    chain (patches `arm`, from the hand's tip) below its wrist node `k_wrist` (that would be
    another finger), geodesically deeper than `below` (past the shoulders: not the chin),
    about an upper arm from the shoulder and a forearm from the wrist; the best fitting one."""
    index = {n: i for i, n in enumerate(arm)}
    best, out = np.inf, None
    for leaf in tree.leaves():
        c = tree.pg.centroid[leaf]
        if tree.pg.dist[leaf] <= below:
            continue
        ru = np.linalg.norm(c - shoulder) / p.upper_arm
        rf = np.linalg.norm(c - wrist) / p.forearm
        if not (0.6 < ru < 1.3 and 0.6 < rf < 1.4):
            continue
        join = next((index[n] for n in tree.path(int(leaf)) if n in index), len(arm))
        if join < k_wrist:
            continue
        res = (ru - 1.0) ** 2 + (rf - 1.0) ** 2
        if res < best:
            best, out = res, c.copy()
    return out


def _arc(pts: np.ndarray) -> np.ndarray:
    """Arc length along a polyline at each of its points, from the first."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])


def _head_loop(tree: _Tree, leaf: int, trunk: set[int], chain: tuple, d_sh: float,
               p: Params) -> tuple[np.ndarray, list[int]] | None:
    """A hand touching the head closes a loop: the tree (rooted at the head) reaches the hand
    through the head, and the arm's two halves meet in a cut, which is a leaf. When one half
    of `leaf`'s arm joins the trunk above the neck base (`d_sh`) and a patch across the cut
    leads to the shoulders (or the other way round): the arm's centroids from the hand, where
    it meets the head, toward the shoulder, and the patches of the hand's half."""
    pg = tree.pg
    hp, _, join = chain
    hand_half = pg.dist[join] < d_sh
    up = set(tree.path(leaf))
    best = None
    for a, b in pg.edges[(pg.edges[:, 0] == leaf) | (pg.edges[:, 1] == leaf)]:
        m = int(b if a == leaf else a)
        if m in up or leaf in tree.path(m):
            continue                              # not across the cut: up or down the branch
        if m in trunk:
            # The shoulder half lies in the trunk's own patches (the cut is at the shoulder).
            if not (hand_half and d_sh <= pg.dist[m] <= d_sh + p.loop_join_band):
                continue
            cand = (pg.dist[m], np.empty((0, 3)), [])
        else:
            mp, _, mjoin = _limb_chain(tree, m, trunk)
            if (pg.dist[mjoin] < d_sh) == hand_half:
                continue
            shoulder_join = mjoin if hand_half else join
            if not d_sh <= pg.dist[shoulder_join] <= d_sh + p.loop_join_band:
                continue
            cand = (pg.dist[m], mp, tree.path(m)[: len(mp)])
        if best is None or cand[0] > best[0]:
            best = cand
    if best is None:
        return None
    _, mp, m_patches = best
    if hand_half:
        return np.vstack([hp[::-1], mp]), tree.path(leaf)[: len(hp)]
    return np.vstack([mp[::-1], hp]), m_patches


def _subtree(tree: _Tree, node: int) -> np.ndarray:
    """Mask of the patches at or below `node` in the tree."""
    inside = np.zeros(len(tree.d), dtype=bool)
    inside[node] = True
    order = np.argsort(np.where(np.isfinite(tree.d), tree.d, np.inf))
    for n in order:
        par = tree.pred[n]
        if par >= 0 and inside[par]:
            inside[n] = True
    return inside


def _foot_direction(q: np.ndarray, tree: _Tree, leaf: int, stop: set[int], p: Params,
                    ) -> tuple[np.ndarray, float, float] | None:
    """Horizontal toe direction of one foot, how elongated the foot is, and how flat (its
    spread along that direction over its vertical spread: a foot pointed down in a jump
    is not flat, and which of its ends is the toe is a guess then).

    The foot = the patches below the ankle; its long horizontal axis points forward, toward
    the end further from the ankle (the heel sticks out less behind the ankle than the toes
    in front). Which leaf the tree ends in (heel or toe) does not matter.
    """
    pg = tree.pg
    path = tree.path(leaf)
    fp, fs, _ = _limb_chain(tree, leaf, stop)
    k = int(np.searchsorted(fs, 0.12))
    if k >= len(fp):
        return None
    ankle_node = path[k]
    mask = _subtree(tree, ankle_node)[pg.labels]
    pts = q[mask]
    if len(pts) < 10:
        return None
    h = pts[:, [0, 2]] - pg.centroid[ankle_node, [0, 2]]
    c = h - h.mean(axis=0)
    w, v = np.linalg.eigh(c.T @ c)
    axis = v[:, 1]
    proj = h @ axis
    if proj.max() < -proj.min():
        axis = -axis
    flat = float(np.std(proj) / max(float(np.std(pts[:, 1])), 1e-9))
    return (np.array([axis[0], 0.0, axis[1]]), float(np.sqrt(w[1] / max(w[0], 1e-12))), flat)


def _end_centroid(q: np.ndarray, tree: _Tree, leaf: int, fp: np.ndarray, fs: np.ndarray,
                  s_base: float, depth: float, fallback_s: float) -> np.ndarray:
    """Centroid of a limb's end (a foot's toes, a hand's palm and fingers): the points below
    the chain patch at arc length `s_base`, within `depth` of the farthest one along the
    base-to-tip axis. A mean over many points moves less from frame to frame than one chain
    point, and does not depend on which finger or toe the tree's leaf happens to be."""
    path = tree.path(leaf)
    k = min(int(np.searchsorted(fs, s_base)), len(fp) - 1)
    base = _chain_at(fp, fs, s_base)
    pts = q[_subtree(tree, path[k])[tree.pg.labels]]
    axis = fp[0] - base
    n = np.linalg.norm(axis)
    if len(pts) < 5 or n < 1e-9:
        return _chain_at(fp, fs, fallback_s)
    proj = (pts - base) @ (axis / n)
    end = pts[proj >= proj.max() - depth]
    return end.mean(axis=0) if len(end) >= 3 else _chain_at(fp, fs, fallback_s)


def _facing(votes: list[tuple[np.ndarray, float, float]], hint: np.ndarray | None
            ) -> np.ndarray | None:
    """Combine the feet's directions. With a previous frame, a body does not turn round
    between two frames: feet pointing more than 90 degrees away from its facing are outvoted.
    Without one, disagreeing feet are settled by the more elongated foot."""
    if hint is not None:
        votes = [v for v in votes if v[0] @ hint > 0]
        if not votes:
            return hint
    elif len(votes) == 2 and votes[0][0] @ votes[1][0] < 0:
        votes = [max(votes, key=lambda v: v[1])]
    if not votes:
        return None
    f = np.sum([v[0] for v in votes], axis=0)
    n = np.linalg.norm(f)
    return f / n if n > 1e-9 else hint


def _torso_check(q: np.ndarray, pg: seg.PatchGraph, trunk: list[int], d_neck: float,
                 d_crotch: float, fwd: np.ndarray, p: Params) -> np.ndarray:
    """The feet's facing, or the torso's where they disagree by more than `torso_turn`.

    Feet turned out (a wide stance, a dance step) read the facing up to 90 degrees off; the
    torso between chest and belly is wider than deep, so the normal to its long horizontal axis
    is the facing too, less precise (shoulders and hips turn against each other in a walk)
    but never far off. Only a torso at least `torso_elongation` times as wide as deep is
    asked: CesiumMan's box torso (1.3-1.4) has no clear axis; MakeHuman's is 1.6-2.0."""
    span = d_crotch - d_neck
    nodes = [n for n in trunk if d_neck + 0.2 * span <= pg.dist[n] <= d_neck + 0.7 * span]
    pts = q[np.isin(pg.labels, nodes)][:, [0, 2]]
    if len(pts) < 20:
        return fwd
    c = pts - pts.mean(axis=0)
    w, v = np.linalg.eigh(c.T @ c)
    if np.sqrt(w[1] / max(w[0], 1e-12)) < p.torso_elongation:
        return fwd
    across = v[:, 1]
    torso = np.array([-across[1], 0.0, across[0]])
    torso = torso if torso @ fwd >= 0 else -torso
    return torso if torso @ fwd < np.cos(np.radians(p.torso_turn)) else fwd


def _neck_base(td: np.ndarray, radius: np.ndarray) -> float | None:
    """Geodesic depth of the base of the neck on the trunk: going down from the head's widest
    ring, the first depth where the trunk is 1.3 × as wide as the narrowest ring so far.
    `radius` is any width per trunk ring at geodesic depths `td` (mean radius, point count)."""
    # The head's widest ring: the first local maximum (over +-2 rings) from the top.
    cand = [k for k in range(len(td)) if 0.03 < td[k] < 0.3 and
            radius[k] >= radius[max(0, k - 2):k + 3].max()]
    if not cand:
        return None
    i = cand[0]
    # The narrowest ring *so far*, not over a fixed window: below the shoulders the chest,
    # once the arms have left it, can be narrower than the neck of a hunched body.
    rmin = radius[i]
    for k in range(i + 1, len(td)):
        if td[k] > td[i] + 0.45:
            return None
        if radius[k] < rmin:
            rmin = radius[k]
        elif radius[k] >= 1.3 * rmin:
            r0, r1 = radius[k - 1], radius[k]
            f = (1.3 * rmin - r0) / (r1 - r0) if r1 > r0 else 1.0
            return float(td[k - 1] + f * (td[k] - td[k - 1]))
    return None


def _sides(nodes: list[int], centroid: np.ndarray, centre: np.ndarray, left: np.ndarray,
           ) -> list[tuple[int, str]]:
    lat = [float((centroid[n] - centre) @ left) for n in nodes]
    if len(nodes) == 2:
        return [(nodes[int(np.argmax(lat))], "L"), (nodes[int(np.argmin(lat))], "R")]
    return [(n, "L" if v > 0 else "R") for n, v in zip(nodes, lat)]


@dataclass
class _Body:
    """What the readers of one frame's body parts share: its points and patches, the trunk
    (head .. Waist patches) with the neck's depth, the facing, and the joints, warnings and
    limbs found so far."""

    q: np.ndarray
    p: Params
    pg: seg.PatchGraph
    tree: _Tree
    trunk: list[int]
    d_sh: float
    fwd: np.ndarray
    out: np.ndarray
    warns: list[str]
    found: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.trunk_set = set(self.trunk)
        self.left = np.cross([0.0, 1.0, 0.0], self.fwd)


def initial_skeleton(q: np.ndarray, p: Params | None = None,
                     forward_hint: np.ndarray | None = None,
                     leg_length: float | None = None) -> FrameSkeleton:
    """Initial skeleton of one downsampled, normalised frame `q` (M×3).

    `forward_hint` (the previous frame's facing) keeps left and right the same from frame to
    frame. `leg_length` is the sequence's leg length so far (earlier frames' median); without
    it, this frame's own measurement is used."""
    p = p or Params()
    warns: list[str] = []
    g = seg.knn_graph(q, p.k, p.max_edge)
    root = _pick_root(q)
    dist = seg.geodesic(g, root)
    pg = seg.level_set_patches(q, g, dist, p.level_width, root)
    tree = _Tree(pg)
    feet, hands, waist_node = _extremities(pg, tree, p, warns)
    trunk = tree.path(waist_node)[::-1]          # head .. waist
    d_sh = _neck_depth(q, pg, trunk, p, warns)
    fwd, own = _frame_facing(q, pg, tree, feet, trunk, d_sh, waist_node, forward_hint, p,
                             warns)
    b = _Body(q, p, pg, tree, trunk, d_sh, fwd, template(fwd), warns)
    chains, looped = _head_and_shoulders(b, hands, dist)
    d_crotch = float(pg.dist[waist_node])
    pelvis = _spine(b, d_crotch)
    measured = _legs(b, feet, pelvis, d_crotch, leg_length)
    kd = cKDTree(q)
    _arms(b, hands, chains, looped, kd)
    _hang_unseen_arms(b)
    return FrameSkeleton(onto_body(q, kd, b.out, fwd, p.frame_depth), fwd, warns, b.found,
                         measured, own)


def _extremities(pg: seg.PatchGraph, tree: _Tree, p: Params, warns: list[str]
                 ) -> tuple[list[int], list[int], int]:
    """The feet and hands (the most persistent leaves; the two lowest are feet) and the
    Waist node, where the feet's paths meet."""
    ext = tree.extremities(4, p.min_persistence)
    if len(ext) < 4:
        warns.append(f"found {len(ext)} of 4 limbs (a limb missing or touching the body); "
                     "the missing ones are tracked from the frames that show them")
    leaves = [e[0] for e in ext]
    by_height = sorted(leaves, key=lambda n: pg.centroid[n, 1])
    feet = [n for n in by_height[:2] if pg.centroid[n, 1] < 0.25]
    hands = [n for n in leaves if n not in feet]

    # Trunk: head patch down to where the feet meet (the Waist branching node).
    if len(feet) == 2:
        pa, pb = tree.path(feet[0]), set(tree.path(feet[1]))
        waist_node = next(n for n in pa if n in pb)
    else:
        # One leg: the trunk ends where that leg leaves the lowest hand-free part.
        below = [n for n in range(len(pg.size)) if abs(pg.centroid[n, 1] - 0.47) < 0.03
                 and np.isfinite(tree.d[n])]
        waist_node = below[int(np.argmin(np.abs(pg.centroid[below, 0])))] if below else pg.root
        warns.append("the two legs were not both found: the Waist is placed by proportion")
    return feet, hands, waist_node


def _neck_depth(q: np.ndarray, pg: seg.PatchGraph, trunk: list[int], p: Params,
                warns: list[str]) -> float:
    """Geodesic depth of the neck's base on the trunk's chain of rings."""
    td = pg.dist[trunk]
    # Neck: below the head's widest ring, the trunk first widens past 1.3 × its narrowest
    # radius at the base of the neck; interpolated so the level-set width does not quantise it.
    radius = np.array([np.mean(np.linalg.norm(q[pg.labels == n] - pg.centroid[n], axis=1))
                       for n in trunk])
    d_sh = _neck_base(td, radius)
    if d_sh is None or d_sh > p.deep_neck:
        # A head bent forward cuts the neck's rings obliquely and they hardly narrow, so the
        # shoulders pass for the head; the rings' point counts (their areas) still dip at the
        # neck. Used when they find it clearly higher (a big head, CesiumMan's, is deep in
        # both).
        d_area = _neck_base(td, pg.size[trunk].astype(np.float64))
        if d_area is not None and (d_sh is None or d_area < d_sh - 0.05):
            d_sh = d_area
    if d_sh is None:
        d_sh = 0.2
        warns.append("no neck found on the trunk: head and shoulders placed by proportion")
    return d_sh


def _frame_facing(q: np.ndarray, pg: seg.PatchGraph, tree: _Tree, feet: list[int],
                  trunk: list[int], d_sh: float, waist_node: int,
                  forward_hint: np.ndarray | None, p: Params, warns: list[str]
                  ) -> tuple[np.ndarray, np.ndarray | None]:
    """The facing used for left and right (the feet's, held to the hint, checked against the
    torso) and the feet's own without the hint."""
    trunk_set = set(trunk)
    # Facing direction from the feet (toes point forward), for left/right.
    votes = [v for v in (_foot_direction(q, tree, f, trunk_set, p) for f in feet)
             if v is not None]
    fwd = _facing(votes, forward_hint)
    # The sequence's facing is judged from the frames' own feet (extract.py): only flat ones.
    own = _facing([v for v in votes if v[2] >= FLAT_FOOT], None)
    if fwd is not None:
        fwd = _torso_check(q, pg, trunk, d_sh, float(pg.dist[waist_node]), fwd, p)
    if fwd is None:
        fwd = np.array([0.0, 0.0, 1.0])
        warns.append("no foot direction and no previous frame: facing +z assumed")
    return fwd, own


def _head_and_shoulders(b: _Body, hands: list[int], dist: np.ndarray
                        ) -> tuple[dict, dict]:
    """Head, CShoulder and the L/R shoulders; also each hand's chain, and the loops of the
    hands that touch the head."""
    q, p, pg, tree, d_sh, out, left = b.q, b.p, b.pg, b.tree, b.d_sh, b.out, b.left
    tc, td = pg.centroid[b.trunk], pg.dist[b.trunk]
    trunk_set = b.trunk_set
    out[J["Head"]] = _chain_at(tc, td, p.head_frac * d_sh)
    out[J["CShoulder"]] = _chain_at(tc, td, d_sh + p.cshoulder_below_neck)

    # Arms whose hand touches the head (below); that hand's half of the arm lies as deep as
    # the shoulders, and is left out of the shoulder band.
    chains = {h: _limb_chain(tree, h, trunk_set) for h in hands}
    looped, on_head = {}, []
    for h in hands:
        loop = _head_loop(tree, h, trunk_set, chains[h], d_sh, p)
        if loop is not None:
            looped[h] = loop[0]
            on_head += loop[1]
    # L/R Shoulder: the CShoulder patch split in three across the body.
    sel = (dist >= d_sh - p.shoulder_band_above) & (dist <= d_sh + p.shoulder_band)
    sel &= ~np.isin(pg.labels, on_head)
    if sel.sum() >= 9:
        sp = q[sel]
        lat = (sp - out[J["CShoulder"]]) @ left
        order = np.argsort(lat)
        third = len(order) // 3
        cs = out[J["CShoulder"]]
        out[J["RShoulder"]] = cs + p.shoulder_spread * (sp[order[:third]].mean(axis=0) - cs)
        out[J["LShoulder"]] = cs + p.shoulder_spread * (sp[order[-third:]].mean(axis=0) - cs)
    else:
        b.warns.append("shoulder band too small: shoulders placed by proportion")
    return chains, looped


def _spine(b: _Body, d_crotch: float) -> np.ndarray:
    """Waist and Spine on the trunk above the crotch; the pelvis centre the hips are level
    with."""
    p, out, fwd, d_sh = b.p, b.out, b.fwd, b.d_sh
    tc, td = b.pg.centroid[b.trunk], b.pg.dist[b.trunk]
    out[J["Waist"]] = _chain_at(tc, td, d_crotch - p.waist_above_crotch)
    d_cs = d_sh + p.cshoulder_below_neck
    d_w = d_crotch - p.waist_above_crotch
    out[J["Spine"]] = _chain_at(tc, td, d_cs + p.spine_frac * (d_w - d_cs))
    # The hips are level with the trunk's centroid, not with the spine behind it.
    pelvis = out[J["Waist"]].copy()
    for name in ("Head", "CShoulder", "Spine", "Waist"):
        out[J[name]] -= fwd * p.trunk_back

    return pelvis


def _legs(b: _Body, feet: list[int], pelvis: np.ndarray, d_crotch: float,
          leg_length: float | None) -> float | None:
    """Hips, knees, ankles and feet of the legs found; the longer leg's geodesic when both
    are (None otherwise)."""
    q, p, pg, tree, out, fwd, left = b.q, b.p, b.pg, b.tree, b.out, b.fwd, b.left
    trunk_set = b.trunk_set
    # Legs: with two, the one further to the body's left is the left leg. The longer leg's
    # geodesic (a foot lifted or turned shortens the other) sets the shin's length.
    measured = max(float(pg.dist[f]) - d_crotch for f in feet) if len(feet) == 2 else None
    leg = leg_length if leg_length is not None else measured
    shin = p.shin * (float(np.clip(leg / p.leg_geodesic, 0.75, 1.25))
                     if leg and p.leg_geodesic > 0 else 1.0)
    for f, side in _sides(feet, pg.centroid, out[J["Waist"]], left):
        fp, fs, _ = _limb_chain(tree, f, trunk_set)
        # Hip: beside the Waist, as far out as the thigh's axis where it leaves the trunk.
        lat = (fp[-1] - pelvis) @ left
        hip = pelvis + left * lat
        hip[1] -= p.hip_below_waist
        # Ankle: a foot's length up the chain from the toes (arc length does not change when
        # the foot tilts, as a height above the toes would).
        s_ank = p.ankle_from_tip
        ankle = _chain_at(fp, fs, s_ank)
        foot = _end_centroid(q, tree, f, fp, fs, s_ank, p.toe_depth, p.foot_from_tip)
        s_knee = s_ank + shin
        # The rings' centroids cut a bent knee's corner on the inside, behind the joint.
        knee = _chain_at(fp, fs, s_knee) + fwd * p.knee_forward
        out[J[side + "Hip"]], out[J[side + "Knee"]] = hip, knee
        out[J[side + "Ankle"]], out[J[side + "Foot"]] = ankle, foot
        b.found.add(side + "Leg")
    return measured


def _arms(b: _Body, hands: list[int], chains: dict, looped: dict, kd: cKDTree) -> None:
    """Elbows, wrists and hands of the arms found; an arm is left or right by where it joins
    the trunk, not by where its hand is: hands cross the midline (arms folded, a hand on the
    other shoulder; the dance steps of 131_01 from 3.5 s: 10.95 -> 6.16 cm)."""
    joins = b.pg.centroid.copy()
    for h, (hp, _, _) in chains.items():
        joins[h] = looped[h][-1] if h in looped else hp[-1]
    for h, side in _sides(hands, joins, b.out[J["CShoulder"]], b.left):
        _arm(b, h, side, chains, looped, kd)


def _arm(b: _Body, h: int, side: str, chains: dict, looped: dict, kd: cKDTree) -> None:
    """One arm, from the hand `h`'s chain (or its loop round the head)."""
    p, pg, tree, out, fwd, d_sh = b.p, b.pg, b.tree, b.out, b.fwd, b.d_sh
    full_arm = p.upper_arm + p.forearm + p.wrist_from_tip
    hp, hs, _ = chains[h]
    path = tree.path(h)[: len(hp)]
    n_ok = _clean_chain(pg.size[path])
    hp, hs = hp[:n_ok], hs[:n_ok]
    shoulder = out[J[side + "Shoulder"]]
    s_elb = p.wrist_from_tip + p.forearm
    loop = None
    if h in looped:
        # From the hand to the shoulder, measured from the fingertips: the fingers lying
        # on the head are in the head's patches, the arm's own patches start at the knuckles.
        loop = np.vstack([looped[h], shoulder])
        arc = _arc(loop)
        if 0.6 * full_arm <= arc[-1] <= 1.6 * full_arm:
            hp, hs = loop, arc + p.hand_from_tip
        else:
            loop = None
    if loop is None and _cut_tip(pg.size[path[:n_ok]],
                                 hs[-1] + np.linalg.norm(hp[-1] - shoulder), p):
        # The hand lies on the body (a hand on the buttock, on the thigh), and the
        # geodesic reached it from there: the chain is the arm up from the wrist. The
        # hand carries on the forearm's line.
        hs = _arc(hp) + p.wrist_from_tip
        wrist = hp[0]
        elbow = _chain_at(hp, hs, s_elb)
        v = wrist - elbow
        hand = wrist + v / max(float(np.linalg.norm(v)), 1e-12) * (
            p.wrist_from_tip - p.hand_from_tip)
    else:
        wrist = _chain_at(hp, hs, p.wrist_from_tip)
        # The hand is rigid: its direction from the chain, its length fixed (the chain
        # bends differently through a thumb or through the fingers).
        v = _chain_at(hp, hs, p.hand_from_tip) - wrist
        nv = float(np.linalg.norm(v))
        hand = wrist + v / nv * (p.wrist_from_tip - p.hand_from_tip) if nv > 1e-9 else wrist
        elbow = _chain_at(hp, hs, s_elb)
        if loop is not None:
            # A bent arm's rings cut the elbow's corner, and arc lengths along them run
            # short: the elbow is the corner itself, the centroid between wrist and
            # shoulder farthest from the line between them.
            rel = hp - shoulder
            u = wrist - shoulder
            u = u / max(float(np.linalg.norm(u)), 1e-12)
            off = np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)
            elbow = hp[int(np.argmax(np.where(hs > p.wrist_from_tip, off, -1.0)))].copy()
    if hs[-1] < s_elb:
        # The forearm ran into the body before the elbow. A bent elbow held off the body
        # sticks out as a leaf of its own (the tree reaches it down the upper arm, the
        # hand through the body): the elbow is that leaf. Otherwise put it at arm's
        # length from shoulder and wrist, behind and below the line between them (an
        # elbow bends only one way, and an arm bent against the body hangs).
        k_wrist = int(np.searchsorted(hs, p.wrist_from_tip))
        elbow = _elbow_leaf(tree, path[:n_ok], k_wrist, shoulder, wrist,
                            d_sh + p.shoulder_band, p)
        if elbow is None:
            elbow = _two_bone(shoulder, wrist, p.upper_arm, p.forearm,
                              shoulder - fwd - np.array([0.0, 1.0, 0.0]))
    # An arm whose hand lies on the body has no leaf of its own; the branch found instead
    # (an elbow, a fold) gives joints off the body or a wrist out of reach of the shoulder.
    reach = np.linalg.norm(wrist - shoulder)
    off_hand = float(np.max(kd.query(np.stack([hand, wrist]))[0]))
    off_elbow = float(kd.query(elbow)[0])
    if max(off_hand, off_elbow) > p.max_off_surface or \
            reach > 1.15 * (p.upper_arm + p.forearm):
        b.warns.append(f"{side} arm not found clearly (on the body?): tracked from the "
                       "frames that show it")
        return
    out[J[side + "Hand"]], out[J[side + "Wrist"]], out[J[side + "Elbow"]] = hand, wrist, elbow
    b.found.add(side + "Arm")


def _hang_unseen_arms(b: _Body) -> None:
    """An arm not seen lies on the body. Until the frames around it say where (tracking), it
    hangs straight down from its shoulder at the model's bone lengths: the template's arm,
    a fixed standing pose, is 0.06-0.1 longer and ignores where the shoulder is."""
    hang = np.cumsum([b.p.upper_arm, b.p.forearm, b.p.wrist_from_tip - b.p.hand_from_tip])
    for side in ("L", "R"):
        if side + "Arm" not in b.found:
            for name, r in zip(("Elbow", "Wrist", "Hand"), hang):
                b.out[J[side + name]] = b.out[J[side + "Shoulder"]] - np.array([0.0, r, 0.0])
