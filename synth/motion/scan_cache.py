"""What each file of a motion folder held when it was last read, kept by size and mtime.

AMASS and BVH folders are read once to list their sequences (frames, rate, gender or
skeleton) and the files that cannot be used, with the reason; a rerun reads again only
the files whose size or mtime changed, and all of them when the cache was written for
another ``key`` (e.g. another BVH skeleton map).  A damaged cache is only a slower start.
"""
import json
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

from ..atomic_io import write_atomic
from .source import SequenceInfo, Skipped

__all__ = ["find_files", "scan_files", "sequences_of"]

#: one file's entry: its stamp, what the scan found (None: unusable) and why not
Entry = Dict[str, Any]
#: a scan of one file: job -> (relative path, info or None, reason or None)
ScanOne = Callable[[tuple], Tuple[str, Optional[dict], Optional[str]]]


def find_files(root: Union[str, os.PathLike], accept: Callable[[str], bool]) -> List[str]:
    """Relative paths ('/'-separated) of the files under ``root`` whose name ``accept`` takes, sorted
    (links followed)."""
    out = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        dirnames.sort()
        out += [os.path.relpath(os.path.join(dirpath, f), root).replace(os.sep, "/")
                for f in filenames if accept(f)]
    return sorted(out)


def scan_files(root: str, files: Sequence[str], scan_one: ScanOne, job: Callable[[str], tuple],
               cache_path: Optional[str] = None, key: Optional[str] = None, workers: int = 1,
               min_parallel: int = 8, log: Optional[Callable[[str], None]] = None,
               label: str = "") -> Dict[str, Entry]:
    """{relative path: entry} for ``files`` under ``root``, scanning (``scan_one(job(rel))``,
    in ``workers`` spawned processes above ``min_parallel`` files) only what the cache lacks."""
    stats = {f: _stamp(os.stat(os.path.join(root, f))) for f in files}
    cache = _read_cache(cache_path)
    known = cache.get("files", {}) if cache.get("key") == key else {}
    todo = [f for f in files if stats[f] != known.get(f, {}).get("stamp")]
    if todo:
        if log:
            log(f"checking {len(todo)} {label} file(s) under {root} ({len(files) - len(todo)} cached)")
        for rel, info, reason in _scan(scan_one, [job(f) for f in todo], workers, min_parallel):
            known[rel] = {"stamp": stats[rel], "info": info, "reason": reason}
    entries = {f: known[f] for f in files}
    if todo:
        _write_cache(cache_path, {"key": key, "files": entries})
    return entries


def sequences_of(entries: Dict[str, Entry], sequence: Callable[[str, dict], SequenceInfo]
                 ) -> Tuple[List[SequenceInfo], List[Skipped]]:
    """The usable files as sequences (``sequence(rel, info)``), in order, and the others with their reasons."""
    seqs, skipped = [], []
    for rel, e in entries.items():
        if e["info"] is None:
            skipped.append(Skipped(rel, e["reason"]))
        else:
            seqs.append(sequence(rel, e["info"]))
    return seqs, skipped


def _scan(scan_one: ScanOne, jobs: List[tuple], workers: int, min_parallel: int) -> list:
    if workers > 1 and len(jobs) > min_parallel:
        import multiprocessing

        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            return list(ex.map(scan_one, jobs, chunksize=max(1, min(16, len(jobs) // (4 * workers)))))
    return [scan_one(j) for j in jobs]


def _stamp(st: os.stat_result) -> list:
    return [st.st_size, st.st_mtime_ns]


def _read_cache(path: Optional[str]) -> dict:
    if not path or not os.path.exists(path):
        return {}
    try:
        with open(path) as f:
            cache = json.load(f)
    except (OSError, ValueError):
        return {}
    return cache if isinstance(cache, dict) else {}


def _write_cache(path: Optional[str], cache: dict) -> None:
    if path:
        write_atomic(path, json.dumps(cache))
