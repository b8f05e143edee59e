"""Build the open SMPL-compatible body model from the ``anny`` package.

    python -m tools.build_open_body --out smpl_layer/data [--num-draws N --seed S]

Needs the ``build-model`` extra (anny). Writes ``open_body_{neutral,male,female}.npz``
in the SMPL ``.npz`` layout (see docs/open_body.md). The output is a pure
function of anny's version, the recipe (tools/open_body/recipe.py), the draw
count and the seed.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

GENDERS = ("neutral", "male", "female")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("smpl_layer/data"))
    p.add_argument("--num-draws", type=int, default=1000, help="shape-prior draws per model")
    p.add_argument("--num-holdout", type=int, default=200, help="held-out draws for the reported errors")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--genders", nargs="+", default=list(GENDERS), choices=GENDERS)
    return p.parse_args(argv)


def metadata_record(meta: dict, gender: str) -> dict:
    from tools.open_body import anny_source, export

    return dict(
        name=f"open_body_{gender}", gender=gender,
        source=dict(package="anny", version=anny_source.anny_version()),
        licence=export.LICENCE, builder="python -m tools.build_open_body", **meta,
    )


def main(argv=None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from tools.open_body import export, recipe

    args = parse_args(argv)
    t0 = time.time()
    source = recipe.load_source()
    for gender in args.genders:
        t = time.time()
        arrays, meta = recipe.build_model(gender, args.num_draws, args.seed, args.num_holdout, source=source)
        path = args.out / export.file_name(gender)
        export.write_npz(path, arrays, metadata_record(meta, gender))
        m = meta["measures"]
        h = m["anthropometry"]["height_m"]["prior_draws"]
        print(f"{path}: {time.time() - t:.1f}s  var10={m['pca']['cumulative_variance_explained'][-1]:.4f}  "
              f"J err={m['J_regressor']['holdout_mean_mm']:.2f} mm  "
              f"height p1-p99={h['p1']}-{h['p99']} m",
              flush=True)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(dict(total_s=round(time.time() - t0, 1), max_rss_mb=round(rss))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
