"""One shard of a generation, in a worker process: motion in, samples made chunk by chunk, the shard written.

The pool (``synth.generate.pool``) starts each worker with :func:`init_worker`, then
hands it shard indices for :func:`generate_shard`; the shard comes back closed under
its temporary name, for the parent to publish.
"""
import json
import os
import time
from typing import Dict

import numpy as np

from smpl_layer import SMPL_JOINTS

from .. import __version__
from .. import rng as R
from ..bodies import Bodies, load_bodies
from ..config import GenerateConfig
from ..motion.source import MotionSource
from ..samples import NUM_BETAS, make_samples, sequence_betas
from ..shards.masks import pack_masks
from ..shards.schema import FORMAT, GENDER_CODES, SCHEMA_VERSION, shard_name
from ..shards.writer import ShardWriter
from .plan import Plan

CHUNK = 256  # samples per body forward: large enough for BLAS, small enough for the cache


def betas_mode(cfg: GenerateConfig, bodies: Bodies) -> str:
    """"sample" or "keep": how a sample's betas are chosen ("auto" samples for the open model)."""
    mode = cfg.body.betas
    if mode == "auto":
        return "sample" if bodies.is_open else "keep"
    return mode


_STATE = {}


def init_worker(cfg_dict, source, plan, out_dir, counter):
    """The pool's initializer: this process's config, bodies, source, plan and shard attributes."""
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
    local = np.searchsorted(used, seq).astype(np.int32)
    seq_keys = None
    if cfg.noise.model == "detector":  # the per-sequence bias: one key per motion, by its name
        seq_keys = R.sequence_key(cfg.seed, [plan.names[i] for i in used])[local]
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
        tmp = w.close_unpublished()  # the parent fsyncs, hashes and renames it (synth.generate.pool)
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
    from ..render import crops  # imported only when asked for
    return crops


def _render(render, cfg, verts, bodies, genders, samples, keys):
    """Silhouettes and/or RGB crops (with the keypoints' visibility codes) of a chunk."""
    from ..shards import images as image_shards
    out = {}
    size = cfg.crop.size
    camera = samples["camera"]
    model = bodies.neutral
    if any(bodies.for_gender(g) is not bodies.neutral for g in set(genders)):
        model = bodies.for_gender(genders[0])  # gendered files share the topology
    faces = model.faces
    if cfg.silhouettes:
        out["silhouette"] = pack_masks(render.render_silhouettes(verts, faces, camera, size))
    if cfg.images != "none":
        # one seed per sample: a sample's image does not depend on chunk or shard boundaries
        seeds = R.bits(np.asarray(keys), [R.SLOT_RENDER])[:, 0]
        rgb, depth = render.render_rgb(verts, faces, camera, size, seeds, background_dir=cfg.background_dir,
                                       vertex_labels=model.vertex_labels, return_depth=True)
        vis = image_shards.keypoint_visibility(samples["keypoints_3d"], samples["keypoints_2d_target"], depth)
        if cfg.noise.model == "detector":  # crops cut at a border: no image beyond it, as the inputs see
            from ..detector_noise import crop_window, inside_window
            win = crop_window(keys, samples["keypoints_2d_target"], size, cfg.noise.detector)
            image_shards.blank_outside(rgb, win)
            vis = np.where(inside_window(samples["keypoints_2d_target"], win), vis,
                           image_shards.NOT_IN_CROP).astype(np.uint8)
        out["images"] = [image_shards.encode_jpeg(im) for im in rgb]
        out[image_shards.VISIBILITY] = vis
    return out
