"""`xformer generate`: motion (procedural or AMASS) -> augmented keypoint samples -> HDF5 shards.

Defaults are the paper's recipe; a YAML file (--config) and then flags override them.
"""
import os
import sys

from smpl_layer import BodyModelError
from synth.config import KEYPOINT_SETS, PRIMITIVES, SPLITS, ConfigError, GenerateConfig, load_yaml, validate

#: generate needs OpenCV only for its render options (the render extra brings it too)
EXTRA_OF_MODULE = {"cv2": "render"}

# flag dest -> config key; only flags given on the command line override the config
OVERRIDES = {
    "source": "source.kind", "amass_root": "source.amass_root", "fps": "source.fps", "split": "source.split",
    "subsets": "source.subsets", "exclude_subsets": "source.exclude_subsets", "primitives": "source.primitives",
    "procedural_sequences": "source.procedural_sequences", "procedural_seed": "source.procedural_seed",
    "duration": "source.duration_s", "perturbation": "source.perturbation_deg",
    "motion_file": "source.motion_file", "mirror": "source.pose_variety.mirror",
    "perturbed_copies": "source.pose_variety.perturbed_copies",
    "pose_perturbation": "source.pose_variety.perturbation_deg", "random_poses": "source.pose_variety.random_poses",
    "variety_seed": "source.pose_variety.seed", "bvh_root": "source.bvh_root", "bvh_skeleton": "source.bvh_skeleton",
    "model": "body.model", "gendered": "body.gendered", "betas": "body.betas", "betas_std": "body.betas_std",
    "keypoints": "body.keypoints", "keypoint_regressor": "body.keypoint_regressor",
    "roll": "rotation.roll_deg", "pitch": "rotation.pitch_deg", "yaw": "rotation.yaw_deg",
    "crop_size": "crop.size", "margin": "crop.margin", "shift_px": "jitter.shift_px", "scale": "jitter.scale",
    "noise_px": "noise.std_px", "noise_per_keypoint": "noise.per_keypoint", "outlier_prob": "noise.outlier_prob",
    "outlier_px": "noise.outlier_px", "dropout": "noise.dropout_prob", "noise_model": "noise.model",
    "vertices": "vertices", "silhouettes": "silhouettes", "images": "images", "num_samples": "num_samples",
    "samples_per_shard": "samples_per_shard", "seed": "seed", "background_dir": "background_dir",
}
# detector-noise flags (docs/synth.md "Detector-like 2D errors"); any of them turns the recipe on
DETECTOR_OVERRIDES = {
    "detector_jitter_scale": "jitter_scale", "detector_miss_scale": "miss_scale",
    "detector_swap_scale": "swap_scale", "detector_bias": "bias", "detector_truncation": "truncation_prob",
    "detector_occluded_missing": "occlusion_missing_prob", "detector_face_absent": "face_absent_prob",
    "detector_clean": "clean_prob",
    "detector_head_absent": "head_absent_prob", "detector_dropout": "dropout_prob",
}


def _int_at_least(lo):
    """argparse type: an integer >= lo, with a message that says what was given."""
    def parse(text):
        import argparse
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {v}")
        return v
    return parse


_positive_int = _int_at_least(1)
_nonneg_int = _int_at_least(0)


def add_arguments(p):
    S = None  # "not given": keeps the YAML / default value
    g = p.add_argument_group("run (not part of the dataset's identity)")
    g.add_argument("--out", required=True, help="output folder for shards and manifest")
    g.add_argument("--config", help="YAML file with generation settings (same keys as the shards' config)")
    g.add_argument("--workers", type=_positive_int, default=1, help="worker processes (default 1)")
    g.add_argument("--job-index", type=_nonneg_int, default=0, help="this array job's index (default 0)")
    g.add_argument("--job-count", type=_positive_int, default=1, help="number of array jobs (default 1)")
    g.add_argument("--strict", action="store_true", help="stop on the first unusable input file")
    g.add_argument("--overwrite", action="store_true", help="delete shards and manifests already in --out")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g = p.add_argument_group("dataset size and seed")
    g.add_argument("--num-samples", type=_positive_int, default=S, help="default: every subsampled frame once")
    g.add_argument("--samples-per-shard", type=_positive_int, default=S, help="default 4096")
    g.add_argument("--seed", type=_nonneg_int, default=S, help="default 0")
    g = p.add_argument_group("motion source")
    g.add_argument("--source", choices=["procedural", "amass", "motion-file", "cmu", "bvh"], default=S,
                   help="default procedural; cmu: the shipped CMU motions; motion-file: --motion-file PATH; "
                        "bvh: --bvh-root DIR")
    g.add_argument("--amass-root", default=S, metavar="DIR")
    g.add_argument("--fps", type=float, default=S, help="samples per second of motion (default 10)")
    g.add_argument("--split", choices=SPLITS + ("all",), default=S,
                   help="AMASS: the official split; motion files: their clips' split (default all)")
    g.add_argument("--motion-file", default=S, metavar="NPZ", help="a motion-set file (tools.build_motion_set)")
    g.add_argument("--bvh-root", default=S, metavar="DIR", help="a folder of BVH files (every *.bvh below it)")
    g.add_argument("--bvh-skeleton", default=S, metavar="MAP",
                   help="auto (default: detected from the joint names) | cmu-mb | cmu-3dsmax | cmu-daz | smpl | "
                        "FILE.yaml")
    g.add_argument("--subsets", default=S, help="comma-separated AMASS subsets to include")
    g.add_argument("--exclude-subsets", default=S, help="comma-separated AMASS subsets to leave out")
    g.add_argument("--primitives", default=S, help=f"comma-separated, from {','.join(PRIMITIVES)}")
    g.add_argument("--procedural-sequences", type=_positive_int, default=S, help="default 1000")
    g.add_argument("--procedural-seed", type=_nonneg_int, default=S, help="default: --seed")
    g.add_argument("--duration", type=float, nargs=2, default=S, metavar=("MIN", "MAX"),
                   help="procedural sequence length in seconds (default 2 6)")
    g.add_argument("--perturbation", type=float, default=S, help="procedural joint perturbation std, degrees")
    g = p.add_argument_group("pose variety (motion-file and cmu sources; default off)")
    g.add_argument("--mirror", action="store_const", const=True, default=S,
                   help="add each clip's left/right mirror image")
    g.add_argument("--perturbed-copies", type=_nonneg_int, default=S, metavar="N",
                   help="add N copies of each clip with smooth per-joint perturbations")
    g.add_argument("--pose-perturbation", type=float, default=S, metavar="DEG",
                   help="std of those perturbations, degrees (default 20)")
    g.add_argument("--random-poses", type=_nonneg_int, default=S, metavar="N",
                   help="add N random poses within the joint limits (train split)")
    g.add_argument("--variety-seed", type=_nonneg_int, default=S, help="default: --seed")
    g = p.add_argument_group("body")
    g.add_argument("--model", default=S, help="open (default) | model file | model folder")
    g.add_argument("--no-gendered", dest="gendered", action="store_const", const=False, default=S,
                   help="use the neutral model for every sequence")
    b = g.add_mutually_exclusive_group()
    b.add_argument("--keep-betas", dest="betas", action="store_const", const="keep", default=S,
                   help="use the sequences' own betas (default for user models)")
    b.add_argument("--sample-betas", dest="betas", action="store_const", const="sample",
                   help="sample a shape per sequence (default for the open model)")
    g.add_argument("--betas-std", type=float, default=S)
    g.add_argument("--keypoints", choices=KEYPOINT_SETS, default=S, help="2D input keypoint set (default coco17)")
    g.add_argument("--keypoint-regressor", default=S, metavar="NPY", help="(K, V) regressor for --keypoints")
    g = p.add_argument_group("augmentation (degrees, pixels)")
    for name, d in (("roll", "-30 30"), ("pitch", "-30 30"), ("yaw", "-60 60")):
        g.add_argument(f"--{name}", type=float, nargs=2, default=S, metavar=("LO", "HI"), help=f"default {d}")
    g.add_argument("--crop-size", type=_positive_int, default=S, help="default 224")
    g.add_argument("--margin", type=float, default=S, help="crop margin per side, fraction (default 0.1)")
    g.add_argument("--shift-px", type=float, default=S, help="jitter shift range +- (default 20)")
    g.add_argument("--scale", type=float, nargs=2, default=S, metavar=("LO", "HI"), help="default 0.9 1.1")
    g.add_argument("--noise-px", type=float, default=S, help="input keypoint noise std (default 0)")
    g.add_argument("--noise-per-keypoint", choices=["uniform", "coco_oks"], default=S)
    g.add_argument("--outlier-prob", type=float, default=S)
    g.add_argument("--outlier-px", type=float, default=S)
    g.add_argument("--dropout", type=float, default=S, help="input keypoint dropout probability (default 0)")
    _add_detector_arguments(p, S)
    g = p.add_argument_group("stored arrays")
    g.add_argument("--vertices", choices=["none", "float16", "float32"], default=S, help="default float16")
    g.add_argument("--silhouettes", action="store_const", const=True, default=S,
                   help="store bit-packed silhouettes (needs synth.render)")
    g.add_argument("--images", choices=["none", "rgb"], default=S, help="store JPEG RGB renders (needs synth.render)")
    g.add_argument("--background-dir", default=S, metavar="DIR",
                   help="with --images rgb: photos (jpg/png/...) to crop backgrounds from, 75%% of the time; "
                        "the rest are solid, gradient or noise (default: synthetic only)")


def _add_detector_arguments(p, S):
    g = p.add_argument_group("detector-like input errors (default off; docs/synth.md)")
    g.add_argument("--noise-model", choices=["none", "gaussian", "detector"], default=S,
                   help="input corruption: gaussian (default; the --noise-px .. --dropout flags, all 0 by "
                        "default), detector (the recipe below), none (exact inputs)")
    g.add_argument("--detector-noise", dest="noise_model", action="store_const", const="detector", default=S,
                   help="detector-like errors with their documented defaults (= --noise-model detector)")
    for flag, what in (("jitter-scale", "multiply the jitter rates (default 1)"),
                       ("miss-scale", "multiply the miss rates (default 1)"),
                       ("swap-scale", "multiply the left/right swap rates (default 1)"),
                       ("bias", "per-sequence bias, fraction of the good radius (default 0.5)"),
                       ("truncation", "share of crops cut at a border (default 0.1)"),
                       ("occluded-missing", "chance a self-occluded keypoint is missing (default 0.2)"),
                       ("clean", "share of samples left exact with confidence 1, as ground-truth 2D (default 0)"),
                       ("face-absent", "share of samples without face points (default 0.1)"),
                       ("head-absent", "share without neck and head, for sets that have them (default 0.1)"),
                       ("dropout", "chance any keypoint is missing (default 0.03)")):
        g.add_argument(f"--detector-{flag}", type=float, default=S, metavar="F", help=what)


def build_config(args):
    cfg = load_yaml(args.config) if args.config else GenerateConfig()
    for dest, key in OVERRIDES.items():
        v = getattr(args, dest, None)
        if v is not None:
            cfg.replace(key, v)
    detector = {k: getattr(args, dest) for dest, k in DETECTOR_OVERRIDES.items()
                if getattr(args, dest, None) is not None}
    if detector and getattr(args, "noise_model", None) is None:
        cfg.replace("noise.model", "detector")
    for k, v in detector.items():
        cfg.replace(f"noise.detector.{k}", v)
    if args.source is None and args.amass_root is not None and cfg.source.kind == "procedural":
        cfg.replace("source.kind", "amass")  # --amass-root alone means the AMASS source
    if args.source is None and args.motion_file is not None and cfg.source.kind == "procedural":
        cfg.replace("source.kind", "motion-file")
    if args.source is None and args.bvh_root is not None and cfg.source.kind == "procedural":
        cfg.replace("source.kind", "bvh")
    # paths are part of the dataset's identity: make them absolute, so that a rerun from
    # another folder resumes the same dataset instead of refusing a "different" one
    for key in ("source.amass_root", "source.motion_file", "source.bvh_root", "source.bvh_skeleton",
                "body.keypoint_regressor", "body.model", "background_dir"):
        section, _, name = key.rpartition(".")
        obj = getattr(cfg, section) if section else cfg
        value = getattr(obj, name, None)
        if value and not (key == "body.model" and str(value).startswith("open")) and os.path.exists(value):
            setattr(obj, name, os.path.abspath(value))
    validate(cfg)
    return cfg


def run(args):
    from synth.generate.errors import GenerateError, InputFilesError
    from synth.generate.run import run as run_generate
    from synth.motion.motion_file import MotionFileError
    prog = "xformer generate"
    if args.job_index >= args.job_count:
        print(f"{prog}: error: --job-index must be in [0, --job-count = {args.job_count}), got {args.job_index}",
              file=sys.stderr)
        return 2
    try:
        cfg = build_config(args)
    except ConfigError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    try:
        res = run_generate(cfg, args.out, workers=args.workers, job_index=args.job_index, job_count=args.job_count,
                           strict=args.strict, progress=not args.quiet, overwrite=args.overwrite)
    except (BodyModelError, FileNotFoundError, MotionFileError, InputFilesError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except GenerateError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 1
    rate = res.samples_written / res.wall_seconds if res.wall_seconds else 0.0
    print(f"{prog}: {len(res.shards_written)} shard(s) written, {len(res.shards_kept)} already complete, "
          f"{res.samples_written} samples in {res.wall_seconds:.1f} s ({rate:.0f} samples/s), "
          f"{res.bytes_written / 1e6:.1f} MB; {len(res.skipped)} input(s) skipped; manifest {res.manifest}")
    return 0
