"""`xformer` command line: one subcommand per job; each lives in its own module."""
import argparse
import importlib
import sys

# name -> (module, help). Each module defines add_arguments(parser) and run(args) -> int.
SUBCOMMANDS = {
    "info": ("tools.cmd_info", "load a body model and print a summary"),
    "demo": ("tools.cmd_demo", "run the main job end to end on the built-in defaults"),
    "generate": ("tools.cmd_generate", "motion -> augmented keypoint samples -> HDF5 shards"),
    "verify": ("tools.cmd_verify", "re-check a generated dataset (hashes, schema, invariants)"),
    "merge": ("tools.cmd_merge", "combine array jobs' manifests into one manifest.json"),
    "inspect": ("tools.cmd_inspect", "contact sheet (PNG) or GIF of a dataset's samples"),
    "stats": ("tools.cmd_stats", "histograms and numbers of a dataset (rotation, crop, camera, betas, ...)"),
    "train": ("tools.cmd_train", "train XFormer or its keypoint branch from a config"),
    "eval": ("tools.cmd_eval", "MPJPE / PA-MPJPE / PVE of a checkpoint on a data set"),
    "predict": ("tools.cmd_predict", "3D bodies from your 2D keypoints (COCO, MMPose results, OpenPose) or images"),
    "export": ("tools.cmd_export", "export a checkpoint to ONNX, checked against PyTorch"),
}


def build_parser():
    parser = argparse.ArgumentParser(prog="xformer", description=__doc__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
