"""`xformer generate [flags] [key.sub=value ...]`: motion (procedural, CMU, AMASS, BVH) -> augmented
keypoint samples -> HDF5 shards.

Defaults are the paper's recipe. A YAML file (--config), then the flags and ``key.sub=value``
overrides change them: any key of the shards' config (``--help`` lists them with their
defaults), values parsed as YAML, checked as ``xformer train`` checks its overrides. Examples::

    xformer generate --out data/train --num-samples 100000 --workers 8
    xformer generate --source cmu --split train --out data/cmu --detector-noise noise.detector.clean_prob=0.5
    xformer generate --out val --seed 2 source.primitives=sit,kick,turn jitter.shift_px=0 jitter.scale=[1,1]
"""
import os
import sys

from smpl_layer import BodyModelError
from synth.config import SPLITS, ConfigError, GenerateConfig, load_yaml, validate
from typed_config import from_dict, keys_help, parse_override, set_keys

#: generate needs OpenCV only for its render options (the render extra brings it too)
EXTRA_OF_MODULE = {"cv2": "render"}

#: flag dest -> config key: the settings users reach for most; every other key is an override
FLAG_KEYS = {
    "model": "body.model", "num_samples": "num_samples", "seed": "seed", "source": "source.kind",
    "split": "source.split", "amass_root": "source.amass_root", "motion_file": "source.motion_file",
    "bvh_root": "source.bvh_root", "noise_model": "noise.model",
}
#: a source's path alone (source.kind not given) means that source
KIND_OF_PATH = {"source.amass_root": "amass", "source.motion_file": "motion-file", "source.bvh_root": "bvh"}
#: paths are part of the dataset's identity: made absolute (when they exist), so that a rerun from
#: another folder resumes the same dataset instead of refusing a "different" one; a leading ~ is the
#: home folder, as the shell expands it in a flag's value but not in a key.sub=value word
PATH_KEYS = ("source.amass_root", "source.motion_file", "source.bvh_root", "source.bvh_skeleton",
             "body.keypoint_regressor", "body.model", "background_dir")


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
    import argparse

    from tools.cli import DefaultsHelpFormatter

    class Formatter(argparse.RawDescriptionHelpFormatter, DefaultsHelpFormatter):
        """The key listing keeps its lines; options say their defaults."""

    p.formatter_class = Formatter
    p.epilog = keys_help(GenerateConfig, "config keys (key.sub=value; values parsed as YAML)")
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
    g = p.add_argument_group("common settings (each the config key named; the rest are key.sub=value)")
    g.add_argument("--model", default=S, help="body.model: open (default) | model file | model folder")
    g.add_argument("--num-samples", type=_positive_int, default=S, help="num_samples (default: every subsampled "
                                                                        "frame once)")
    g.add_argument("--seed", type=_nonneg_int, default=S, help="seed (default 0)")
    g.add_argument("--source", choices=["procedural", "amass", "motion-file", "cmu", "bvh"], default=S,
                   help="source.kind (default procedural; cmu: the shipped CMU motions)")
    g.add_argument("--split", choices=SPLITS + ("all",), default=S,
                   help="source.split: AMASS's official split; motion files: their clips' (default all)")
    g.add_argument("--amass-root", default=S, metavar="DIR", help="source.amass_root (alone: --source amass)")
    g.add_argument("--motion-file", default=S, metavar="NPZ",
                   help="source.motion_file, a motion-set file (alone: --source motion-file)")
    g.add_argument("--bvh-root", default=S, metavar="DIR",
                   help="source.bvh_root, a folder of BVH files (alone: --source bvh)")
    g.add_argument("--detector-noise", dest="noise_model", action="store_const", const="detector", default=S,
                   help="noise.model=detector: detector-like 2D errors (noise.detector.*; docs/synth.md)")
    p.add_argument("overrides", nargs="*", metavar="key.sub=value",
                   help="config overrides, after the flags (keys listed below)")


def build_config(args):
    """Defaults < --config < flags < ``key.sub=value`` overrides, validated."""
    base = load_yaml(args.config).to_dict() if args.config else {}
    given = {key: getattr(args, dest) for dest, key in FLAG_KEYS.items() if getattr(args, dest, None) is not None}
    for text in getattr(args, "overrides", None) or []:
        key, value = parse_override(text)
        given.pop(key, None)  # the later setting wins, and so does its place in the order
        given[key] = value
    cfg = from_dict(GenerateConfig, set_keys(base, given.items()))
    for key, kind in KIND_OF_PATH.items():
        if key in given and "source.kind" not in given and cfg.source.kind == "procedural":
            cfg.source.kind = kind
    for key in PATH_KEYS:
        section, _, name = key.rpartition(".")
        obj = getattr(cfg, section) if section else cfg
        value = getattr(obj, name, None)
        if value and not (key == "body.model" and str(value).startswith("open")):
            path = os.path.expanduser(value)
            if os.path.exists(path):
                setattr(obj, name, os.path.abspath(path))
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
