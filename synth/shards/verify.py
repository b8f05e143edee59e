"""Re-check a generated dataset: hashes, schema and the recipe's invariants.

``verify_dir`` returns a Report (problems, notes, counts); ``xformer verify`` prints it
and exits 1 when there is any problem.
"""
import json
import os
from dataclasses import dataclass, field
from typing import List, Union

import numpy as np

from .. import rng as R
from ..atomic_io import sha256_file
from ..config import GenerateConfig
from ..recipe import project
from .reader import read_attrs
from .schema import (
    DATASETS,
    FORMAT,
    GENDER_CODES,
    MANIFEST,
    REQUIRED_ATTRS,
    SCHEMA_VERSION,
    SHARD_RE,
    expected_shape,
    shard_name,
)

REPROJECTION_TOL_PX = 1e-3
MODEL_TOL_M = 1e-4


@dataclass
class Report:
    problems: List[str] = field(default_factory=list)
    notes: List[str] = field(default_factory=list)
    shards: int = 0
    samples: int = 0
    max_reprojection_px: float = 0.0
    max_model_error_m: float = float("nan")

    @property
    def ok(self) -> bool:
        """No problems found (notes do not count)."""
        return not self.problems


def verify_dir(path: Union[str, os.PathLike], model: Union[str, bool, None] = None,
               model_samples: int = 32, progress: bool = False) -> Report:
    """Verify a dataset folder (with its manifest) or a single shard file.

    ``model``: the body model to recompute ``model_samples`` samples per shard with (None: the
    dataset's own ``body.model``; False: do not recompute); ``progress``: a bar over the shards.
    """
    rep = Report()
    path = str(path)
    if os.path.isfile(path):
        _verify_shard(path, None, rep, model, model_samples)
        return rep
    man_path = os.path.join(path, MANIFEST)
    if not os.path.exists(man_path):
        jobs = [n for n in os.listdir(path) if n.startswith("manifest.job-")]
        hint = " (job manifests found: run `xformer merge` first)" if jobs else ""
        rep.problems.append(f"{man_path}: missing{hint}")
        return rep
    try:
        with open(man_path) as f:
            man = json.load(f)
    except (OSError, ValueError) as e:
        rep.problems.append(f"{man_path}: unreadable ({e})")
        return rep
    if not man.get("complete"):
        rep.problems.append(f"{man_path}: not marked complete")
    listed = {s["file"] for s in man.get("shards", [])}
    for n in sorted(os.listdir(path)):
        if SHARD_RE.fullmatch(n) and n not in listed:
            rep.problems.append(f"{os.path.join(path, n)}: shard not listed in the manifest")
        elif ".tmp-" in n:
            rep.notes.append(f"{n}: temporary file of an interrupted run (removed by the next generate)")
    expect = 0
    from ..progress import progress_bar

    for s in progress_bar(sorted(man.get("shards", []), key=lambda s: s["index"]), desc="verify", unit="shard",
                          enabled=progress):
        p = os.path.join(path, s["file"])
        if s["file"] != shard_name(s["index"]):
            rep.problems.append(f"{p}: listed as shard {s['index']} under another name")
        if s["first_sample"] != expect:
            rep.problems.append(f"{p}: starts at sample {s['first_sample']}, expected {expect} (gap or overlap)")
        expect = s["first_sample"] + s["num_samples"]
        if not os.path.exists(p):
            rep.problems.append(f"{p}: missing")
            continue
        digest = sha256_file(p)
        if digest != s["sha256"]:
            rep.problems.append(f"{p}: sha256 {digest[:12]}... does not match the manifest's {s['sha256'][:12]}...")
            continue
        _verify_shard(p, dict(man, shard=s), rep, model, model_samples)
    if expect != man.get("num_samples"):
        rep.problems.append(f"{man_path}: shards cover {expect} samples, the manifest says {man.get('num_samples')}")
    if len(man.get("shards", [])) != man.get("num_shards"):
        rep.problems.append(f"{man_path}: {len(man.get('shards', []))} shards listed of {man.get('num_shards')}")
    return rep


def _verify_shard(path, man, rep, model, model_samples):
    import h5py
    try:
        attrs = read_attrs(path)
        f = h5py.File(path, "r")
    except (OSError, ValueError) as e:
        rep.problems.append(f"{path}: unreadable ({e})")
        return
    with f:
        n0 = len(rep.problems)
        _check_attrs(path, attrs, man, rep)
        if len(rep.problems) > n0:
            return
        N = int(attrs["num_samples"])
        K = len(attrs["keypoint_names"])
        _check_schema(path, f, attrs, N, K, rep)
        if len(rep.problems) > n0:
            return
        d = {k: f[k][()] for k in DATASETS}
        cfg = GenerateConfig.from_dict(attrs["config"])
        _check_invariants(path, d, attrs, cfg, len(f["sources"]), rep)
        if cfg.noise.model == "detector" and len(rep.problems) == n0:
            _check_detector_inputs(path, d, attrs, cfg, [_text(x) for x in f["sources"][()]], rep)
        if "vertices" in f:
            sel = np.unique(np.linspace(0, N - 1, min(N, 8)).astype(int))
            v = f["vertices"][sel].astype(np.float32)
            if not np.isfinite(v).all():
                rep.problems.append(f"{path}: vertices contain NaN or inf")
        if model is not False:
            _check_model(path, f, d, attrs, cfg, model, model_samples, rep)
        rep.shards += 1
        rep.samples += N


def _check_attrs(path, a, man, rep):
    missing = [k for k in REQUIRED_ATTRS if k not in a]
    if missing:
        rep.problems.append(f"{path}: missing attributes {missing}")
        return
    if a["schema_version"] != SCHEMA_VERSION or a["format"] != FORMAT:
        rep.problems.append(f"{path}: format {a['format']!r} v{a['schema_version']}, "
                            f"expected {FORMAT!r} v{SCHEMA_VERSION}")
    if GenerateConfig.from_dict(a["config"]).hash != a["config_hash"]:
        rep.problems.append(f"{path}: config_hash does not match the stored config")
    if man is not None:
        s = man["shard"]
        for k, want in (("config_hash", man["config_hash"]), ("plan_hash", man["plan_hash"]),
                        ("shard_index", s["index"]), ("first_sample", s["first_sample"]),
                        ("num_samples", s["num_samples"]), ("total_samples", man["num_samples"])):
            if a[k] != want:
                rep.problems.append(f"{path}: attribute {k} = {a[k]!r}, the manifest says {want!r}")


def _check_schema(path, f, a, N, K, rep):
    for name, (dtype, _) in DATASETS.items():
        if name not in f:
            rep.problems.append(f"{path}: dataset {name!r} missing")
            continue
        shape = expected_shape(name, N, K)
        ds = f[name]
        if ds.shape != shape or ds.dtype != np.dtype(dtype):
            rep.problems.append(f"{path}: {name} is {ds.dtype}{ds.shape}, expected {dtype}{shape}")
    if "sources" not in f:
        rep.problems.append(f"{path}: dataset 'sources' missing")
    cfg = a["config"]
    if cfg["vertices"] != "none":
        v = f.get("vertices")
        if (v is None or v.dtype != np.dtype(cfg["vertices"]) or v.ndim != 3
                or v.shape != expected_shape("vertices", N, K, v.shape[1])):
            rep.problems.append(f"{path}: vertices missing or not {cfg['vertices']} (N, V, 3)")
        elif v.chunks != (1,) + v.shape[1:]:
            rep.problems.append(f"{path}: vertices are not stored one sample per chunk ({v.chunks})")
    if cfg["silhouettes"]:
        s = f.get("silhouette")
        size = int(a["crop_size"])
        want = expected_shape("silhouette", N, K, crop_size=size)
        if s is None or s.shape != want or s.dtype != np.uint8:
            rep.problems.append(f"{path}: silhouette missing or not uint8 (N, {want[1]}, {want[2]})")
    if cfg["images"] != "none" and "images" not in f:
        rep.problems.append(f"{path}: images missing")


def _check_invariants(path, d, a, cfg, num_sources, rep):
    for k, v in d.items():
        if v.dtype.kind == "f" and not np.isfinite(v).all():
            rep.problems.append(f"{path}: {k} contains NaN or inf")
            return
    err = np.abs(project(d["keypoints_3d"], d["camera"]) - d["keypoints_2d_target"]).max()
    rep.max_reprojection_px = max(rep.max_reprojection_px, float(err))
    if err > REPROJECTION_TOL_PX:
        rep.problems.append(f"{path}: keypoints_3d re-projected through camera miss keypoints_2d_target "
                            f"by {err:.2e} px")
    if np.abs(d["joints_3d"][:, 0]).max() > 1e-5:
        rep.problems.append(f"{path}: joints_3d are not root-relative (pelvis off the origin)")
    if (d["camera"][:, 0] <= 0).any():
        rep.problems.append(f"{path}: camera scale s <= 0")
    vis = d["keypoints_2d"][..., 2]
    if np.abs(d["keypoints_2d"][..., :2][vis == 0]).max(initial=0) > 0:
        rep.problems.append(f"{path}: dropped keypoints carry coordinates")
    n = cfg.noise
    if n.model != "detector" and not np.isin(vis, (0.0, 1.0)).all():
        rep.problems.append(f"{path}: keypoint visibility outside {{0, 1}}")
    if n.model == "none" or (n.model == "gaussian" and n.std_px == 0 and n.outlier_prob == 0):
        diff = np.abs(d["keypoints_2d"][..., :2] - d["keypoints_2d_target"])[vis == 1]
        if diff.max(initial=0) > 1e-4:
            rep.problems.append(f"{path}: input keypoints differ from the targets although noise is off")
    lo = np.radians([cfg.rotation.roll_deg[0], cfg.rotation.pitch_deg[0], cfg.rotation.yaw_deg[0]]) - 1e-5
    hi = np.radians([cfg.rotation.roll_deg[1], cfg.rotation.pitch_deg[1], cfg.rotation.yaw_deg[1]]) + 1e-5
    g = d["global_rotation"]
    if ((g < lo) | (g > hi)).any():
        rep.problems.append(f"{path}: global_rotation outside the configured ranges")
    if ((d["source_id"] < 0) | (d["source_id"] >= num_sources)).any() or (d["frame_index"] < 0).any():
        rep.problems.append(f"{path}: source_id or frame_index out of range")
    if not np.isin(d["gender"], (0, 1, 2)).all():
        rep.problems.append(f"{path}: gender codes outside {{0, 1, 2}}")
    first = int(a["first_sample"])
    want = R.sample_key(int(a["seed"]), np.arange(first, first + len(d["seed"])))
    if not np.array_equal(d["seed"], want):
        rep.problems.append(f"{path}: per-sample seeds do not match (seed, global index): samples out of place")


def _text(x):
    return x.decode() if isinstance(x, bytes) else str(x)


def _check_detector_inputs(path, d, a, cfg, sources, rep):
    """Detector-like inputs are a pure function of stored arrays: recompute them and compare."""
    from ..detector_noise import apply
    kp = d["keypoints_2d"]
    if (kp[..., 2] < 0).any() or (kp[..., 2] > 1).any():
        rep.problems.append(f"{path}: keypoint confidence outside [0, 1]")
        return
    seq = R.sequence_key(cfg.seed, [sources[i] for i in d["source_id"]])
    want = apply(d["seed"], seq, d["keypoints_2d_target"], d["keypoints_3d"], d["joints_3d"],
                 list(a["keypoint_names"]), a["keypoint_set"], int(a["crop_size"]), cfg.noise.detector).keypoints
    err = np.abs(want - kp).max(initial=0)
    if err > 1e-4:
        rep.problems.append(f"{path}: keypoints_2d differ from the detector-noise recipe recomputed from the "
                            f"shard's targets, seeds and sequences by up to {err:.2e}")


def _load_checker(attrs, cfg, model):
    """Bodies to recompute samples with, or None (with the reason) when they would not be the same model."""
    from smpl_layer import BodyModelError

    from ..bodies import load_bodies
    spec = model or cfg.body.model
    try:
        bodies = load_bodies(spec, cfg.body.gendered, cfg.body.keypoints, cfg.body.keypoint_regressor)
    except (BodyModelError, OSError, ValueError) as e:
        return None, f"cannot load body model {spec!r} to recompute samples ({e})"
    stored = attrs.get("body_models", {})
    for g, m in bodies.models.items():
        if g in stored and stored[g]["sha256"] != m.sha256:
            return None, f"body model {spec!r} ({g}) differs from the one the dataset was made with"
    return bodies, None


_CHECKERS = {}


def _check_model(path, f, d, attrs, cfg, model, count, rep):
    key = (model, attrs["config_hash"])
    if key not in _CHECKERS:
        _CHECKERS[key] = _load_checker(attrs, cfg, model)
        if _CHECKERS[key][1]:
            rep.notes.append(_CHECKERS[key][1] + ": forward checks skipped")
    bodies, why = _CHECKERS[key]
    if bodies is None:
        return
    N = len(d["pose"])
    sel = np.unique(np.linspace(0, N - 1, min(N, count)).astype(int))
    codes = {v: k for k, v in GENDER_CODES.items()}
    worst = 0.0
    for code in np.unique(d["gender"][sel]):
        s = sel[d["gender"][sel] == code]
        m = bodies.for_gender(codes[int(code)])
        nb = min(10, m.num_betas)
        with_v = "vertices" in f
        out = m(d["pose"][s], d["betas"][s, :nb], d["trans"][s], return_vertices=with_v)
        worst = max(worst, float(np.abs(out.joints - d["joints_3d"][s]).max()))
        kp = m.keypoints(d["pose"][s], d["betas"][s, :nb], d["trans"][s], bodies.keypoints)
        worst = max(worst, float(np.abs(kp - d["keypoints_3d"][s]).max()))
        if with_v:
            tol = 2e-3 if f["vertices"].dtype == np.float16 else MODEL_TOL_M
            verr = float(np.abs(out.vertices - f["vertices"][s].astype(np.float32)).max())
            if verr > tol:
                rep.problems.append(f"{path}: stored vertices differ from the model's by {verr:.2e} m")
    rep.max_model_error_m = worst if np.isnan(rep.max_model_error_m) else max(rep.max_model_error_m, worst)
    if worst > MODEL_TOL_M:
        rep.problems.append(f"{path}: pose/betas/trans do not reproduce joints_3d / keypoints_3d ({worst:.2e} m)")
