"""Run a generation: scan the source, plan, resume, generate shards in worker processes, write the manifest.

Workers are always separate ``spawn`` processes with one BLAS thread (even for
``--workers 1``): every shard is then computed by the same code under the same
numerics, so the bytes cannot depend on the worker count, and no process forks
after a GL context or BLAS thread pool exists.
"""
import importlib.util
import json
import logging
import multiprocessing
import os
import re
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np

from smpl_layer import SMPL_JOINTS

from . import __version__
from . import manifest as man
from . import rng as R
from .bodies import Bodies, load_bodies
from .config import GenerateConfig
from .folder_lock import FolderLock
from .motion import MotionSource
from .pipeline import NUM_BETAS, make_samples, sequence_betas
from .plan import Plan
from .shards import (
    FORMAT,
    GENDER_CODES,
    SCHEMA_VERSION,
    ShardWriter,
    publish_shard,
    read_attrs,
    sha256_file,
    shard_name,
)

CHUNK = 256  # samples per body forward: large enough for BLAS, small enough for the cache
_LOG = logging.getLogger(__name__)
_TMP_RE = re.compile(r"^(shard-\d{5}\.h5)\.tmp-(.+)-(\d+)$")
JOB_LOCK = ".generate-job-{:05d}-of-{:05d}.lock"


class GenerateError(RuntimeError):
    """A run cannot go on; the message says why (exit code 1)."""


class InputFilesError(GenerateError):
    """Input files or maps are unusable (``--strict`` with skipped files, a bad skeleton map): exit code 2."""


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


# ---- sources ---------------------------------------------------------------

def build_source(cfg: GenerateConfig, bodies: Bodies, out_dir: Optional[str] = None, workers: int = 1,
                 log: Optional[Callable[[str], None]] = None) -> MotionSource:
    """The motion source ``cfg.source`` names (procedural, motion file, BVH or AMASS). An AMASS
    source gets the neutral body's rest pelvis, so its z-up to y-up turn is exact."""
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
        from .bvh.reader import BvhError
        from .bvh.source import BvhSource
        cache = os.path.join(out_dir, ".bvh-scan.json") if out_dir else None
        try:
            return BvhSource(s.bvh_root, s.bvh_skeleton, cache_path=cache, workers=workers, log=log)
        except BvhError as e:  # the skeleton map itself is bad: nothing can be read
            raise InputFilesError(str(e)) from None
    from .amass import AmassSource
    cache = os.path.join(out_dir, ".amass-scan.json") if out_dir else None
    return AmassSource(s.amass_root, split, s.subsets, s.exclude_subsets, cache_path=cache, workers=workers,
                       rest_pelvis=bodies.neutral.rest_pelvis(), log=log)


def betas_mode(cfg: GenerateConfig, bodies: Bodies) -> str:
    """"sample" or "keep": how a sample's betas are chosen ("auto" samples for the open model)."""
    mode = cfg.body.betas
    if mode == "auto":
        return "sample" if bodies.is_open else "keep"
    return mode


# ---- the worker side --------------------------------------------------------

_STATE = {}


def _init_worker(cfg_dict, source, plan, out_dir, counter):
    os.environ["OPENBLAS_NUM_THREADS"] = "1"  # already set for the child; kept for clarity
    _opencv_one_thread()
    cfg = GenerateConfig.from_dict(cfg_dict)
    bodies = load_bodies(cfg.body.model, cfg.body.gendered, cfg.body.keypoints, cfg.body.keypoint_regressor)
    _STATE.update(cfg=cfg, bodies=bodies, source=source, plan=plan, out=out_dir, counter=counter,
                  attrs=shard_attrs(cfg, bodies, plan, source))


def _opencv_one_thread():
    """A worker is one core's worth of work. OpenCV (the float16 rounding, JPEG encoding) would
    otherwise run a thread per core in every worker: with a worker per core, that
    oversubscribes the cores, and a worker's rate counts more than one core."""
    try:
        import cv2
    except ImportError:
        return
    cv2.setNumThreads(1)


def shard_attrs(cfg: GenerateConfig, bodies: Bodies, plan: Plan, source: MotionSource) -> Dict[str, object]:
    """The attributes every shard of this dataset carries (docs/shard_format.md)."""
    m = bodies.neutral
    kset = m.keypoint_set(bodies.keypoints)
    return {
        "schema_version": SCHEMA_VERSION, "format": FORMAT, "package_version": __version__,
        "body_model": m.name, "body_model_sha256": m.sha256,
        "body_models": json.dumps(bodies.describe(), sort_keys=True),
        "keypoint_set": bodies.keypoints, "keypoint_names": list(kset.names), "joint_names": list(SMPL_JOINTS),
        "crop_size": int(cfg.crop.size), "config": cfg.to_json(), "config_hash": cfg.hash, "plan_hash": plan.hash,
        "seed": int(cfg.seed), "num_shards": plan.num_shards, "total_samples": plan.num_samples,
        "source_kind": source.kind, "vertices_dtype": cfg.vertices, "silhouettes": bool(cfg.silhouettes),
        "images": cfg.images,
        "camera_model": "u = s * (X + tx), v = s * (Y + ty); camera = (s, tx, ty), s in pixels per metre, "
                        "X, Y root-relative camera frame (x right, y down, z forward), metres",
        "rotation_convention": "global_rotation = (roll, pitch, yaw) radians; R = Rz(roll) Rx(pitch) Ry(yaw) "
                               "about the camera axes, applied after the canonical upright camera-facing orientation",
    }


def _motions(state, seq, frames):
    """Pose, trans, betas, genders for a shard's samples, loading each sequence once."""
    cfg, source, bodies = state["cfg"], state["source"], state["bodies"]
    n = len(seq)
    pose = np.empty((n, 72), np.float32)
    trans = np.empty((n, 3), np.float32)
    betas = np.zeros((n, NUM_BETAS), np.float32)
    genders = np.empty(n, object)
    mode = betas_mode(cfg, bodies)
    uniq = np.unique(seq)
    rows = [np.nonzero(seq == s)[0] for s in uniq]
    motions = source.load_many([(int(s), frames[m]) for s, m in zip(uniq, rows)])
    for s, m, mo in zip(uniq, rows, motions):
        pose[m], trans[m] = mo.pose, mo.trans
        g = mo.gender if cfg.body.gendered else "neutral"
        genders[m] = g
        if mode == "keep" and mo.betas is not None:
            b = mo.betas[:NUM_BETAS]
            betas[m, :len(b)] = b
        else:  # sampled: one 'person' per sequence
            betas[m] = sequence_betas(cfg.seed, s, cfg.body.betas_std, cfg.body.betas_clip)
    return pose, trans, betas, genders


def generate_shard(shard: int) -> Dict[str, object]:
    """Write shard ``shard`` (in a worker) under its temporary name. Returns its manifest record
    without the sha256, plus ``tmp`` (the file to publish) and ``seconds``."""
    st = _STATE
    cfg, plan, bodies = st["cfg"], st["plan"], st["bodies"]
    t0 = time.perf_counter()
    start, stop = plan.shard_range(shard)
    g = np.arange(start, stop, dtype=np.int64)
    seq, frames = plan.locate(g)
    keys = R.sample_key(cfg.seed, g)
    used = np.unique(seq)
    seq_keys = None
    if cfg.noise.model == "detector":  # the per-sequence bias: one key per motion, by its name
        seq_keys = R.sequence_key(cfg.seed, [plan.names[i] for i in used])[np.searchsorted(used, seq)]
    local = np.searchsorted(used, seq).astype(np.int32)
    pose, trans, betas, genders = _motions(st, seq, frames)
    file_frames = np.empty_like(frames)
    for s in used:
        rows = seq == s
        file_frames[rows] = st["source"].frame_numbers(int(s), frames[rows])
    attrs = dict(st["attrs"], shard_index=int(shard), first_sample=int(start), num_samples=int(stop - start))
    m = bodies.neutral
    K = len(m.keypoint_set(bodies.keypoints).names)
    path = os.path.join(st["out"], shard_name(shard))
    render = _renderer(cfg)
    size = cfg.crop.size
    w = ShardWriter(path, attrs, stop - start, K, [plan.names[i] for i in used],
                    vertices=None if cfg.vertices == "none" else (cfg.vertices, m.num_vertices),
                    silhouette=(size, size) if cfg.silhouettes else None, images=cfg.images != "none")
    vbuf = _vertex_buffer(st, cfg, m)
    try:
        for c0 in range(0, stop - start, CHUNK):
            c1 = min(c0 + CHUNK, stop - start)
            sl = slice(c0, c1)
            out = make_samples(bodies, pose[sl], trans[sl], betas[sl], genders[sl], keys[sl], cfg,
                               None if vbuf is None else vbuf[:c1 - c0],
                               None if seq_keys is None else seq_keys[sl])
            out["source_id"] = local[sl]
            out["frame_index"] = file_frames[sl].astype(np.int32)
            out["gender"] = np.array([GENDER_CODES[x] for x in genders[sl]], np.int8)
            verts = out.pop("vertices", None)
            if cfg.vertices != "none":
                out["vertices"] = verts  # float32: the writer rounds it to the stored dtype
            if render is not None:
                out.update(_render(render, cfg, verts, bodies, genders[sl], out, keys[sl]))
            w.write(c0, out)
            if st["counter"] is not None:
                with st["counter"].get_lock():
                    st["counter"].value += c1 - c0
        tmp = w.close_unpublished()  # the parent fsyncs, hashes and renames it (see _run_pool)
    except BaseException:
        w.abort()
        raise
    return {"file": shard_name(shard), "index": int(shard), "first_sample": int(start),
            "num_samples": int(stop - start), "tmp": tmp, "bytes": os.path.getsize(tmp),
            "seconds": time.perf_counter() - t0}


def _vertex_buffer(state, cfg, model):
    """The worker's (CHUNK, V, 3) float32 mesh buffer, reused by every chunk (40 MB of fresh
    memory per chunk cost page faults and their zeroing), or None without meshes."""
    if not cfg.needs_vertices:
        return None
    buf = state.get("vertex_buffer")
    if buf is None or buf.shape[0] < CHUNK or buf.shape[1] != model.num_vertices:
        buf = state["vertex_buffer"] = np.empty((CHUNK, model.num_vertices, 3), np.float32)
    return buf


def _renderer(cfg):
    if not (cfg.silhouettes or cfg.images != "none"):
        return None
    from . import render  # imported only when asked for
    return render


def _render(render, cfg, verts, bodies, genders, samples, keys):
    """Silhouettes and/or RGB crops (with the keypoints' visibility codes) of a chunk."""
    from . import image_shards
    out = {}
    size = cfg.crop.size
    camera = samples["camera"]
    model = bodies.neutral
    if any(bodies.for_gender(g) is not bodies.neutral for g in set(genders)):
        model = bodies.for_gender(genders[0])  # gendered files share the topology
    faces = model.faces
    if cfg.silhouettes:
        out["silhouette"] = render.pack_masks(render.render_silhouettes(verts, faces, camera, size))
    if cfg.images != "none":
        # one seed per sample: a sample's image does not depend on chunk or shard boundaries
        seeds = R.bits(np.asarray(keys), [R.SLOT_RENDER])[:, 0]
        rgb, depth = render.render_rgb(verts, faces, camera, size, seeds, background_dir=cfg.background_dir,
                                       vertex_labels=model.vertex_labels, return_depth=True)
        vis = image_shards.keypoint_visibility(samples["keypoints_3d"], samples["keypoints_2d_target"], depth)
        if cfg.noise.model == "detector":  # crops cut at a border: no image beyond it, as the inputs see
            from .detector_noise import crop_window, inside_window
            win = crop_window(keys, samples["keypoints_2d_target"], size, cfg.noise.detector)
            image_shards.blank_outside(rgb, win)
            vis = np.where(inside_window(samples["keypoints_2d_target"], win), vis,
                           image_shards.NOT_IN_CROP).astype(np.uint8)
        out["images"] = [_jpeg(im) for im in rgb]
        out[image_shards.VISIBILITY] = vis
    return out


def _jpeg(image):
    import cv2
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 92])
    if not ok:
        raise GenerateError("JPEG encoding failed")
    return buf.tobytes()


# ---- the main side -----------------------------------------------------------

#: what each render option imports in the workers (pyrender brings trimesh and PyOpenGL;
#: RGB crops are JPEG-encoded and coloured with OpenCV)
RENDER_MODULES = {"silhouettes": ("pyrender", "trimesh", "OpenGL"),
                  "images": ("pyrender", "trimesh", "OpenGL", "cv2")}


def missing_render_module(cfg: GenerateConfig) -> Optional[str]:
    """The first module the config's render options need that is not installed (None: all are).

    Looked up without importing (``importlib.util.find_spec``), so nothing of GL is loaded
    in the main process before the workers are spawned."""
    wanted = []
    if cfg.silhouettes:
        wanted += RENDER_MODULES["silhouettes"]
    if cfg.images != "none":
        wanted += RENDER_MODULES["images"]
    for name in dict.fromkeys(wanted):
        if importlib.util.find_spec(name) is None:
            return name
    return None


def check_render(cfg: GenerateConfig) -> None:
    """Refuse render options that cannot work before any work starts.

    A module the options need that is not installed: ``ModuleNotFoundError`` (its ``name``
    set, as an import would); anything else: ``GenerateError``."""
    missing = missing_render_module(cfg)
    if missing is not None:
        option = "images=rgb" if cfg.images != "none" else "silhouettes=true"
        raise ModuleNotFoundError(f"{option} needs {missing}, which is not installed (the 'render' extra)",
                                  name=missing)
    if cfg.background_dir is not None and cfg.images == "none":
        raise GenerateError("background_dir is for RGB images: add images=rgb")
    if cfg.background_dir is not None:
        from .appearance import background_images
        try:
            background_images(cfg.background_dir)
        except ValueError as e:
            raise GenerateError(str(e)) from None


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
        m = _TMP_RE.match(n)
        if m and m.group(2) == host and not _pid_alive(int(m.group(3))):
            os.remove(os.path.join(out_dir, n))
            if log:
                log(f"removed {n} (left by an interrupted run)")


def existing_shards(out_dir: str, cfg: GenerateConfig, plan: Plan) -> Dict[int, str]:
    """Complete shards already in ``out_dir`` for this config; refuse a folder holding another dataset."""
    found = {}
    for n in sorted(os.listdir(out_dir)):
        if not re.fullmatch(r"shard-\d{5}\.h5", n):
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
        for n in os.listdir(out):
            if n.startswith("shard-") or n.startswith("manifest"):
                os.remove(os.path.join(out, n))
    clean_stale(out, log)
    source = build_source(cfg, bodies, out, workers, log)
    skipped = [{"path": s.path, "reason": s.reason} for s in source.skipped()]
    root = getattr(source, "root", "")
    for s in skipped:
        warn(f"skipped {os.path.join(root, s['path'])}: {s['reason']}")
    if skipped and strict:
        raise InputFilesError(f"{len(skipped)} input file(s) unusable and --strict is set (first: "
                            f"{skipped[0]['path']}: {skipped[0]['reason']})")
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
        records = _run_pool(cfg, source, plan, out, todo, workers, progress, res)
    for s in res.shards_kept:
        p = have[s]
        a, b = plan.shard_range(s)
        records[s] = {"file": os.path.basename(p), "index": s, "first_sample": a, "num_samples": b - a,
                      "sha256": sha256_file(p), "bytes": os.path.getsize(p)}
    shards = [{k: v for k, v in records[s].items() if k != "seconds"} for s in mine]
    res.manifest = man.write_job_manifest(out, cfg, plan, source, bodies, shards, skipped, job_index, job_count)
    res.wall_seconds = time.perf_counter() - t0
    return res


def _run_pool(cfg, source, plan, out, todo, workers, progress, res):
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
        with ctx.Pool(max(1, min(workers, len(todo))), initializer=_init_worker,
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
                        rec["sha256"] = publish_shard(rec.pop("tmp"), os.path.join(out, rec["file"]))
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
