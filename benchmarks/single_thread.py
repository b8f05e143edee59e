"""Imported first by the benchmarks: one BLAS / OpenMP thread, set before numpy or torch is
imported (a core's rate, as each generation worker runs), and the repository and its tests/
(model writers, the reference layer) on sys.path."""
import os
import sys
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"
ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT / "tests", ROOT):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
