"""The motion source a generation config names: procedural, motion-set file (or the shipped CMU set), BVH or AMASS."""
import os
from typing import Callable, Optional

from ..bodies import Bodies
from ..config import GenerateConfig
from .source import MotionSource


def build_source(cfg: GenerateConfig, bodies: Bodies, out_dir: Optional[str] = None, workers: int = 1,
                 log: Optional[Callable[[str], None]] = None) -> MotionSource:
    """The motion source ``cfg.source`` names (procedural, motion file, BVH or AMASS). An AMASS
    source gets the neutral body's rest pelvis, so its z-up to y-up turn is exact. A BVH
    source whose skeleton map itself is bad (nothing can be read) raises ``BvhError``.

    ``out_dir``: where the BVH and AMASS sources keep their scan caches (None: no cache);
    ``workers``: processes for a first scan; ``log``: where the scan's notes go."""
    s = cfg.source
    if s.kind == "procedural":
        from .procedural import ProceduralSource
        seed = cfg.seed if s.procedural_seed is None else s.procedural_seed
        return ProceduralSource(seed, s.procedural_sequences, s.primitives, s.fps, s.duration_s, s.perturbation_deg)
    split = None if s.split == "all" else s.split
    if s.kind in ("motion-file", "cmu"):
        from .motion_file import SHIPPED
        from .motion_file_source import MotionFileSource
        path = s.motion_file if s.kind == "motion-file" else SHIPPED[s.kind]
        return MotionFileSource(path, split, s.pose_variety, cfg.seed, s.fps, kind=s.kind)
    if s.kind == "bvh":
        from .bvh.source import BvhSource
        cache = os.path.join(out_dir, ".bvh-scan.json") if out_dir else None
        return BvhSource(s.bvh_root, s.bvh_skeleton, cache_path=cache, workers=workers, log=log)
    from .amass import AmassSource
    cache = os.path.join(out_dir, ".amass-scan.json") if out_dir else None
    return AmassSource(s.amass_root, split, s.subsets, s.exclude_subsets, cache_path=cache, workers=workers,
                       rest_pelvis=bodies.neutral.rest_pelvis(), log=log)
