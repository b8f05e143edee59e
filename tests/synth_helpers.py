"""Small files for the synth tests: a body-like SMPL-format model and AMASS-format sequences.

The model is tiny (a few hundred vertices, so forwards are fast) but shaped like a body:
vertices around the bones of the SMPL skeleton, rigid skinning to the bone's joint, a
joint regressor over nearby vertices and a ``kp_coco17`` keypoint regressor (left side
at +x, as the loader's side check expects). The AMASS writers reproduce the layouts
and quirks of the real releases (docs/synth.md, AMASS source).
"""
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from smpl_layer.keypoints import COCO17
from synth.motion.procedural.skeleton import PARENTS, REST_JOINTS

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def body_like_model(seed=0, per_bone=12, num_betas=10, posedirs=False):
    rng = np.random.default_rng(seed)
    J = 24
    verts, owner = [], []
    for j in range(1, J):
        p = PARENTS[j]
        a, b = REST_JOINTS[p], REST_JOINTS[j]
        t = rng.uniform(0, 1, per_bone)[:, None]
        verts.append(a + t * (b - a) + rng.normal(0, 0.03, (per_bone, 3)))
        owner += [p] * per_bone
    head = REST_JOINTS[15] + [0, 0.06, 0.02]
    d = rng.normal(0, 1, (60, 3))
    verts.append(head + 0.1 * d / np.linalg.norm(d, axis=1, keepdims=True))
    owner += [15] * 60
    for j in (10, 11, 22, 23):  # toes and finger tips
        verts.append(REST_JOINTS[j] + rng.normal(0, 0.02, (6, 3)))
        owner += [j] * 6
    v = np.concatenate(verts)
    V = len(v)
    weights = np.zeros((V, J))
    weights[np.arange(V), owner] = 1.0
    J_reg = np.zeros((J, V))
    for j in range(J):
        near = np.argsort(np.linalg.norm(v - REST_JOINTS[j], axis=1))[:6]
        J_reg[j, near] = 1.0 / 6
    targets = {"nose": head + [0, -0.02, 0.1], "L_eye": head + [0.035, 0.01, 0.085],
               "R_eye": head + [-0.035, 0.01, 0.085], "L_ear": head + [0.09, -0.01, 0.0],
               "R_ear": head + [-0.09, -0.01, 0.0]}
    for name, j in (("shoulder", 16), ("elbow", 18), ("wrist", 20), ("hip", 1), ("knee", 4), ("ankle", 7)):
        targets[f"L_{name}"] = REST_JOINTS[j]
        targets[f"R_{name}"] = REST_JOINTS[j + 1]
    kp = np.zeros((17, V))
    for k, name in enumerate(COCO17):
        near = np.argsort(np.linalg.norm(v - targets[name], axis=1))[:4]
        kp[k, near] = 0.25
    nn = np.argsort(((v[:, None] - v[None]) ** 2).sum(-1), axis=1)[:, 1:3]
    faces = np.concatenate([np.arange(V)[:, None], nn], axis=1)
    model = {
        "v_template": v, "shapedirs": rng.normal(0, 0.01, (V, 3, num_betas)), "J_regressor": J_reg,
        "weights": weights, "kintree_table": np.array([[4294967295] + list(PARENTS[1:]), list(range(J))], np.int64),
        "f": faces.astype(np.uint32), "kp_coco17": kp, "kp_coco17_names": np.array(COCO17),
    }
    if posedirs:
        model["posedirs"] = rng.normal(0, 0.002, (V, 3, 207))
    return model


def write_model(path, seed=0, **kw):
    np.savez(path, **body_like_model(seed, **kw))
    return str(path)


def _poses(rng, n, width, amp=0.3):
    p = rng.normal(0, amp, (n, width))
    p[:, :3] = [np.pi / 2, 0, 0]  # z-up AMASS bodies stand with the root rotated +90 deg about x
    p[:, :3] += rng.normal(0, 0.05, (n, 3))
    return p


def write_smplh(path, n=241, fps=120.00004577636719, gender="female", as_bytes=False, dmpls=True, num_betas=16,
                seed=0, rate_key="mocap_framerate"):
    """An SMPL+H release ``*_poses.npz``: poses (N, 156), gender a 0-d str or bytes array."""
    rng = np.random.default_rng(seed)
    g = np.array(gender.encode() if as_bytes else gender)
    d = {"poses": _poses(rng, n, 156), "trans": rng.normal(0, 0.3, (n, 3)), "betas": rng.normal(0, 1, num_betas),
         "gender": g, rate_key: np.array(fps)}
    if dmpls:
        d["dmpls"] = rng.normal(0, 1, (n, 8))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez(path, **d)
    return str(path)


def write_smplx(path, n=150, fps=59.94005994005994, gender="male", as_bytes=True, seed=1):
    """A SMPL-X release ``*_stageii.npz``: poses (N, 165) and the split keys, mocap_frame_rate."""
    rng = np.random.default_rng(seed)
    poses = _poses(rng, n, 165)
    d = {"poses": poses, "trans": rng.normal(0, 0.3, (n, 3)), "betas": rng.normal(0, 1, 16),
         "gender": np.array(gender.encode() if as_bytes else gender), "mocap_frame_rate": np.array(fps),
         "surface_model_type": np.array("smplx"), "num_betas": np.array(16), "root_orient": poses[:, :3],
         "pose_body": poses[:, 3:66], "pose_jaw": poses[:, 66:69], "pose_eye": poses[:, 69:75],
         "pose_hand": poses[:, 75:165], "mocap_time_length": np.array(n / fps)}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez(path, **d)
    return str(path)


def write_shape_files(folder):
    """Per-subject shape files that sit beside sequences and must be skipped silently."""
    os.makedirs(folder, exist_ok=True)
    np.savez(os.path.join(folder, "shape.npz"), betas=np.zeros(16), gender=np.array("male"))
    np.savez(os.path.join(folder, "subject_stagei.npz"), betas=np.zeros(16), gender=np.array("male"))


def write_corrupt(path, kind="garbage"):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    if kind == "garbage":
        with open(path, "wb") as f:
            f.write(b"PK\x03\x04 this is not a zip archive" * 10)
    elif kind == "nan":
        write_smplh(path, n=30)
        d = dict(np.load(path))
        d["poses"][5, 10] = np.nan
        np.savez(path, **d)
    elif kind == "shape":
        np.savez(path, poses=np.zeros((30, 99)), trans=np.zeros((30, 3)), mocap_framerate=np.array(30.0))
    return str(path)


def expected_count(n, native_fps, fps):
    """Independent count of time-subsampled samples: k/fps while its nearest frame exists."""
    if fps >= native_fps:
        return n
    k = 0
    while int(np.floor(k * native_fps / fps + 0.5)) <= n - 1:
        k += 1
    return k


def cli(*args, timeout=240, **kw):
    """Run ``python -m tools.cli ARGS`` from the repository root; returns CompletedProcess."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=REPO)
    return subprocess.run([sys.executable, "-m", "tools.cli", *map(str, args)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout, **kw)


# pytest keeps only the last 3 numbered base temp folders of a user and prunes older ones when
# a session starts: concurrent sessions of the same user (several engineers on one machine)
# can delete each other's tmp_path mid-run. These tests use folders of their own instead;
# import ``scratch`` and ``tmp_path`` into a test module to use them.

@pytest.fixture(scope="module")
def scratch():
    d = Path(tempfile.mkdtemp(prefix="synth_tests_"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def tmp_path(scratch, request):
    d = scratch / re.sub(r"[^A-Za-z0-9_.-]", "_", request.node.name)[:80]
    d.mkdir(parents=True, exist_ok=False)
    return d
