"""Which rig points define each SMPL joint's segments: the plan of a retargeting, per rig.

A segment runs from an SMPL joint's rig joint to the rig joint of its nearest mapped
SMPL descendant. Where that rig joint sits on the same point (CMU's collars start at
the chest), the next mapped joint down is used instead, and where there is none
(SMPL's hand on CMU's finger base), the rig point farthest below it (a joint or an
End Site). SMPL leaves (head, toes, hands) point along the rig's farthest point
below their joint, which stands for up, forward and the forearm continued in the
upright SMPL rest body.
"""
from dataclasses import dataclass
from typing import Dict, List

import numpy as np

from smpl_layer import SMPL_JOINTS, SMPL_PARENTS
from smpl_layer.rotations import normalize

from .reader import Bvh, BvhError

PARENTS = np.array(SMPL_PARENTS)
CHILDREN = [[c for c in range(24) if SMPL_PARENTS[c] == j] for j in range(24)]
UP, FORWARD = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
LEAF_DIRECTIONS = {"head": UP, "L_foot": FORWARD, "R_foot": FORWARD}  # others: their parent bone continued


@dataclass
class Pair:
    u: np.ndarray   # (3,) SMPL rest direction of the segment
    point: int      # rig point it follows: a joint, or J + e for End Site e
    smpl: int       # the SMPL joint at its far end (or the leaf it stands for)


@dataclass
class JointPlan:
    smpl: int
    rig: int            # rig joint index, -1 when unmapped
    pairs: List[Pair]   # empty: the joint follows its parent rigidly


def rig_descendants(bvh: Bvh) -> List[List[int]]:
    """Per joint: its descendant points (joints, and End Sites as J + e)."""
    J = len(bvh.names)
    below = [[] for _ in range(J)]
    for e, p in enumerate(bvh.end_parents):
        below[p].append(J + e)
    for j in range(J - 1, 0, -1):  # children come after their parents in file order
        p = bvh.parents[j]
        if p >= 0:
            below[p] += [j] + below[j]
    return below


def mapped_frontier(c: int, mapped: Dict[int, int]) -> List[int]:
    """The nearest mapped SMPL joints in the subtree of SMPL joint c (c itself when mapped)."""
    if c in mapped:
        return [c]
    return [m for k in CHILDREN[c] for m in mapped_frontier(k, mapped)]


def leaf_direction(s: int, rest: np.ndarray) -> np.ndarray:
    """Unit direction (3,) of SMPL leaf joint s's segment: a fixed one, else from rest (24, 3) parent to s."""
    return LEAF_DIRECTIONS.get(SMPL_JOINTS[s], normalize(rest[s] - rest[PARENTS[s]])[0])


def plan(bvh: Bvh, joint_map: Dict[str, str], rest: np.ndarray, rest_points: np.ndarray) -> List[JointPlan]:
    """[JointPlan] * 24 for a file. rest (24, 3) SMPL rest joints; rest_points (J + E, 3) of the rig."""
    idx = {n: i for i, n in enumerate(bvh.names)}
    mapped = {SMPL_JOINTS.index(s): idx[b] for s, b in joint_map.items()}
    below = rig_descendants(bvh)
    check_ancestry(bvh, mapped, below)
    eps = 1e-6 * max(1.0, float(np.abs(rest_points).max()))

    def dist(a, b):
        return float(np.linalg.norm(rest_points[a] - rest_points[b]))

    def tip(rig_joint, origin):
        far = [p for p in below[rig_joint] if dist(p, origin) > eps]
        return max(far, key=lambda p: dist(p, origin)) if far else None

    plans = []
    for s in range(24):
        if s not in mapped:
            plans.append(JointPlan(s, -1, []))
            continue
        b = mapped[s]
        pairs = []
        todo = [m for c in CHILDREN[s] for m in mapped_frontier(c, mapped)]
        while todo:
            m = todo.pop(0)
            if dist(mapped[m], b) > eps:
                pairs.append(Pair(normalize(rest[m] - rest[s])[0], mapped[m], m))
                continue
            deeper = [k for c in CHILDREN[m] for k in mapped_frontier(c, mapped)]
            if deeper:  # the rig joint sits on this one: look further down
                todo += deeper
            elif tip(mapped[m], b) is not None:
                pairs.append(Pair(leaf_direction(m, rest), tip(mapped[m], b), m))
        if not pairs and tip(b, b) is not None:
            if not CHILDREN[s]:
                pairs.append(Pair(leaf_direction(s, rest), tip(b, b), s))
            elif len(CHILDREN[s]) == 1:  # SMPL's child unmapped (a rig without toes): along the subtree
                c = CHILDREN[s][0]
                pairs.append(Pair(normalize(rest[c] - rest[s])[0], tip(b, b), c))
        plans.append(JointPlan(s, b, pairs))
    return plans


def check_ancestry(bvh: Bvh, mapped: Dict[int, int], below: List[List[int]]) -> None:
    """Mapped SMPL joints must keep their order in the rig's hierarchy, one rig joint each."""
    rig = list(mapped.values())
    dup = [r for r in rig if rig.count(r) > 1]
    if dup:
        raise BvhError(f"{bvh.path}: skeleton map puts two SMPL joints on {bvh.names[dup[0]]!r}")
    for s, b in mapped.items():
        a = PARENTS[s]
        while a >= 0 and a not in mapped:
            a = PARENTS[a]
        if a >= 0 and b not in below[mapped[a]]:
            raise BvhError(f"{bvh.path}: skeleton map puts SMPL {SMPL_JOINTS[s]!r} on {bvh.names[b]!r}, which is "
                           f"not below {bvh.names[mapped[a]]!r} (SMPL {SMPL_JOINTS[a]!r}) in the file's hierarchy")
