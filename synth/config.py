"""Generation configuration: typed dataclasses whose defaults are the paper's recipe.

Everything that changes the bytes of a dataset lives here (and is stored in every
shard as JSON); how the work is run (output folder, workers, job partition) does not,
so the same config and seed give the same shards however they are produced.
Load order: defaults < YAML file (same nesting as ``to_dict``) < command-line flags and
``key.sub=value`` overrides. Each field's ``setting`` help is what ``xformer generate --help`` lists.
"""
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Tuple, Union

from typed_config import OMIT_DEFAULT, ConfigError, from_dict, setting, to_dict, yaml_error

from .detector_noise import TYPES as KEYPOINT_TYPES
from .detector_noise import default_rates

PRIMITIVES = ("walk", "run", "squat", "reach", "wave", "sit", "kick", "turn")
KEYPOINT_SETS = ("coco17", "smpl24", "h36m17")
SPLITS = ("train", "val", "test")
BVH_SKELETONS = ("auto", "cmu-mb", "cmu-3dsmax", "cmu-daz")  # synth.motion.bvh.skeletons.BUILTIN and auto


@dataclass
class PoseVarietyConfig:
    """Extra poses around the real clips of a motion-file or cmu source (off by default: not in the paper)."""
    mirror: bool = setting(False, "add each clip's left/right mirror image, NAME~mirror")
    perturbed_copies: int = setting(0, "copies of each clip with smooth per-joint perturbations, NAME~perturbed-K")
    perturbation_deg: float = setting(20.0, "std of those perturbations, degrees, kept within the joint limits")
    random_poses: int = setting(0, "frames of random poses within the joint limits (train split)")
    seed: Optional[int] = setting(None, "null: the run's seed")


@dataclass
class SourceConfig:
    kind: str = setting("procedural", "procedural | amass | motion-file | cmu (the shipped CMU motions) | bvh")
    fps: float = setting(10.0, "samples per second of motion (time-based subsampling)")
    amass_root: Optional[str] = setting(None, "amass: the AMASS folder")
    split: Optional[str] = setting(None, "train | val | test (AMASS: the official split; motion files: their "
                                         "clips') | all")
    subsets: List[str] = setting(default_factory=list, help="comma-separated AMASS subsets to include")
    exclude_subsets: List[str] = setting(default_factory=list, help="comma-separated AMASS subsets to leave out")
    primitives: List[str] = setting(default_factory=lambda: list(PRIMITIVES),
                                    help="procedural: comma-separated primitives")
    procedural_sequences: int = setting(1000, "procedural: number of sequences")
    procedural_seed: Optional[int] = setting(None, "procedural: null: the run's seed")
    duration_s: Tuple[float, float] = setting((2.0, 6.0), "procedural sequence length, seconds [min, max]")
    perturbation_deg: float = setting(6.0, "procedural: std of the smooth per-joint perturbations, degrees")
    motion_file: Optional[str] = setting(None, "motion-file: a motion-set .npz (tools.build_motion_set)")
    bvh_root: Optional[str] = setting(None, "bvh: a folder of BVH files (every *.bvh below it)")
    bvh_skeleton: str = setting("auto", "bvh: auto (detected from the joint names) | cmu-mb | cmu-3dsmax | "
                                        "cmu-daz | a YAML skeleton map")
    pose_variety: PoseVarietyConfig = field(default_factory=PoseVarietyConfig)  # motion-file and cmu only


@dataclass
class BodyConfig:
    model: str = setting("open", "open | a model file | a model folder")
    gendered: bool = setting(True, "male/female files when the model provides them (false: the neutral model)")
    betas: str = setting("auto", "auto (keep for user models, sample for open) | keep (the sequences' own) | "
                                 "sample (a shape per sequence)")
    betas_std: float = setting(1.0, "std of the sampled betas")
    betas_clip: float = setting(3.0, "sampled betas clipped to +- this many std")
    keypoints: str = setting("coco17", "2D input keypoint set: " + " | ".join(KEYPOINT_SETS))
    keypoint_regressor: Optional[str] = setting(None, "(K, V) .npy regressor for a set the model file lacks")


@dataclass
class RotationConfig:
    """Degrees, about the camera axes, around the canonical upright camera-facing orientation."""
    roll_deg: Tuple[float, float] = setting((-30.0, 30.0), "about the optical axis z, degrees [lo, hi]")
    pitch_deg: Tuple[float, float] = setting((-30.0, 30.0), "about the image's horizontal axis x, degrees [lo, hi]")
    yaw_deg: Tuple[float, float] = setting((-60.0, 60.0), "about the image's vertical axis y, degrees [lo, hi]")


@dataclass
class CropConfig:
    size: int = setting(224, "crop side, pixels")
    margin: float = setting(0.1, "fraction of the crop left on each side of the keypoints' box")


@dataclass
class JitterConfig:
    """The paper's crop-level similarity, applied to inputs, targets and camera alike."""
    shift_px: float = setting(20.0, "shift range +-, pixels")
    scale: Tuple[float, float] = setting((0.9, 1.1), "scale range [lo, hi]")


@dataclass
class DetectorNoiseConfig:
    """Detector-like 2D errors (noise.model detector; docs/synth.md "Detector-like 2D errors").

    Rates are per keypoint type (synth.detector_noise.TYPES; Pose2Mesh's by default), radii
    on the COCO OKS scale of the person: good within the ``good_ks`` radius, jitter between
    it and ``jitter_ks``'s, miss between that and ``miss_ks``'s."""
    area_factor: float = setting(0.53, "s^2 / the person's box area (COCO: segment area ~0.5-0.6 of it)")
    good_ks: float = setting(0.85, "OKS of the good radius")
    jitter_ks: float = setting(0.50, "OKS of the jitter radius")
    miss_ks: float = setting(0.10, "OKS of the miss radius")
    jitter_rate: Dict[str, float] = setting(default_factory=lambda: default_rates()["jitter"],
                                            help="per keypoint type")
    miss_rate: Dict[str, float] = setting(default_factory=lambda: default_rates()["miss"], help="per keypoint type")
    swap_rate: Dict[str, float] = setting(default_factory=lambda: default_rates()["swap"],
                                          help="per keypoint type, of its left/right pair")
    jitter_scale: float = setting(1.0, "multiplies every jitter rate")
    miss_scale: float = setting(1.0, "multiplies every miss rate")
    swap_scale: float = setting(1.0, "multiplies every swap rate")
    bias: float = setting(0.5, "per-sequence bias: at most this fraction of the good radius")
    truncation_prob: float = setting(0.1, "share of crops cut at a border")
    truncation_cut: Tuple[float, float] = setting((0.1, 0.5), "fraction of the keypoints' box beyond the border")
    truncation_sides: Tuple[float, float, float, float] = setting((0.2, 0.2, 0.2, 0.4),
                                                                  "weights of left, right, top, bottom")
    occlusion_rate_factor: float = setting(2.0, "self-occluded keypoints: jitter and miss rates times this")
    occlusion_missing_prob: float = setting(0.2, "self-occluded keypoints: chance of being missing")
    clean_prob: float = setting(0.0, "share of samples left exact with confidence 1, as ground-truth 2D")
    face_absent_prob: float = setting(0.1, "share of samples without nose, eyes, ears")
    head_absent_prob: float = setting(0.1, "share without neck and head (sets that have them)")
    dropout_prob: float = setting(0.03, "chance any keypoint is missing at random (WHAM masks 3%)")
    confidence_factor: Tuple[float, float] = setting((0.7, 1.0), "per-sample factor on the OKS of the error")
    confidence_noise: float = setting(0.05, "std of the per-keypoint score noise")


NOISE_MODELS = ("none", "gaussian", "detector")


@dataclass
class NoiseConfig:
    """Corruption of the input keypoints only (off by default: not in the paper).

    model gaussian (the default; its parameters all 0 leave the inputs exact) uses std_px ..
    dropout_prob; detector uses ``detector``; none feeds the exact keypoints. ``model`` and
    ``detector`` appear in the stored config only when they differ from their defaults, so
    the datasets of configs without them keep their bytes."""
    model: str = setting("gaussian", "gaussian (std_px .. dropout_prob) | detector (noise.detector.*; "
                                     "--detector-noise) | none (exact inputs)", **{OMIT_DEFAULT: True})
    std_px: float = setting(0.0, "gaussian: input keypoint noise std, pixels")
    per_keypoint: str = setting("uniform", "gaussian: uniform | coco_oks (std scaled by the COCO OKS sigmas)")
    outlier_prob: float = setting(0.0, "gaussian: chance a keypoint is an outlier")
    outlier_px: float = setting(25.0, "gaussian: outlier offset std, pixels")
    dropout_prob: float = setting(0.0, "gaussian: input keypoint dropout probability")
    detector: DetectorNoiseConfig = field(default_factory=DetectorNoiseConfig, metadata={OMIT_DEFAULT: True})


@dataclass
class GenerateConfig:
    seed: int = setting(0, "the run's seed (same config and seed, same shards)")
    num_samples: Optional[int] = setting(None, "null: every subsampled frame of the source once")
    samples_per_shard: int = setting(4096, "samples in each shard file")
    vertices: str = setting("float16", "stored vertices: none | float16 | float32")
    silhouettes: bool = setting(False, "store bit-packed silhouettes (needs synth.render, offscreen EGL)")
    images: str = setting("none", "none | rgb: store JPEG RGB renders (needs synth.render)")
    background_dir: Optional[str] = setting(None, "images rgb: photos to crop backgrounds from, 75% of the time "
                                                  "(null: synthetic only)")
    source: SourceConfig = field(default_factory=SourceConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    rotation: RotationConfig = field(default_factory=RotationConfig)
    crop: CropConfig = field(default_factory=CropConfig)
    jitter: JitterConfig = field(default_factory=JitterConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)

    def to_dict(self) -> dict:
        """The config as plain nested dicts and lists (the YAML and shard-JSON form)."""
        return to_dict(self)

    def to_json(self) -> str:
        """Canonical JSON (sorted keys, no spaces): what ``hash`` hashes."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @property
    def hash(self) -> str:
        """sha256 hex digest of ``to_json``."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    @property
    def needs_vertices(self) -> bool:
        """Whether any output (stored vertices, silhouettes, images) needs the posed mesh."""
        return self.vertices != "none" or self.silhouettes or self.images != "none"

    @classmethod
    def from_dict(cls, data: Optional[Mapping[str, Any]], where: str = "") -> "GenerateConfig":
        """A validated config from a ``to_dict``-shaped mapping; ``where`` prefixes the keys in errors."""
        cfg = from_dict(cls, data or {}, where)
        validate(cfg)
        return cfg


def load_yaml(path: Union[str, os.PathLike]) -> GenerateConfig:
    """The config of a YAML file over the defaults, not yet validated (flags apply first)."""
    import yaml
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config file ({e.strerror})") from e
    except yaml.YAMLError as e:
        raise yaml_error(path, e) from None
    try:
        return from_dict(GenerateConfig, data or {})  # validated once the flags are applied
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def _range(key, r, lo=-math.inf, hi=math.inf):
    if not (lo <= r[0] <= r[1] <= hi):
        raise ConfigError(f"{key}: expected lo <= hi within [{lo}, {hi}], got {list(r)}")


def validate(cfg: GenerateConfig) -> GenerateConfig:
    """Raise ConfigError naming the first invalid key; returns ``cfg``."""
    def need(cond, msg):
        if not cond:
            raise ConfigError(msg)
    s, b = cfg.source, cfg.body
    need(cfg.samples_per_shard >= 1, f"samples_per_shard must be >= 1, got {cfg.samples_per_shard}")
    need(cfg.num_samples is None or cfg.num_samples >= 1, f"num_samples must be >= 1, got {cfg.num_samples}")
    need(cfg.vertices in ("none", "float16", "float32"),
         f"vertices must be none, float16 or float32, got {cfg.vertices!r}")
    need(cfg.images in ("none", "rgb"), f"images must be none or rgb, got {cfg.images!r}")
    need(0 <= cfg.seed < 2 ** 63, f"seed must be in [0, 2^63), got {cfg.seed}")
    need(s.kind in ("procedural", "amass", "motion-file", "cmu", "bvh"),
         f"source.kind must be procedural, amass, motion-file, cmu or bvh, got {s.kind!r}")
    need(s.fps > 0 and math.isfinite(s.fps), f"source.fps must be > 0, got {s.fps}")
    need(s.kind != "amass" or s.amass_root, "source.kind amass needs source.amass_root (--amass-root DIR)")
    need(s.kind != "bvh" or s.bvh_root, "source.kind bvh needs source.bvh_root (--bvh-root DIR)")
    need(s.bvh_skeleton in BVH_SKELETONS or s.bvh_skeleton.endswith((".yaml", ".yml")),
         f"source.bvh_skeleton must be one of {', '.join(BVH_SKELETONS)} or a .yaml skeleton map, "
         f"got {s.bvh_skeleton!r}")
    need(s.split in (None, "all") + SPLITS, f"source.split must be one of {SPLITS} or all, got {s.split!r}")
    need(s.kind != "motion-file" or s.motion_file,
         "source.kind motion-file needs source.motion_file (--motion-file PATH)")
    need(s.kind != "cmu" or not s.motion_file,
         "source.motion_file is for source.kind motion-file; cmu reads the shipped set")
    v = s.pose_variety
    need(0 <= v.perturbed_copies < 1024, f"source.pose_variety.perturbed_copies must be in [0, 1023], "
                                          f"got {v.perturbed_copies}")
    need(v.random_poses >= 0 and v.perturbation_deg >= 0,
         "source.pose_variety.random_poses and perturbation_deg must be >= 0")
    need(s.kind in ("motion-file", "cmu") or PoseVarietyConfig() == v,
         f"source.pose_variety is an option of the motion-file and cmu sources, not of {s.kind!r}")
    bad = [p for p in s.primitives if p not in PRIMITIVES]
    need(not bad, f"source.primitives: unknown {bad}; known: {list(PRIMITIVES)}")
    need(len(s.primitives) > 0, "source.primitives must not be empty")
    need(s.procedural_sequences >= 1, f"source.procedural_sequences must be >= 1, got {s.procedural_sequences}")
    _range("source.duration_s", s.duration_s, 0.0)
    need(s.duration_s[0] > 0, f"source.duration_s must be > 0, got {list(s.duration_s)}")
    need(s.perturbation_deg >= 0, f"source.perturbation_deg must be >= 0, got {s.perturbation_deg}")
    need(b.betas in ("auto", "keep", "sample"), f"body.betas must be auto, keep or sample, got {b.betas!r}")
    need(b.betas_std >= 0 and b.betas_clip > 0, "body.betas_std must be >= 0 and body.betas_clip > 0")
    need(b.keypoints in KEYPOINT_SETS, f"body.keypoints must be one of {KEYPOINT_SETS}, got {b.keypoints!r}")
    r = cfg.rotation
    _range("rotation.roll_deg", r.roll_deg, -180, 180)
    _range("rotation.pitch_deg", r.pitch_deg, -90, 90)
    _range("rotation.yaw_deg", r.yaw_deg, -180, 180)
    need(cfg.crop.size >= 8, f"crop.size must be >= 8, got {cfg.crop.size}")
    need(0 <= cfg.crop.margin < 0.5, f"crop.margin must be in [0, 0.5), got {cfg.crop.margin}")
    need(cfg.jitter.shift_px >= 0, f"jitter.shift_px must be >= 0, got {cfg.jitter.shift_px}")
    _range("jitter.scale", cfg.jitter.scale, 1e-3)
    n = cfg.noise
    need(n.std_px >= 0 and n.outlier_px >= 0, "noise.std_px and noise.outlier_px must be >= 0")
    need(n.per_keypoint in ("uniform", "coco_oks"),
         f"noise.per_keypoint must be uniform or coco_oks, got {n.per_keypoint!r}")
    for k in ("outlier_prob", "dropout_prob"):
        need(0 <= getattr(n, k) <= 1, f"noise.{k} must be in [0, 1], got {getattr(n, k)}")
    need(n.model in NOISE_MODELS, f"noise.model must be one of {', '.join(NOISE_MODELS)}, got {n.model!r}")
    gaussian = NoiseConfig(model=n.model, detector=n.detector)
    need(n.model == "gaussian" or n == gaussian,
         f"noise.std_px, per_keypoint, outlier_prob, outlier_px and dropout_prob are the gaussian model's; "
         f"noise.model {n.model} does not use them")
    need(n.model == "detector" or n.detector == DetectorNoiseConfig(),
         f"noise.detector is the detector model's; noise.model {n.model} does not use it (--detector-noise)")
    _validate_detector(n.detector, need)
    return cfg


def _validate_detector(d: DetectorNoiseConfig, need) -> None:
    need(1 > d.good_ks > d.jitter_ks > d.miss_ks > 0,
         f"noise.detector: expected 1 > good_ks > jitter_ks > miss_ks > 0, got {d.good_ks}, {d.jitter_ks}, "
         f"{d.miss_ks}")
    need(d.area_factor > 0, f"noise.detector.area_factor must be > 0, got {d.area_factor}")
    for name in ("jitter_rate", "miss_rate", "swap_rate"):
        rates = getattr(d, name)
        unknown = sorted(set(rates) - set(KEYPOINT_TYPES))
        need(not unknown, f"noise.detector.{name}: unknown keypoint types {unknown}; known: {list(KEYPOINT_TYPES)}")
        absent = [t for t in KEYPOINT_TYPES if t not in rates]
        need(not absent, f"noise.detector.{name}: give a rate for every keypoint type; missing {absent}")
        bad = {t: r for t, r in rates.items() if not 0 <= r <= 1}
        need(not bad, f"noise.detector.{name}: rates must be in [0, 1], got {bad}")
    for name in ("jitter_scale", "miss_scale", "swap_scale", "bias", "occlusion_rate_factor", "confidence_noise"):
        need(getattr(d, name) >= 0, f"noise.detector.{name} must be >= 0, got {getattr(d, name)}")
    for name in ("truncation_prob", "occlusion_missing_prob", "clean_prob", "face_absent_prob", "head_absent_prob",
                 "dropout_prob"):
        need(0 <= getattr(d, name) <= 1, f"noise.detector.{name} must be in [0, 1], got {getattr(d, name)}")
    _range("noise.detector.truncation_cut", d.truncation_cut, 0.0, 1.0)
    need(min(d.truncation_sides) >= 0 and sum(d.truncation_sides) > 0,
         f"noise.detector.truncation_sides must be >= 0 with a positive sum, got {list(d.truncation_sides)}")
    _range("noise.detector.confidence_factor", d.confidence_factor, 0.0, 1.0)
    need(d.confidence_factor[1] > 0, "noise.detector.confidence_factor must not be all 0")
