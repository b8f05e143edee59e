"""Motion-set files for the tests, written from the procedural source (real format, made-up motion)."""
import numpy as np

from synth.motion.motion_file import SHIPPED, Clip, write_motion_set
from synth.motion.procedural import ProceduralSource

CMU_FILE = SHIPPED["cmu"]
ACKNOWLEDGEMENT = ("The data used in this project was obtained from mocap.cs.cmu.edu.\n"
                   "The database was created with funding from NSF EIA-0196217.")


def procedural_clips(num=10, seed=0, fps=30.0, perturbation_deg=6.0, val_every=4):
    """``num`` clips named like a two-subject BVH tree; every ``val_every``-th clip held out."""
    src = ProceduralSource(seed, num, fps=fps, duration_s=(1.0, 3.0), perturbation_deg=perturbation_deg)
    clips = []
    for i, s in enumerate(src.sequences()):
        m = src.load(i, np.arange(s.num_frames))
        clips.append(Clip(f"{i % 2 + 1:02d}/{i % 2 + 1:02d}_{i // 2 + 1:02d}", fps, m.pose, m.trans,
                          "val" if i % val_every == val_every - 1 else "train", f"{s.name}.bvh", 4 * fps,
                          1 + 4 * np.arange(s.num_frames)))
    return clips


def write_procedural_set(path, pose_dtype="float16", **kw):
    clips = procedural_clips(**kw)
    write_motion_set(path, clips, {"name": "procedural-test", "licence": "CC0", "acknowledgement": "none"},
                     pose_dtype)
    return str(path), clips


def npz_arrays(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
