"""What a rerun finds in its output folder: leftovers of killed runs, complete shards to keep.

A shard at its final name is complete (``synth.atomic_io.publish``), so a rerun of the
same dataset keeps every shard it finds and writes only the others; temporary shards of
this host's dead processes are removed, another host's (a shared folder) are left alone.
"""
import os
import socket
from typing import Callable, Dict, Iterable, Optional

from ..atomic_io import TEMP_RE, sha256_file
from ..config import GenerateConfig
from ..shards.reader import read_attrs
from ..shards.schema import SHARD_RE
from .errors import GenerateError
from .plan import Plan


def clear_outputs(out_dir: str) -> None:
    """``--overwrite``: delete the shards and manifests already in ``out_dir``."""
    for n in os.listdir(out_dir):
        if n.startswith("shard-") or n.startswith("manifest"):
            os.remove(os.path.join(out_dir, n))


def _pid_alive(pid):
    """Whether a process of this host still runs (a zombie, killed but not reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (OSError, IndexError):
        return True


def clean_stale(out_dir: str, log: Optional[Callable[[str], None]] = None) -> None:
    """Remove temporary shards left by killed runs on this host (another host's are left alone)."""
    host = socket.gethostname()
    for n in os.listdir(out_dir):
        m = TEMP_RE.match(n)
        stale = m and m.group(2) == host and not _pid_alive(int(m.group(3)))
        if stale and SHARD_RE.fullmatch(m.group(1)):
            os.remove(os.path.join(out_dir, n))
            if log:
                log(f"removed {n} (left by an interrupted run)")


def existing_shards(out_dir: str, cfg: GenerateConfig, plan: Plan) -> Dict[int, str]:
    """Complete shards already in ``out_dir`` for this config; refuse a folder holding another dataset."""
    found = {}
    for n in sorted(os.listdir(out_dir)):
        if not SHARD_RE.fullmatch(n):
            continue
        p = os.path.join(out_dir, n)
        try:
            a = read_attrs(p)
        except OSError as e:
            raise GenerateError(f"{p}: cannot read an existing shard ({e}); remove it to regenerate") from None
        if a.get("config_hash") != cfg.hash or a.get("plan_hash") != plan.hash:
            raise GenerateError(f"{out_dir} already holds shards of a different dataset ({n}: other config or "
                                f"inputs); use a new --out folder or --overwrite")
        found[int(a["shard_index"])] = p
    return found


def kept_records(plan: Plan, have: Dict[int, str], kept: Iterable[int]) -> Dict[int, Dict[str, object]]:
    """Manifest records of the complete shards ``kept`` (indices into ``have``, from :func:`existing_shards`)."""
    records = {}
    for s in kept:
        p = have[s]
        a, b = plan.shard_range(s)
        records[s] = {"file": os.path.basename(p), "index": s, "first_sample": a, "num_samples": b - a,
                      "sha256": sha256_file(p), "bytes": os.path.getsize(p)}
    return records
