"""Generation configuration: typed dataclasses whose defaults are the paper's recipe.

Everything that changes the bytes of a dataset lives here (and is stored in every
shard as JSON); how the work is run (output folder, workers, job partition) does not,
so the same config and seed give the same shards however they are produced.
Load order: defaults < YAML file (same nesting as ``to_dict``) < command-line flags.
"""
import hashlib
import json
import math
import os
import typing
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Tuple, Union

from typed_config import OMIT_DEFAULT, ConfigError, coerce, from_dict, to_dict, unknown_key, yaml_error

from .detector_noise import TYPES as KEYPOINT_TYPES
from .detector_noise import default_rates

PRIMITIVES = ("walk", "run", "squat", "reach", "wave", "sit", "kick", "turn")
KEYPOINT_SETS = ("coco17", "smpl24", "h36m17")
SPLITS = ("train", "val", "test")
BVH_SKELETONS = ("auto", "cmu-mb", "cmu-3dsmax", "cmu-daz")  # synth.motion.bvh.skeletons.BUILTIN and auto


@dataclass
class PoseVarietyConfig:
    """Extra poses around the real clips of a motion-file or cmu source (off by default: not in the paper)."""
    mirror: bool = False                      # add each clip's left/right mirror image, "NAME~mirror"
    perturbed_copies: int = 0                 # copies of each clip with smooth perturbations, "NAME~perturbed-K"
    perturbation_deg: float = 20.0            # their per-joint std, degrees, kept within the joint limits
    random_poses: int = 0                     # frames of random poses within the joint limits (train split)
    seed: Optional[int] = None                # None: the run's seed


@dataclass
class SourceConfig:
    kind: str = "procedural"                  # procedural | amass | motion-file | cmu (the shipped CMU set) | bvh
    fps: float = 10.0                         # samples per second of motion (time-based subsampling)
    amass_root: Optional[str] = None
    split: Optional[str] = None               # train | val | test (AMASS: official; motion files: per clip) | all
    subsets: List[str] = field(default_factory=list)          # include only these AMASS subsets
    exclude_subsets: List[str] = field(default_factory=list)
    primitives: List[str] = field(default_factory=lambda: list(PRIMITIVES))
    procedural_sequences: int = 1000
    procedural_seed: Optional[int] = None     # None: the run's seed
    duration_s: Tuple[float, float] = (2.0, 6.0)
    perturbation_deg: float = 6.0             # std of the smooth per-joint perturbations
    motion_file: Optional[str] = None         # motion-file: a motion-set .npz (synth.motion.motion_file)
    bvh_root: Optional[str] = None            # bvh: a folder of *.bvh files (synth.motion.bvh)
    bvh_skeleton: str = "auto"                # bvh: auto | cmu-mb | cmu-3dsmax | cmu-daz | a YAML skeleton map
    pose_variety: PoseVarietyConfig = field(default_factory=PoseVarietyConfig)  # motion-file and cmu only


@dataclass
class BodyConfig:
    model: str = "open"                       # open | a model file | a model folder
    gendered: bool = True                     # use male/female files when the model provides them
    betas: str = "auto"                       # auto (keep for user models, sample for open) | keep | sample
    betas_std: float = 1.0
    betas_clip: float = 3.0
    keypoints: str = "coco17"                 # coco17 | smpl24 | h36m17
    keypoint_regressor: Optional[str] = None  # (K, V) .npy for a set the model file lacks


@dataclass
class RotationConfig:
    """Degrees, about the camera axes, around the canonical upright camera-facing orientation."""
    roll_deg: Tuple[float, float] = (-30.0, 30.0)    # about the optical axis z
    pitch_deg: Tuple[float, float] = (-30.0, 30.0)   # about the image's horizontal axis x
    yaw_deg: Tuple[float, float] = (-60.0, 60.0)     # about the image's vertical axis y


@dataclass
class CropConfig:
    size: int = 224
    margin: float = 0.1   # fraction of the crop left on each side of the keypoints' box


@dataclass
class JitterConfig:
    """The paper's crop-level similarity, applied to inputs, targets and camera alike."""
    shift_px: float = 20.0
    scale: Tuple[float, float] = (0.9, 1.1)


@dataclass
class DetectorNoiseConfig:
    """Detector-like 2D errors (noise.model detector; docs/synth.md "Detector-like 2D errors").

    Rates are per keypoint type (synth.detector_noise.TYPES; Pose2Mesh's by default), radii
    on the COCO OKS scale of the person: good within the ``good_ks`` radius, jitter between
    it and ``jitter_ks``'s, miss between that and ``miss_ks``'s."""
    area_factor: float = 0.53                 # s^2 / the person's box area (COCO: segment area ~0.5-0.6 of it)
    good_ks: float = 0.85
    jitter_ks: float = 0.50
    miss_ks: float = 0.10
    jitter_rate: Dict[str, float] = field(default_factory=lambda: default_rates()["jitter"])
    miss_rate: Dict[str, float] = field(default_factory=lambda: default_rates()["miss"])
    swap_rate: Dict[str, float] = field(default_factory=lambda: default_rates()["swap"])  # per L/R pair
    jitter_scale: float = 1.0                 # multiplies every jitter rate
    miss_scale: float = 1.0                   # multiplies every miss rate
    swap_scale: float = 1.0                   # multiplies every swap rate
    bias: float = 0.5                         # per-sequence bias: at most this fraction of the good radius
    truncation_prob: float = 0.1              # share of crops cut at a border
    truncation_cut: Tuple[float, float] = (0.1, 0.5)   # fraction of the keypoints' box beyond the border
    truncation_sides: Tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.4)  # left, right, top, bottom
    occlusion_rate_factor: float = 2.0        # self-occluded keypoints: jitter and miss rates times this
    occlusion_missing_prob: float = 0.2       # self-occluded keypoints: chance of being missing
    clean_prob: float = 0.0                   # share of samples left exact, confidence 1 (ground-truth 2D)
    face_absent_prob: float = 0.1             # share of samples without nose, eyes, ears
    head_absent_prob: float = 0.1             # share without neck and head (sets that have them)
    dropout_prob: float = 0.03                # any keypoint missing at random (WHAM masks 3%)
    confidence_factor: Tuple[float, float] = (0.7, 1.0)  # per-sample factor on the OKS of the error
    confidence_noise: float = 0.05            # std of the per-keypoint score noise


NOISE_MODELS = ("none", "gaussian", "detector")


@dataclass
class NoiseConfig:
    """Corruption of the input keypoints only (off by default: not in the paper).

    model gaussian (the default; its parameters all 0 leave the inputs exact) uses std_px ..
    dropout_prob; detector uses ``detector``; none feeds the exact keypoints. ``model`` and
    ``detector`` appear in the stored config only when they differ from their defaults, so
    the datasets of configs without them keep their bytes."""
    model: str = field(default="gaussian", metadata={OMIT_DEFAULT: True})  # none | gaussian | detector
    std_px: float = 0.0
    per_keypoint: str = "uniform"   # uniform | coco_oks (std scaled by the COCO OKS sigmas)
    outlier_prob: float = 0.0
    outlier_px: float = 25.0
    dropout_prob: float = 0.0
    detector: DetectorNoiseConfig = field(default_factory=DetectorNoiseConfig, metadata={OMIT_DEFAULT: True})


@dataclass
class GenerateConfig:
    seed: int = 0
    num_samples: Optional[int] = None   # None: every subsampled frame of the source once
    samples_per_shard: int = 4096
    vertices: str = "float16"           # none | float16 | float32
    silhouettes: bool = False           # needs synth.render (offscreen EGL)
    images: str = "none"                # none | rgb (needs synth.render)
    background_dir: Optional[str] = None  # images: folder of background photos (else synthetic only)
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

    def replace(self, dotted: str, value: Any) -> None:
        """Set ``section.key`` (or ``key``) from an override, coerced to the field's type."""
        parts = dotted.split(".")
        obj = self
        for p in parts[:-1]:
            obj = getattr(obj, p)
        hints = typing.get_type_hints(type(obj))
        if parts[-1] not in hints:
            raise unknown_key(type(obj), parts[-1], ".".join(parts[:-1]))
        setattr(obj, parts[-1], coerce(hints[parts[-1]], value, dotted))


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
