"""manifest.json: the dataset's table of contents (shards, counts, sha256, skipped inputs).

A run with ``--job-count 1`` writes ``manifest.json`` directly; array job i of n writes
``manifest.job-IIIII-of-NNNNN.json`` and ``xformer merge`` combines them. Manifests hold
nothing run-specific (no times, hosts or worker counts), so equal datasets have equal
manifests.
"""
import glob
import json
import os
import re
import shutil
from typing import TYPE_CHECKING, Any, Dict, Iterable, List, Optional, Union

from .. import __version__
from ..atomic_io import publish, sha256_file, temp_path, write_atomic
from .schema import FORMAT, MANIFEST, SCHEMA_VERSION

if TYPE_CHECKING:  # the generate run imports this module; these are only its arguments' types
    from ..bodies import Bodies
    from ..config import GenerateConfig
    from ..generate.plan import Plan
    from ..motion.source import MotionSource

JOB_PATTERN = "manifest.job-{:05d}-of-{:05d}.json"
_JOB_RE = re.compile(r"manifest\.job-(\d{5})-of-(\d{5})\.json$")


class MergeError(RuntimeError):
    pass


def write_json_atomic(path: str, data: Any) -> str:
    """Write ``data`` as a manifest's JSON to ``path`` atomically (readers never see half of one); returns it."""
    write_atomic(path, json.dumps(data, indent=1, sort_keys=True) + "\n")
    return path


def _header(cfg, plan, source, bodies):
    m = bodies.neutral
    counts = plan.samples_per_sequence()
    return {
        "format": FORMAT, "schema_version": SCHEMA_VERSION, "package_version": __version__,
        "config": cfg.to_dict(), "config_hash": cfg.hash, "plan_hash": plan.hash, "seed": cfg.seed,
        "num_samples": plan.num_samples, "samples_per_shard": plan.samples_per_shard, "num_shards": plan.num_shards,
        "keypoint_set": bodies.keypoints, "keypoint_names": list(m.keypoint_set(bodies.keypoints).names),
        "crop_size": cfg.crop.size, "body_model": m.name, "body_model_sha256": m.sha256,
        "body_models": bodies.describe(), "source": source.fingerprint(),
        "sources": [{"name": n, "samples": int(c)} for n, c in zip(plan.names, counts)],
    }


def write_job_manifest(out: str, cfg: "GenerateConfig", plan: "Plan", source: "MotionSource", bodies: "Bodies",
                       shards: Iterable[Dict[str, Any]], skipped: List[Dict[str, str]], job_index: int,
                       job_count: int) -> str:
    """Write job ``job_index`` of ``job_count``'s manifest (``manifest.json`` for a single job) into ``out``.

    ``shards``: the shard records this job wrote (``index``, ``file``, ``num_samples``, ``sha256``, ...);
    ``skipped``: {"path", "reason"} of the unusable input files. Returns the manifest path.
    """
    data = _header(cfg, plan, source, bodies)
    data.update({"shards": sorted(shards, key=lambda s: s["index"]), "skipped": skipped})
    if job_count == 1:
        data["complete"] = True
        return write_json_atomic(os.path.join(out, MANIFEST), data)
    data.update({"job_index": job_index, "job_count": job_count, "complete": False})
    return write_json_atomic(os.path.join(out, JOB_PATTERN.format(job_index, job_count)), data)


def read(path: Union[str, os.PathLike]) -> Dict[str, Any]:
    """A manifest (or job manifest) as a dict."""
    with open(path) as f:
        return json.load(f)


def merge(dirs: Iterable[Union[str, os.PathLike]], out: Optional[Union[str, os.PathLike]] = None,
          progress: bool = False) -> str:
    """Combine the job manifests found in ``dirs`` into ``out``/manifest.json.

    Checks every job of one dataset is present, with the same config and plan, and
    that the shards cover every sample exactly once; shards in other folders are
    copied (or hard-linked) into ``out``. Returns the manifest path.
    """
    dirs = [str(d) for d in dirs]
    out = str(out or dirs[0])
    jobs = {}
    for d in dirs:
        for p in sorted(glob.glob(os.path.join(d, "manifest.job-*-of-*.json"))):
            m = _JOB_RE.search(os.path.basename(p))
            data = read(p)
            key = (int(m.group(1)), int(m.group(2)))
            if key in jobs and jobs[key][1]["shards"] != data["shards"]:
                raise MergeError(f"{p}: job {key[0]} of {key[1]} appears twice with different shards")
            jobs[key] = (d, data)
    if not jobs:
        raise MergeError(f"no job manifests (manifest.job-*-of-*.json) in {', '.join(dirs)}")
    first = next(iter(jobs.values()))[1]
    counts = {k[1] for k in jobs}
    if len(counts) != 1:
        raise MergeError(f"job manifests of different job counts: {sorted(counts)}")
    n = counts.pop()
    missing = sorted(set(range(n)) - {k[0] for k in jobs})
    if missing:
        raise MergeError(f"jobs {missing} of {n} have no manifest yet (not run or not finished)")
    for (i, _), (d, data) in jobs.items():
        for k in ("config_hash", "plan_hash", "num_samples", "samples_per_shard"):
            if data[k] != first[k]:
                raise MergeError(f"{d}: job {i} has a different {k} ({data[k]} vs {first[k]}): not one dataset")
    shards, skipped = {}, {}
    for (i, _), (d, data) in sorted(jobs.items()):
        for s in data["shards"]:
            if s["index"] in shards:
                raise MergeError(f"shard {s['index']} is listed by two jobs")
            shards[s["index"]] = (d, s)
        for s in data["skipped"]:
            skipped[s["path"]] = s
    expect = set(range(first["num_shards"]))
    if set(shards) != expect:
        raise MergeError(f"shards missing after merging: {sorted(expect - set(shards))[:10]}")
    covered = sum(s["num_samples"] for _, s in shards.values())
    if covered != first["num_samples"]:
        raise MergeError(f"the shards hold {covered} samples, the plan {first['num_samples']}")
    os.makedirs(out, exist_ok=True)
    from ..progress import progress_bar

    for idx, (d, s) in progress_bar(sorted(shards.items()), desc="merge", unit="shard", enabled=progress):
        src, dst = os.path.join(d, s["file"]), os.path.join(out, s["file"])
        if os.path.abspath(src) != os.path.abspath(dst):
            if not os.path.exists(dst) or sha256_file(dst) != s["sha256"]:
                _place(src, dst)
        if not os.path.exists(dst):
            raise MergeError(f"{dst}: shard listed in a job manifest is missing")
    data = {k: v for k, v in first.items() if k not in ("job_index", "job_count", "shards", "skipped", "complete")}
    data["shards"] = [s for _, s in (shards[i] for i in sorted(shards))]
    data["skipped"] = [skipped[p] for p in sorted(skipped)]
    data["complete"] = True
    return write_json_atomic(os.path.join(out, MANIFEST), data)


def _place(src, dst):
    """Hard-link (same file system) or copy a shard into place, atomically."""
    tmp = temp_path(dst)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    publish(tmp, dst)
