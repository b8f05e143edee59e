"""Each kind of bad input gets an error that names the file, the key, the expectation."""
import numpy as np
import pytest
from conftest import random_inputs
from model_writers import random_model, write_npz

from smpl_layer import BodyModel, BodyModelError, InputError


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    return BodyModel.load(write_npz(d / "SMPL_NEUTRAL.npz", random_model(200, seed=2))), d


def _write(tmp_path, name, **changes):
    arrays = random_model(200, seed=2)
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    return write_npz(tmp_path / name, arrays)


def test_missing_key(tmp_path):
    p = _write(tmp_path, "nokey.npz", weights=None)
    with pytest.raises(BodyModelError, match=r"nokey\.npz.*missing key.*'weights'"):
        BodyModel.load(p)


def test_wrong_shape(tmp_path):
    p = _write(tmp_path, "badshape.npz", weights=np.zeros((200, 23)))
    with pytest.raises(BodyModelError, match=r"badshape\.npz.*'weights' should be \(200, 24\), found \(200, 23\)"):
        BodyModel.load(p)


def test_unknown_joint_count(tmp_path):
    p = _write(tmp_path, "j16.npz", J_regressor=np.zeros((16, 200)))
    with pytest.raises(BodyModelError, match=r"j16\.npz.*16 joints"):
        BodyModel.load(p)


def test_nan_in_file(tmp_path):
    v = random_model(200, seed=2)["v_template"]
    v[3, 1] = np.nan
    with pytest.raises(BodyModelError, match=r"nan\.npz.*'v_template'.*NaN"):
        BodyModel.load(_write(tmp_path, "nan.npz", v_template=v))


def test_unknown_file_type(tmp_path):
    p = tmp_path / "model.obj"
    p.write_text("v 0 0 0\n")
    with pytest.raises(BodyModelError, match=r"model\.obj.*unknown model file type '\.obj'"):
        BodyModel.load(p)


def test_corrupt_and_missing_files(tmp_path):
    p = tmp_path / "broken.pkl"
    p.write_bytes(b"\x80\x02}q\x00(X\x01")
    with pytest.raises(BodyModelError, match=r"broken\.pkl.*cannot read"):
        BodyModel.load(p)
    with pytest.raises(BodyModelError, match=r"nothere\.npz.*no such file"):
        BodyModel.load(tmp_path / "nothere.npz")
    with pytest.raises(BodyModelError, match=r"no female model file found"):
        BodyModel.load(tmp_path, gender="female")
    with pytest.raises(BodyModelError, match=r"gender must be one of"):
        BodyModel.load(tmp_path, gender="other")


def test_bad_call_inputs(small, rng):
    model, _ = small
    pose, betas, trans = random_inputs(rng, 3, 24, 10)
    with pytest.raises(InputError, match=r"pose should be \(B, 72\).*found \(3, 69\)"):
        model(pose[:, :69])
    with pytest.raises(InputError, match="11 betas given but the model has 10"):
        model(pose, np.zeros((3, 11), np.float32))
    with pytest.raises(InputError, match="batch sizes disagree: pose has 3, betas has 2"):
        model(pose, betas[:2])
    with pytest.raises(InputError, match="batch sizes disagree: pose has 3, trans has 1"):
        model(pose, betas, trans[:1])
    bad = pose.copy()
    bad[1, 5] = np.inf
    with pytest.raises(InputError, match="pose contains NaN or inf"):
        model(bad)
    nb = betas.copy()
    nb[0, 0] = np.nan
    with pytest.raises(InputError, match="betas contains NaN or inf"):
        model(pose, nb)
    with pytest.raises(InputError, match=r"trans should be \(B, 3\)"):
        model(pose, betas, trans[:, :2])
    with pytest.raises(KeyError, match="h36m17.*J_regressor_h36m.npy"):
        model.keypoints(pose, betas, keypoint_set="h36m17")


def test_bad_regressor(small, tmp_path):
    model, _ = small
    p = tmp_path / "J_regressor_h36m.npy"
    np.save(p, np.zeros((17, 199)))
    with pytest.raises(ValueError, match=r"J_regressor_h36m\.npy.*should be \(K, 200\), found \(17, 199\)"):
        model.add_keypoint_set("h36m17", p)
