"""`xformer` command line: one subcommand per job; each lives in its own module.

Every command takes ``--quiet`` (no progress bars, only warnings and errors logged)
and shows its defaults in ``--help``; ``xformer --version`` prints the version.
"""
import argparse
import importlib
import logging
import sys

from smpl_layer import __version__

#: the packages whose loggers the command line shows (library code logs, never prints)
LOGGED_PACKAGES = ("smpl_layer", "synth", "train", "tools", "typed_config")

#: top-level module -> the install extra that brings it (setup.cfg)
EXTRA_OF_MODULE = {
    "torch": "train", "cv2": "train", "matplotlib": "train",
    "pyrender": "render", "trimesh": "render", "OpenGL": "render", "PIL": "render",
    "timm": "backbones", "torchvision": "backbones",
    "onnx": "export", "onnxruntime": "export",
    "tensorboard": "tensorboard", "anny": "build-model", "smplx": "test",
}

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
    "predict": ("tools.cmd_predict", "3D bodies from your 2D keypoints (COCO, MMPose, AlphaPose, OpenPose) or images"),
    "export": ("tools.cmd_export", "export a checkpoint to ONNX, checked against PyTorch"),
}


def missing_extra(e: ModuleNotFoundError, command_module=None):
    """The extra that brings the module ``e`` did not find (None: not one of an extra's).

    A command module's own ``EXTRA_OF_MODULE`` comes first: a module that two extras
    bring (cv2) is named by the one that command is used with."""
    top = (e.name or "").split(".")[0]
    return getattr(command_module, "EXTRA_OF_MODULE", {}).get(top) or EXTRA_OF_MODULE.get(top)


def missing_extra_message(command: str, module: str, extra: str) -> str:
    """The one line every command prints (then exits with 2) when a module of an extra is missing."""
    return (f"xformer {command}: needs the '{extra}' extra ({module} is not installed): "
            f"pip install 'xformer-mocap[{extra}]'")


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Appends "(default: X)" to an option's help unless the help already says its default or
    there is none to say (None, False: a flag that is off, an empty list)."""

    def _get_help_string(self, action):
        text = (action.help or "").strip()
        d = action.default
        if "default" in text or d is None or d is False or d == [] or d is argparse.SUPPRESS \
                or not action.option_strings or isinstance(action, argparse._VersionAction):
            return text
        return f"{text} (default: %(default)s)" if text else "default: %(default)s"


QUIET_HELP = "no progress bars; log only warnings and errors"


def _add_quiet(p):
    """``--quiet`` on every command, the same meaning everywhere (a command may define its own flag, as
    ``generate`` does: it means the same, and says so)."""
    if "--quiet" in p._option_string_actions:
        p._option_string_actions["--quiet"].help = QUIET_HELP
    else:
        p.add_argument("--quiet", "-q", action="store_true", help=QUIET_HELP)


def build_parser():
    parser = argparse.ArgumentParser(prog="xformer", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"xformer {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=DefaultsHelpFormatter)
        p.set_defaults(_module=module, _missing=None)
        try:
            importlib.import_module(module).add_arguments(p)
        except ModuleNotFoundError as e:  # the other commands still work without this one's extra
            extra = missing_extra(e)
            if extra is None:
                raise
            p.set_defaults(_missing=(e.name, extra))
            p.add_argument("arguments", nargs=argparse.REMAINDER)
        _add_quiet(p)
        for a in p._actions:  # argparse formats no help at all for an option without one
            if a.help is None and a.option_strings and a.default not in (None, False, [], argparse.SUPPRESS):
                a.help = "default: %(default)s"
    return parser


class _StderrHandler(logging.StreamHandler):
    """Writes to the sys.stderr of the moment (the CLI also runs in-process, where it gets swapped)."""

    def __init__(self):
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def setup_logging(quiet: bool) -> None:
    """Show the library's log records on stderr as plain lines: INFO and up, WARNING and up with --quiet."""
    for name in LOGGED_PACKAGES:
        log = logging.getLogger(name)
        if not any(isinstance(h, _StderrHandler) for h in log.handlers):
            h = _StderrHandler()
            h.setFormatter(logging.Formatter("%(message)s"))
            log.addHandler(h)
        log.setLevel(logging.WARNING if quiet else logging.INFO)
        log.propagate = False


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    if args._missing:
        print(missing_extra_message(args.command, *args._missing), file=sys.stderr)
        return 2
    setup_logging(bool(getattr(args, "quiet", False)))
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except ModuleNotFoundError as e:
        extra = missing_extra(e, module)
        if extra is None:
            raise
        print(missing_extra_message(args.command, e.name, extra), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
