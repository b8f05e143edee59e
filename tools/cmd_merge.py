"""`xformer merge DIR [DIR ...]`: combine array jobs' manifests into one manifest.json."""
import sys

from synth.shards.manifest import MergeError, merge


def add_arguments(p):
    p.add_argument("dirs", nargs="+", metavar="DIR", help="folders holding manifest.job-*-of-*.json and shards")
    p.add_argument("--out", default=None, help="folder of the merged dataset (default: the first DIR); "
                                               "shards from other folders are hard-linked or copied there")


def run(args):
    try:
        path = merge(args.dirs, args.out, progress=not args.quiet)
    except (MergeError, OSError, ValueError, KeyError) as e:
        print(f"xformer merge: error: {e}", file=sys.stderr)
        return 1
    print(f"xformer merge: wrote {path}")
    return 0
