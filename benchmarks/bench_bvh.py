"""BVH -> SMPL-24: conversion speed and segment-angle agreement, in one run:
`python benchmarks/bench_bvh.py [FILE.bvh | FOLDER ...] [--step 10] [--skeleton auto]`.

Default input: the CMU clip the tests ship. Speed rows: frames/s of ``load_bvh_smpl``
(parse, forward kinematics, retarget) and of its parts, next to the peer: numpy's
``loadtxt`` of the same frame lines alone (the floor of reading the text). One pass
over all files (no best-of: a large set is read once). Agreement rows: the angles
between body segments (knee and elbow flexion, thigh and upper arm against the torso
(pelvis to neck), between the thighs, between the upper arms) of the open body posed
with the retargeted pose, against the same angles of the file's own joints from the
test's independent parser and forward kinematics (scipy Euler angles), on every
``--step``-th frame: median, 90th percentile and max of |difference| in degrees.
"""
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"  # before numpy is imported

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from bvh_tools import CMU_CLIP, SEGMENT_JOINTS, reference_fk, segment_angles  # noqa: E402

from smpl_layer import SMPL_JOINTS, BodyModel  # noqa: E402
from synth.motion.bvh import load_bvh_smpl  # noqa: E402
from synth.motion.bvh.kinematics import chain, local_transforms  # noqa: E402
from synth.motion.bvh.reader import read_bvh  # noqa: E402
from synth.motion.bvh.retarget import open_rest_joints  # noqa: E402
from synth.motion.bvh.skeletons import resolve  # noqa: E402


def files_of(paths):
    out = []
    for p in paths:
        if os.path.isdir(p):
            out += sorted(str(f) for f in Path(p).rglob("*") if f.suffix.lower() == ".bvh")
        else:
            out.append(p)
    return out


def loadtxt_peer(path):
    lines = open(path).read().split("\n")
    k = next(i for i, line in enumerate(lines) if line.strip().startswith("Frame Time"))
    return np.loadtxt([line for line in lines[k + 1:] if line.strip()], ndmin=2)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("inputs", nargs="*", default=[CMU_CLIP])
    p.add_argument("--step", type=int, default=10, help="every step-th frame for the agreement (default 10)")
    p.add_argument("--skeleton", default="auto")
    a = p.parse_args(argv)
    files = files_of(a.inputs)
    body = BodyModel.load("open")
    open_rest_joints()  # loaded once, outside the timings
    t = dict(total=0.0, parse=0.0, fk=0.0, peer=0.0)
    frames = 0
    err = {}
    for f in files:
        t0 = time.perf_counter()
        m = load_bvh_smpl(f, a.skeleton)
        t["total"] += time.perf_counter() - t0
        frames += len(m.pose)
        t0 = time.perf_counter()
        b = read_bvh(f)
        t["parse"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        chain(b.parents, *local_transforms(b))
        t["fk"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        loadtxt_peer(f)
        t["peer"] += time.perf_counter() - t0
        sel = np.arange(0, len(m.pose), a.step)
        J = body(m.pose[sel], None, m.trans[sel], return_vertices=False).joints.astype(np.float64)
        names, ref = reference_fk(f)
        jm = resolve(a.skeleton, f, names).joints
        bvh = {s: ref[m.frame_index[sel]][:, names.index(jm[s])] for s in SEGMENT_JOINTS}
        got = segment_angles({s: J[:, SMPL_JOINTS.index(s)] for s in SEGMENT_JOINTS})
        want = segment_angles(bvh)
        for k in got:
            err.setdefault(k, []).append(np.abs(got[k] - want[k]))
    print(f"{len(files)} file(s), {frames} frames retargeted")
    print(f"{'step':34s} {'seconds':>8s} {'frames/s':>10s}")
    for label, key in (("load_bvh_smpl (all of it)", "total"), ("  parse (synth.motion.bvh.reader)", "parse"),
                       ("  forward kinematics", "fk"), ("peer: np.loadtxt of the frames", "peer")):
        print(f"{label:34s} {t[key]:8.2f} {frames / t[key]:10.0f}")
    print(f"\nsegment angles, every {a.step}th frame: |SMPL - BVH| degrees")
    print(f"{'angle':12s} {'n':>7s} {'median':>7s} {'p90':>7s} {'max':>7s}")
    for k, v in err.items():
        v = np.concatenate(v)
        print(f"{k:12s} {len(v):7d} {np.median(v):7.2f} {np.percentile(v, 90):7.2f} {v.max():7.2f}")


if __name__ == "__main__":
    main()
