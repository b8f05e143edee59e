"""Test-side BVH tools, independent of ``synth.motion.bvh``: a writer, a reference reader with forward
kinematics (Euler angles through scipy), rigs built from the SMPL skeleton and a plausible SMPL motion.

Rigs: ``tpose_rig`` is the SMPL skeleton itself (upright rest pose) under other joint names;
``along_x_rig`` is the same body with every bone along its joint's local x axis (zero-rotation
pose: a straight line), branches through zero-length socket joints and a random twist per
joint, as rigs exported with baked joint orients are.
"""
import os
from dataclasses import dataclass, field
from typing import Dict, List

import numpy as np
from scipy.spatial.transform import Rotation

from smpl_layer import SMPL_JOINTS, SMPL_PARENTS

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
CMU_CLIP = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "cmu_02_01_walk.bvh")


@dataclass
class Rig:
    names: List[str]
    parents: List[int]
    offsets: np.ndarray                      # (J, 3) written OFFSETs
    orders: List[str]                        # rotation channel order per joint, e.g. "ZXY"
    positions: List[bool]                    # joint has position channels (6 channels)
    end_sites: Dict[int, np.ndarray] = field(default_factory=dict)
    bones: np.ndarray = None                 # (J, 3) true local translations (what 6-channel joints write)


def write_bvh(path, rig, local_rot, root_pos, frame_time=1 / 30, newline="\n", tpose_frame=False):
    """Write frames of local rotations (N, J, 3, 3) and root positions (N, 3); returns the path.

    Position channels go in the order Z, X, Y (not the usual X, Y, Z) to test that the
    reader follows the CHANNELS line. ``tpose_frame``: prepend a cgspeed-style T-pose frame.
    """
    N, J = local_rot.shape[:2]
    bones = rig.offsets if rig.bones is None else rig.bones

    def dfs(j):
        return [j] + [k for c in range(J) if rig.parents[c] == j for k in dfs(c)]

    cols = []
    for j in dfs(0):  # the file's (hierarchy) order
        if rig.positions[j]:
            p = root_pos if rig.parents[j] < 0 else np.broadcast_to(bones[j], (N, 3))
            cols.append(p[:, [2, 0, 1]])
        e = Rotation.from_matrix(local_rot[:, j].reshape(-1, 3, 3)).as_euler(rig.orders[j], degrees=True)
        cols.append(e)
    motion = np.concatenate(cols, axis=1)
    if tpose_frame:
        t = np.zeros((1, motion.shape[1]))
        t[0, :3] = motion[0, :3]
        t[0, 9] = -21.0  # whole degrees, as the converter's leg straightening
        motion = np.concatenate([t, motion])
    lines = ["HIERARCHY"]

    def joint(j, depth):
        pad = "  " * depth
        kw = "ROOT" if rig.parents[j] < 0 else "JOINT"
        lines.append(f"{pad}{kw} {rig.names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in rig.offsets[j])}")
        ch = (["Zposition", "Xposition", "Yposition"] if rig.positions[j] else []) + \
             [f"{a}rotation" for a in rig.orders[j]]
        lines.append(f"{pad}  CHANNELS {len(ch)} {' '.join(ch)}")
        for c in range(J):
            if rig.parents[c] == j:
                joint(c, depth + 1)
        if j in rig.end_sites:
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {' '.join(f'{v:.6f}' for v in rig.end_sites[j])}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(0, 0)
    lines += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time:.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    with open(path, "w", newline="") as f:
        f.write(newline.join(lines) + newline)
    return path


# ---- reference reader and forward kinematics ----------------------------------------

def reference_fk(path):
    """(names, positions (N, J, 3)) of a BVH file: its own parse and FK, G_j = G_p T(t_j) R_j."""
    text = open(path).read().split()
    names, parents, offsets, channels, stack = [], [], [], [], []
    i = 0
    while text[i] != "MOTION":
        t = text[i]
        if t in ("ROOT", "JOINT"):
            names.append(text[i + 1])
            parents.append(stack[-1] if stack else -1)
            stack.append(len(names) - 1)
            i += 2
        elif t == "End":
            stack.append(None)
            i += 2
        elif t == "OFFSET":
            if stack[-1] is not None:
                offsets.append([float(x) for x in text[i + 1:i + 4]])
            i += 4
        elif t == "CHANNELS":
            n = int(text[i + 1])
            channels.append(text[i + 2:i + 2 + n])
            i += 2 + n
        elif t == "}":
            stack.pop()
            i += 1
        else:
            i += 1
    n = int(text[i + 2])
    width = sum(len(c) for c in channels)
    data = np.array(text[i + 6:i + 6 + n * width], np.float64).reshape(n, width)
    pos = np.zeros((n, len(names), 3))
    glob = [None] * len(names)
    c = 0
    for j, ch in enumerate(channels):
        t = np.tile(np.array(offsets[j]), (n, 1))
        rots = ""
        angles = []
        for k, name in enumerate(ch):
            if name.endswith("position"):
                t[:, "XYZ".index(name[0])] = data[:, c + k]
            else:
                rots += name[0]
                angles.append(data[:, c + k])
        if rots:
            R = Rotation.from_euler(rots, np.stack(angles, 1), degrees=True).as_matrix()
        else:
            R = np.tile(np.eye(3), (n, 1, 1))
        c += len(ch)
        p = parents[j]
        if p < 0:
            pos[:, j], glob[j] = t, R
        else:
            pos[:, j] = pos[:, p] + np.einsum("nab,nb->na", glob[p], t)
            glob[j] = glob[p] @ R
    return names, pos


# ---- SMPL-skeleton rigs and motion -------------------------------------------------------

RIG_NAMES = {  # a game-rig naming, nothing like CMU's
    "pelvis": "Root_M", "L_hip": "Hip_L", "R_hip": "Hip_R", "spine1": "Spine1_M", "L_knee": "Knee_L",
    "R_knee": "Knee_R", "spine2": "Spine2_M", "L_ankle": "Ankle_L", "R_ankle": "Ankle_R", "spine3": "Chest_M",
    "L_foot": "Toes_L", "R_foot": "Toes_R", "neck": "Neck_M", "L_collar": "Scapula_L", "R_collar": "Scapula_R",
    "head": "Head_M", "L_shoulder": "Shoulder_L", "R_shoulder": "Shoulder_R", "L_elbow": "Elbow_L",
    "R_elbow": "Elbow_R", "L_wrist": "Wrist_L", "R_wrist": "Wrist_R", "L_hand": "Fingers_L", "R_hand": "Fingers_R",
}


def leaf_tips(rest):
    """End Site offsets (metres, y up) of the SMPL leaves: head up, toes forward, hands along the forearm."""
    def along(a, b, n):
        d = rest[b] - rest[a]
        return tuple(n * d / np.linalg.norm(d))
    return {"head": (0.0, 0.15, 0.0), "L_foot": (0.0, 0.0, 0.06), "R_foot": (0.0, 0.0, 0.06),
            "L_hand": along(20, 22, 0.08), "R_hand": along(21, 23, 0.08)}


def yaml_map(path, names, units="auto", up=None, forward=None, leave_out=()):
    lines = ["name: test-rig", f"units: {units}", "joints:"]
    lines += [f"  {s}: {names[s]}" for s in SMPL_JOINTS if s not in leave_out]
    if up:
        lines.append(f"up: {up}")
    if forward:
        lines.append(f"forward: {forward}")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return path


def smpl_motion(n, seed=0):
    """Plausible SMPL local rotations (n, 24, 3, 3), root heading within +-35 deg, and root path (n, 3) m.

    Smooth random rotations per joint; knees bend about x and elbows about -+y only (hinges,
    as in the body), 0-110 degrees.
    """
    g = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    amp = np.radians(np.array([8, 35, 35, 15, 0, 0, 10, 20, 20, 10, 10, 10, 15, 10, 10, 20, 45, 45, 0, 0,
                               30, 30, 10, 10], np.float64))
    rv = np.zeros((n, 24, 3))
    for j in range(24):
        f = g.uniform(0.2, 1.0, 3)
        ph = g.uniform(0, 2 * np.pi, 3)
        rv[:, j] = amp[j] * np.sin(2 * np.pi * f * t[:, None] + ph) * g.uniform(0.5, 1.0, 3)
    for j, axis, sign in ((4, 0, 1), (5, 0, 1), (18, 1, -1), (19, 1, 1)):
        bend = np.radians(55 + 55 * np.sin(2 * np.pi * g.uniform(0.2, 0.7) * t + g.uniform(0, 6)))
        rv[:, j] = 0.0
        rv[:, j, axis] = sign * bend
    rv[:, 0] = 0.0
    rv[:, 0, 1] = np.radians(35) * np.sin(2 * np.pi * 0.1 * t)
    rv[:, 0, 0] = np.radians(10) * np.sin(2 * np.pi * 0.3 * t)
    R = Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(n, 24, 3, 3)
    trans = np.stack([0.5 * np.sin(0.3 * t), 0.02 * np.sin(3 * t), 0.8 * t], 1)
    return R, trans


def smpl_globals(local):
    G = [local[:, 0]]
    for j in range(1, 24):
        G.append(G[SMPL_PARENTS[j]] @ local[:, j])
    return np.stack(G, 1)


def tpose_rig(rest, scale, seed=0, six_channel=(), world=np.eye(3)):
    """The SMPL skeleton (rest joints (24, 3) metres) as a rig in units of 1/scale m, axes ``world``.

    Joints in ``six_channel`` carry position channels and a zero OFFSET.
    """
    g = np.random.default_rng(seed)
    off = np.zeros((24, 3))
    for j in range(1, 24):
        off[j] = world @ (rest[j] - rest[SMPL_PARENTS[j]]) / scale
    six = [SMPL_JOINTS[j] in six_channel or j == 0 for j in range(24)]
    written = np.where(np.array(six)[:, None] & (np.arange(24) > 0)[:, None], 0.0, off)
    ends = {SMPL_JOINTS.index(s): world @ np.array(v) / scale for s, v in leaf_tips(rest).items()}
    return Rig([RIG_NAMES[s] for s in SMPL_JOINTS], list(SMPL_PARENTS), written,
               [ORDERS[k] for k in g.integers(0, 6, 24)], six, ends, off)


def tpose_frames(local, trans, rest, scale, world=np.eye(3)):
    """Rig local rotations and root positions of the tpose rig for an SMPL motion."""
    rot = world @ local @ world.T
    root = (trans + rest[0]) @ world.T / scale
    return rot, root


def along_x_rig(rest, scale, local, trans, seed=0):
    """A bones-along-x rig of the SMPL body and its frames: (rig, local rotations, root positions, smpl map).

    Per SMPL joint j a joint J_j, and per SMPL child c a zero-length socket S_c under J_j whose
    x axis points at c; J_c sits at (bone length, 0, 0) in S_c. Globals: G(J_j) = R_j B_j with a
    random twist B_j, G(S_c) = R_j A_c with A_c x = the rest bone direction (and a random twist).
    """
    g = np.random.default_rng(seed)

    def aim(d):
        d = d / np.linalg.norm(d)
        r, _ = Rotation.align_vectors([d], [[1.0, 0.0, 0.0]])
        return r.as_matrix() @ Rotation.from_rotvec([g.uniform(-np.pi, np.pi), 0, 0]).as_matrix()

    names, parents, offsets, binds, of = [], [], [], [], {}
    ends, tips = {}, leaf_tips(rest)
    G_smpl = smpl_globals(local)
    for j in range(24):
        p = SMPL_PARENTS[j]
        if p >= 0:  # socket under the parent's joint
            names.append(f"S_{RIG_NAMES[SMPL_JOINTS[j]]}")
            parents.append(of[p])
            offsets.append(np.zeros(3))
            binds.append((p, aim(rest[j] - rest[p])))
            sock = len(names) - 1
        names.append(RIG_NAMES[SMPL_JOINTS[j]])
        parents.append(-1 if p < 0 else sock)
        offsets.append(np.zeros(3) if p < 0 else np.array([np.linalg.norm(rest[j] - rest[p]) / scale, 0, 0]))
        kids = [c for c in range(24) if SMPL_PARENTS[c] == j]
        d = rest[kids[0]] - rest[j] if kids else np.array(tips[SMPL_JOINTS[j]])
        B = aim(d)
        binds.append((j, B))
        of[j] = len(names) - 1
        if not kids:
            ends[of[j]] = np.array([np.linalg.norm(tips[SMPL_JOINTS[j]]) / scale, 0, 0])
    Gr = np.stack([G_smpl[:, s] @ B for s, B in binds], 1)  # rig globals
    loc = np.empty_like(Gr)
    for k, p in enumerate(parents):
        loc[:, k] = Gr[:, k] if p < 0 else np.swapaxes(Gr[:, p], -1, -2) @ Gr[:, k]
    J = len(names)
    rig = Rig(names, parents, np.array(offsets), [ORDERS[k] for k in g.integers(0, 6, J)], [k == 0 for k in range(J)],
              ends)
    return rig, loc, (trans + rest[0]) / scale


def segment_angles(P):
    """Angles (degrees) between body segments of joints P {SMPL name: (N, 3)}: {kind: (n,)}."""
    def ang(a, b):
        a = a / np.linalg.norm(a, axis=-1, keepdims=True)
        b = b / np.linalg.norm(b, axis=-1, keepdims=True)
        return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))
    torso = P["neck"] - P["pelvis"]
    out = {k: [] for k in ("knee", "elbow", "hip_torso", "arm_torso")}
    for s in "LR":
        thigh, arm = P[f"{s}_knee"] - P[f"{s}_hip"], P[f"{s}_elbow"] - P[f"{s}_shoulder"]
        out["knee"].append(ang(thigh, P[f"{s}_ankle"] - P[f"{s}_knee"]))
        out["elbow"].append(ang(arm, P[f"{s}_wrist"] - P[f"{s}_elbow"]))
        out["hip_torso"].append(ang(torso, thigh))
        out["arm_torso"].append(ang(torso, arm))
    out = {k: np.concatenate(v) for k, v in out.items()}
    out["thighs"] = ang(P["L_knee"] - P["L_hip"], P["R_knee"] - P["R_hip"])
    out["upper_arms"] = ang(P["L_elbow"] - P["L_shoulder"], P["R_elbow"] - P["R_shoulder"])
    return out


SEGMENT_JOINTS = ("pelvis", "neck", "L_hip", "R_hip", "L_knee", "R_knee", "L_ankle", "R_ankle", "L_shoulder",
                  "R_shoulder", "L_elbow", "R_elbow", "L_wrist", "R_wrist")
