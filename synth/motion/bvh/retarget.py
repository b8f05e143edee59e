"""Retarget BVH frames to the SMPL-24 skeleton, for any rest pose of the rig.

The rig's own forward kinematics gives every joint's position and rotation per
frame; nothing assumes its zero-rotation pose is a T-pose. Each mapped SMPL joint
gets the global rotation that lays its rest segment(s) (``segments``) along the
captured ones:

* one segment (limbs, neck, head, hands, feet): the rig joint's rotation carried
  onto SMPL by a constant calibration, so the segment's twist is the rig's, then
  swung by the smallest rotation that lays it exactly along the captured segment;
* the pelvis (hips and spine) and spine3 (neck and shoulders): exactly along the
  spine, turned about it by the captured left-right line (TRIAD);
* unmapped SMPL joints follow their parent rigidly.

Limbs align the SMPL bone directions themselves, so knee, elbow and hip angles follow
the capture. The torso (pelvis, spine, neck, head, collars) differs between
skeletons in where its joints sit rather than in posture (the open body's spine1 sits
26 degrees behind its pelvis, CMU's 5), so when the rig's rest pose stands upright
the torso transfers the rig's posture instead: its rest segments stand for SMPL's,
and the rig's rest pose gives SMPL's rest torso. A rig that does not stand upright at
rest (bones along x) aligns the torso's SMPL bone directions like the limbs.
Knees and elbows then bend about SMPL's hinge axes (``calibrate_twist``).
"""
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from smpl_layer import SMPL_JOINTS
from smpl_layer.rotations import matrix_to_axis_angle, normalize, rotation_about, rotation_between

from .axes import detect_axes, metres_per_unit, world_basis
from .kinematics import chain, end_site_positions, local_transforms, rest_positions, rest_translations
from .reader import Bvh
from .rotmath import angle_about, conjugate, triad, wahba
from .segments import CHILDREN, PARENTS, UP, JointPlan, plan
from .skeletons import SkeletonMap

TORSO = (0, 3, 6, 9, 12, 15, 13, 14)  # pelvis, spine1-3, neck, head, collars
UPRIGHT_DEG = 30.0  # a rest torso within this of vertical, hips within this of level: posture transfer
# (thigh or upper arm, knee or elbow, SMPL's flexion axis at rest: shins fold back, forearms forward)
HINGES = ((1, 4, (1.0, 0.0, 0.0)), (2, 5, (1.0, 0.0, 0.0)), (16, 18, (0.0, -1.0, 0.0)), (17, 19, (0.0, 1.0, 0.0)))
HINGE_MIN_DEG = 20.0   # bends that show the axis
HINGE_MIN_FRAMES = 5
CHAIN_DEG = 30.0       # segments within this of the limb's axis turn with it (forearm, hand)


@lru_cache(maxsize=1)
def open_rest_joints() -> np.ndarray:
    """(24, 3) rest joints of the shipped open body (mean shape), metres, y up, facing +z."""
    from smpl_layer import BodyModel
    return BodyModel.load("open").rest_joints(np.zeros((1, 0)))[0]


@dataclass
class Retargeted:
    pose: np.ndarray    # (N, 72) float64 axis-angle, y-up world root orientation first
    trans: np.ndarray   # (N, 3) float64 metres
    units: float        # metres per BVH unit used
    up: str             # the file's up and facing axes used
    forward: str
    posture: bool       # the torso transferred the rig's upright rest posture
    twist: dict         # SMPL joint -> constant twist (degrees) ``calibrate_twist`` applied


@dataclass
class Calibrated:
    """What the solve aligns for one SMPL joint (``calibrate``)."""
    rig: int
    points: list                # rig points of its segments
    u: np.ndarray               # (K, 3) rest directions standing for them
    lateral: tuple = None       # (centre, left, right) pair indices and the (3,) rest left-right vector
    Q: np.ndarray = None        # (3, 3) one segment: SMPL rest frame -> rig rest frame


def rest_alignment(plans: List[JointPlan], rest_w: np.ndarray) -> Optional[np.ndarray]:
    """Heading rotation C (3, 3) from the SMPL rest body to the rig's, when the rig stands upright at rest.

    rest_w (J + E, 3) rig rest points in the y-up world. None when the rest torso
    leans more than UPRIGHT_DEG or the hips (or shoulders) are not level within it.
    """
    rig = {jp.smpl: jp.rig for jp in plans if jp.rig >= 0}
    top = next((rig[s] for s in (12, 9, 15, 6) if s in rig), None)
    sides = next(((rig[a], rig[b]) for a, b in ((1, 2), (16, 17)) if a in rig and b in rig), None)
    if top is None or sides is None:
        return None
    torso, ok = normalize(rest_w[top] - rest_w[rig[0]])
    lateral, ok2 = normalize(rest_w[sides[0]] - rest_w[sides[1]])
    cos = np.cos(np.radians(UPRIGHT_DEG))
    if not (ok and ok2) or torso[1] < cos or abs(lateral[1]) > np.sin(np.radians(UPRIGHT_DEG)):
        return None
    return rotation_about(UP, angle_about(UP, np.array([1.0, 0.0, 0.0]), lateral))


def _lateral(pairs):
    """(centre, left, right) indices of a pelvis- or chest-like set of pairs, else None."""
    sides = [SMPL_JOINTS[p.smpl][:2] for p in pairs]
    if len(pairs) == 3 and sides.count("L_") == 1 and sides.count("R_") == 1:
        left, right = sides.index("L_"), sides.index("R_")
        return 3 - left - right, left, right
    return None


def calibrate(plans: List[JointPlan], rest: np.ndarray, rest_w: np.ndarray,
              C: Optional[np.ndarray]) -> List[Optional[Calibrated]]:
    """Per SMPL joint: the rest directions to align with the captured segments (``Calibrated`` or None).

    rest (24, 3) SMPL rest joints; rest_w (J + E, 3) rig rest points in the y-up world;
    C (3, 3) from ``rest_alignment`` or None.

    Segment mode: SMPL's rest directions, and for one segment the calibration Q =
    (smallest rotation from SMPL's rest direction, turned by C, to the rig's) C.
    Posture mode (torso joints, C given): the rig's rest directions seen from the SMPL
    body (C^T v) and Q = C, so the rig's rest pose maps to SMPL's rest torso.
    """
    heading = np.eye(3) if C is None else C
    out = []
    for jp in plans:
        if not jp.pairs:
            out.append(None)
            continue
        pts = [p.point for p in jp.pairs]
        v = np.stack([normalize(rest_w[p] - rest_w[jp.rig])[0] for p in pts])
        lat = _lateral(jp.pairs)
        if C is not None and jp.smpl in TORSO:
            u = v @ C  # rows C^T v
            side = None if lat is None else (rest_w[pts[lat[1]]] - rest_w[pts[lat[2]]]) @ C
            Q = C
        else:
            u = np.stack([p.u for p in jp.pairs])
            side = None if lat is None else rest[jp.pairs[lat[1]].smpl] - rest[jp.pairs[lat[2]].smpl]
            Q = rotation_between(heading @ u[0], v[0]) @ heading
        out.append(Calibrated(jp.rig, pts, u, None if lat is None else (lat, side), Q))
    return out


def solve_rotations(cal: List[Optional[Calibrated]], G: Callable[[int], np.ndarray], P: np.ndarray) -> np.ndarray:
    """Global SMPL rotations (N, 24, 3, 3).

    cal: ``calibrate``'s list; G(j) -> (N, 3, 3) rig joint j's global rotation and
    P (J + E, N, 3) the rig's points, both in the y-up world.
    """
    N = P.shape[1]
    R = [None] * 24
    for s, c in enumerate(cal):
        if c is None:  # unmapped, or nothing below it in the rig to point along
            R[s] = R[PARENTS[s]] if s > 0 else np.broadcast_to(np.eye(3), (N, 3, 3))
            continue
        d, ok = normalize(np.stack([P[p] - P[c.rig] for p in c.points], axis=1))
        d = np.where(ok[..., None], d, c.u)  # a segment of zero length in some frame: no information
        if len(c.points) == 1:
            ref = (G(c.rig).reshape(-1, 3) @ c.Q).reshape(N, 3, 3)
            cur = ref @ c.u[0]
            R[s] = rotation_between(cur, np.where(ok[:, :1], d[:, 0], cur)) @ ref
        elif c.lateral is not None:  # along the spine exactly, turned about it by the left-right line
            (centre, left, right), side = c.lateral
            R[s] = triad(c.u[centre], side, d[:, centre], P[c.points[left]] - P[c.points[right]])
        else:
            R[s] = wahba(c.u, d)
    return np.stack(R, axis=1)


def twist_of(L: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Twist angles (N,) of local rotations L (N, 3, 3) about unit axis u: L = swing @ twist(u)."""
    aa = matrix_to_axis_angle(L)
    theta = np.linalg.norm(aa, axis=-1)
    along = np.where(theta > 0, (aa @ u) / np.where(theta > 0, theta, 1.0), 0.0)
    return 2.0 * np.arctan2(np.sin(0.5 * theta) * along, np.cos(0.5 * theta))


def _turn(R, plans, j, angle):
    """Turn SMPL joint j (and the unmapped joints hanging on it) about its own segment, in place."""
    R[:, j] = R[:, j] @ rotation_about(plans[j].pairs[0].u, angle)
    for f in _rigid_followers(j, plans):
        R[:, f] = R[:, j]


def hinge_twists(R: np.ndarray, plans: List[JointPlan], limb: int, hinge: int,
                 axis: Sequence[float]) -> Optional[Tuple[float, float]]:
    """(twist above, twist below) radians that make knee or elbow ``hinge`` bend about SMPL's ``axis``, or None.

    R (N, 24, 3, 3) global SMPL rotations; axis (3,).

    A hinge is L = A Rx(theta) B with constant twists A above and B below; between the
    clip's least bent frame r and a frame t bent more, L_t L_r^T turns about A's image of
    the axis (seen from the limb above) and L_r^T L_t about B's (seen from below). Their
    mean axes give the two twists about the bones. None when fewer than HINGE_MIN_FRAMES
    frames bend HINGE_MIN_DEG more than the least bent one.
    """
    u, v, h = plans[limb].pairs[0].u, plans[hinge].pairs[0].u, np.asarray(axis)
    bend = np.arccos(np.clip(np.sum((R[:, limb] @ u) * (R[:, hinge] @ v), axis=-1), -1.0, 1.0))
    r = int(np.argmin(bend))
    sel = bend - bend[r] > np.radians(HINGE_MIN_DEG)
    if sel.sum() < HINGE_MIN_FRAMES:
        return None
    L = np.swapaxes(R[:, limb], -1, -2) @ R[:, hinge]
    above = matrix_to_axis_angle(L[sel] @ L[r].T).sum(axis=0)
    below = matrix_to_axis_angle(L[r].T @ L[sel]).sum(axis=0)
    return angle_about(u, h, above), angle_about(v, h, below)


def calibrate_twist(R: np.ndarray, plans: List[JointPlan], trust_rig: bool) -> Dict[str, float]:
    """Constant twists per clip (in place on R (N, 24, 3, 3), global) where the rig's own zero twist cannot be SMPL's.

    Knees and elbows always become SMPL's hinges (``hinge_twists``): a rig's zero twist of
    a limb need not be SMPL's (the CMU rigs' upper arms and forearms are 30 degrees off).
    With ``trust_rig`` (an upright rest pose) the rest keep the rig's twist, and the
    segments running on along a forearm (the hand) turn with it. Otherwise (a rest pose
    that says nothing about twist, like bones along x) every other one-segment joint
    gets the constant twist that makes its mean twist over the clip, relative to its
    parent, zero. Joints do not move. Returns {SMPL joint: twist applied, degrees}.
    """
    done = {}
    hinges = {limb: (hinge, axis) for limb, hinge, axis in HINGES
              if len(plans[limb].pairs) == 1 and len(plans[hinge].pairs) == 1}
    fixed = set()
    for s in range(1, 24):  # parents first: each twist is measured against a settled parent
        if s in fixed or len(plans[s].pairs) != 1:
            continue
        if s in hinges:
            phi = hinge_twists(R, plans, s, *hinges[s])
            if phi is not None:
                below = _twist_chain(hinges[s][0], plans) if trust_rig else [hinges[s][0]]
                for j, angle in [(s, phi[0])] + [(j, phi[1]) for j in below]:
                    _turn(R, plans, j, angle)
                    done[SMPL_JOINTS[j]] = float(np.degrees(angle))
                    fixed.add(j)
                continue
        if trust_rig:
            continue
        parent = PARENTS[s]
        tau = twist_of(np.swapaxes(R[:, parent], -1, -2) @ R[:, s], plans[s].pairs[0].u)
        mean = float(np.arctan2(np.sin(tau).mean(), np.cos(tau).mean()))
        _turn(R, plans, s, -mean)
        done[SMPL_JOINTS[s]] = float(np.degrees(-mean))
    return done


def _twist_chain(start, plans):
    """``start`` and the one-segment joints below it whose segments run on along its own (forearm, hand)."""
    out, j, u = [start], start, plans[start].pairs[0].u
    while True:
        nxt = [c for c in CHILDREN[j] if len(plans[c].pairs) == 1]
        if len(nxt) != 1 or np.dot(plans[nxt[0]].pairs[0].u, u) < np.cos(np.radians(CHAIN_DEG)):
            return out
        j = nxt[0]
        out.append(j)


def _rigid_followers(s, plans):
    """Unmapped SMPL joints hanging rigidly on s."""
    out = []
    for c in CHILDREN[s]:
        if not plans[c].pairs:
            out += [c] + _rigid_followers(c, plans)
    return out


def retarget(bvh: Bvh, smap: SkeletonMap, rows: Optional[np.ndarray] = None,
             rest: Optional[np.ndarray] = None) -> Retargeted:
    """BVH frames ``rows`` (default all) -> ``Retargeted`` SMPL-24 pose and translation.

    smap: a ``skeletons.SkeletonMap`` checked against the file (``skeletons.resolve``);
    rest: (24, 3) SMPL rest joints, metres, y up, facing +z (default: the open body's).
    """
    rest = open_rest_joints() if rest is None else np.asarray(rest, np.float64)
    pos, glob = chain(bvh.parents, *local_transforms(bvh, rows))  # joint-major (J, N, ...)
    points = np.concatenate([pos, end_site_positions(bvh, pos, glob)], axis=0)
    rest_j = rest_positions(bvh)
    rest_pts = np.concatenate([rest_j, rest_j[bvh.end_parents] + bvh.end_offsets], axis=0)
    plans = plan(bvh, smap.joints, rest, rest_pts)
    mapped = {jp.smpl: jp.rig for jp in plans if jp.rig >= 0}
    up, fwd = smap.up, smap.forward
    if up is None or fwd is None:
        up, detected = detect_axes(bvh.path, pos, mapped, up)
        fwd = fwd or detected
    M = world_basis(up, fwd)
    units = smap.units
    if units is None:
        units = metres_per_unit(bvh, smap.joints, rest, rest_translations(bvh))
    rest_w = rest_pts @ M.T
    C = rest_alignment(plans, rest_w)
    R = solve_rotations(calibrate(plans, rest, rest_w, C), lambda j: conjugate(M, glob[j]), points @ (M.T * units))
    twist = calibrate_twist(R, plans, trust_rig=C is not None)
    local = np.concatenate([R[:, :1], np.swapaxes(R[:, PARENTS[1:]], -1, -2) @ R[:, 1:]], axis=1)
    pose = matrix_to_axis_angle(local).reshape(len(R), 72)
    trans = pos[mapped[0]] @ (M.T * units) - rest[0]
    return Retargeted(pose, trans, float(units), up, fwd, C is not None, twist)
