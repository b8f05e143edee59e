"""BVH motion capture -> SMPL-24 motion: reader, skeleton maps, retargeting, and the ``bvh`` source.

    from synth.motion.bvh import load_bvh_smpl
    m = load_bvh_smpl("01_01.bvh")          # skeleton="auto": a built-in CMU map from the names
    m.pose (N, 72) float32 axis-angle, m.trans (N, 3) float32 metres, y-up world,
    m.fps, m.frame_index (the file's own frame numbers), m.skeleton, m.path

Modules: ``reader`` (parse, errors with file and line), ``kinematics`` (the rig's
forward kinematics), ``skeletons`` (built-in and YAML maps), ``retarget`` (the
math), ``load`` (one file), ``source`` (``BvhSource`` for ``xformer generate``).
"""
from .load import BvhMotion, load_bvh_smpl
from .reader import BvhError

__all__ = ["BvhMotion", "BvhError", "load_bvh_smpl"]
