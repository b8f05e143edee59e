"""Run a generation: scan the source, plan, resume, generate shards in worker processes, write the manifest.

This job's shards are ``Plan.shards_for_job``'s (array job i of n takes shards i, i + n,
...); ``resume`` keeps the complete ones already in the folder, ``pool`` writes the
others (``worker``: one shard), and the job's manifest lists them all.
"""
import logging
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

from ..bodies import load_bodies
from ..config import GenerateConfig
from ..folder_lock import FolderLock
from ..motion.build import build_source
from ..motion.source import MotionSource
from ..shards import manifest as man
from .errors import GenerateError, InputFilesError
from .plan import Plan
from .pool import run_pool
from .render_check import check_render
from .resume import clean_stale, clear_outputs, existing_shards, kept_records

_LOG = logging.getLogger(__name__)
JOB_LOCK = ".generate-job-{:05d}-of-{:05d}.lock"


@dataclass
class RunResult:
    out: str
    shards_written: List[int] = field(default_factory=list)
    shards_kept: List[int] = field(default_factory=list)
    samples_written: int = 0
    bytes_written: int = 0
    worker_seconds: float = 0.0     # summed time inside workers on the shards written
    shard_times: list = field(default_factory=list)  # (samples, seconds) per shard written
    wall_seconds: float = 0.0
    manifest: str = ""
    skipped: list = field(default_factory=list)


def run(cfg: GenerateConfig, out: str, workers: int = 1, job_index: int = 0, job_count: int = 1,
        strict: bool = False, progress: bool = True, overwrite: bool = False,
        log: Optional[Callable[[str], None]] = None) -> RunResult:
    """Generate (or finish) this job's shards of the dataset and write its manifest.

    ``log``: where the run's notes go (default: this module's logger; input files skipped are
    logged as warnings)."""
    warn = log or _LOG.warning
    log = log or _LOG.info
    t0 = time.perf_counter()
    if not (0 <= job_index < job_count):
        raise GenerateError(f"--job-index must be in [0, {job_count}), got {job_index}")
    check_render(cfg)
    # the model is loaded here too: a bad model or keypoint set fails before any work
    bodies = load_bodies(cfg.body.model, cfg.body.gendered, cfg.body.keypoints, cfg.body.keypoint_regressor)
    os.makedirs(out, exist_ok=True)
    # a second run of the same job on this folder waits, then finds the shards complete
    with FolderLock(out, JOB_LOCK.format(job_index, job_count), "xformer generate of this job").held(True, log):
        return _run_locked(cfg, out, bodies, workers, job_index, job_count, strict, progress, overwrite, log, t0,
                           warn)


def _run_locked(cfg, out, bodies, workers, job_index, job_count, strict, progress, overwrite, log, t0, warn):
    if overwrite:
        clear_outputs(out)
    clean_stale(out, log)
    bad_map = ()  # a BVH source's skeleton map itself can be bad: nothing can be read
    if cfg.source.kind == "bvh":  # imported only then: the BVH package is not small
        from ..motion.bvh.reader import BvhError as bad_map
    try:
        source = build_source(cfg, bodies, out, workers, log)
    except bad_map as e:
        raise InputFilesError(str(e)) from None
    skipped = skipped_inputs(source, strict, warn)
    try:
        plan = Plan.build(source.sequences(), cfg.source.fps, cfg.num_samples, cfg.samples_per_shard)
    except ValueError as e:
        raise GenerateError(str(e)) from None
    mine = plan.shards_for_job(job_index, job_count)
    have = existing_shards(out, cfg, plan)
    todo = [s for s in mine if s not in have]
    res = RunResult(out=out, skipped=skipped, shards_kept=[s for s in mine if s in have])
    if res.shards_kept:
        log(f"resuming: {len(res.shards_kept)} of this job's {len(mine)} shard(s) already complete")
    records = {}
    if todo:
        records = run_pool(cfg, source, plan, out, todo, workers, progress, res)
    records.update(kept_records(plan, have, res.shards_kept))
    shards = [{k: v for k, v in records[s].items() if k != "seconds"} for s in mine]
    res.manifest = man.write_job_manifest(out, cfg, plan, source, bodies, shards, skipped, job_index, job_count)
    res.wall_seconds = time.perf_counter() - t0
    return res


def skipped_inputs(source: MotionSource, strict: bool, warn: Callable[[str], None]) -> List[Dict[str, str]]:
    """The source's unusable input files as manifest records ({"path", "reason"}), each one
    warned about; with ``strict``, any of them stops the run (``InputFilesError``)."""
    skipped = [{"path": s.path, "reason": s.reason} for s in source.skipped()]
    root = getattr(source, "root", "")
    for s in skipped:
        warn(f"skipped {os.path.join(root, s['path'])}: {s['reason']}")
    if skipped and strict:
        raise InputFilesError(f"{len(skipped)} input file(s) unusable and --strict is set (first: "
                              f"{skipped[0]['path']}: {skipped[0]['reason']})")
    return skipped
