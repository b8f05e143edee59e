import os
import sys

import numpy as np
import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
sys.path.insert(0, os.path.dirname(__file__))

from model_writers import random_model, write_chumpy_pkl, write_npz  # noqa: E402,F401


@pytest.fixture(scope="session")
def smpl_arrays():
    """An SMPL-sized random model (6890 vertices, 10 betas, posedirs)."""
    return random_model(num_vertices=6890, num_betas=10, seed=0)


@pytest.fixture(scope="session")
def smpl_files(tmp_path_factory, smpl_arrays):
    d = tmp_path_factory.mktemp("smpl")
    return {
        "npz": write_npz(d / "SMPL_NEUTRAL.npz", smpl_arrays),
        "pkl": write_chumpy_pkl(d / "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl", smpl_arrays),
        "dir": d,
    }


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def random_inputs(rng, B, J, n_betas, scale=0.5):
    pose = rng.normal(0, scale, (B, 3 * J)).astype(np.float32)
    betas = rng.normal(0, 1, (B, n_betas)).astype(np.float32)
    trans = rng.normal(0, 1, (B, 3)).astype(np.float32)
    return pose, betas, trans
