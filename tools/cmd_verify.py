"""`xformer verify DIR`: re-check a generated dataset (hashes, schema, re-projection, model forward)."""
import os
import sys


def add_arguments(p):
    p.add_argument("path", metavar="DIR", help="dataset folder (with manifest.json) or one shard file")
    p.add_argument("--model", default=None,
                   help="body model to recompute samples with (default: the one in the dataset's config, "
                        "used only if its sha256 matches)")
    p.add_argument("--no-model", action="store_true", help="skip the forward checks")
    p.add_argument("--samples", type=int, default=32, help="samples per shard recomputed with the model (default 32)")


def run(args):
    from synth.shards.verify import verify_dir
    if not os.path.exists(args.path):
        print(f"xformer verify: error: {args.path}: no such file or folder", file=sys.stderr)
        return 2
    rep = verify_dir(args.path, model=False if args.no_model else args.model, model_samples=args.samples,
                     progress=not args.quiet)
    for n in rep.notes:
        print(f"note: {n}")
    for p in rep.problems:
        print(f"PROBLEM: {p}")
    model = "not run" if rep.max_model_error_m != rep.max_model_error_m else f"{rep.max_model_error_m:.2e} m"
    print(f"xformer verify: {rep.shards} shard(s), {rep.samples} samples checked; max re-projection error "
          f"{rep.max_reprojection_px:.2e} px; model forward max error {model}; "
          f"{'OK' if rep.ok else f'{len(rep.problems)} problem(s)'}")
    return 0 if rep.ok else 1
