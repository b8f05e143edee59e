"""The worker pool of a generation: spawned one-thread workers, the progress bar, each shard published as it comes.

Workers are always separate ``spawn`` processes with one BLAS thread (even for
``--workers 1``): every shard is then computed by the same code under the same
numerics, so the bytes cannot depend on the worker count, and no process forks
after a GL context or BLAS thread pool exists.
"""
import multiprocessing
import os
import sys
from typing import TYPE_CHECKING, Dict, List

from ..atomic_io import publish
from ..config import GenerateConfig
from ..motion.source import MotionSource
from .errors import GenerateError
from .plan import Plan
from .worker import generate_shard, init_worker

if TYPE_CHECKING:  # the run imports this module
    from .run import RunResult


def run_pool(cfg: GenerateConfig, source: MotionSource, plan: Plan, out: str, todo: List[int], workers: int,
             progress: bool, res: "RunResult") -> Dict[int, Dict[str, object]]:
    """Shards ``todo`` written by ``workers`` spawned processes and published here, as they come;
    returns their manifest records and adds them up in ``res``. ``progress``: a bar of samples."""
    ctx = multiprocessing.get_context("spawn")
    counter = ctx.Value("q", 0)
    total = sum(plan.shard_range(s)[1] - plan.shard_range(s)[0] for s in todo)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=total, unit="sample", unit_scale=True, desc="generate", file=sys.stderr, smoothing=0.1)
    env = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    for k in env:
        os.environ[k] = "1"  # inherited by the spawned workers before they import numpy
    records = {}
    try:
        with ctx.Pool(max(1, min(workers, len(todo))), initializer=init_worker,
                      initargs=(cfg.to_dict(), source, plan, out, counter)) as pool:
            it = pool.imap_unordered(generate_shard, todo)
            done = 0
            while done < len(todo):
                try:
                    rec = it.next(timeout=0.25)
                except multiprocessing.TimeoutError:
                    rec = None
                except Exception as e:  # a worker failed: say what and where, then stop
                    raise GenerateError(f"a worker failed: {type(e).__name__}: {e}") from e
                if bar is not None and bar.n != counter.value:
                    bar.n = counter.value
                    bar.refresh()
                if rec is not None:
                    # published here, by the otherwise idle parent (fsync, sha256 from the page
                    # cache the worker just wrote, rename): the worker goes on to its next shard
                    try:
                        rec["sha256"] = publish(rec.pop("tmp"), os.path.join(out, rec["file"]), digest=True)
                    except OSError as e:
                        raise GenerateError(f"{rec['file']}: could not be put on the disk: {e}") from None
                    done += 1
                    records[rec["index"]] = rec
                    res.shards_written.append(rec["index"])
                    res.samples_written += rec["num_samples"]
                    res.bytes_written += rec["bytes"]
                    res.worker_seconds += rec["seconds"]
                    res.shard_times.append((rec["num_samples"], rec["seconds"]))
    finally:
        for k, v in env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if bar is not None:
            bar.close()
    return records
