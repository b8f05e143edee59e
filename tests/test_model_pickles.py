"""Model pickles of every kind users have load to the same arrays; nothing outside the allow-list runs."""
import pickle

import numpy as np
import pytest
from model_writers import random_model, write_chumpy_pkl, write_npz, write_plain_pkl

from smpl_layer import BodyModel
from smpl_layer.errors import BodyModelError

KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "parents", "faces")


@pytest.fixture(scope="module")
def arrays():
    return random_model(num_vertices=400, seed=7)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, arrays):
    return BodyModel.load(write_npz(tmp_path_factory.mktemp("npz") / "SMPL_NEUTRAL.npz", arrays))


def _same(a, b):
    for key in KEYS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_python3_pickles_load_to_the_npz_arrays(tmp_path, arrays, reference, protocol):
    path = write_plain_pkl(tmp_path / f"model_p{protocol}.pkl", arrays, protocol)
    uses_codecs = b"_codecs" in path.read_bytes()
    assert uses_codecs == (protocol == 2)  # the file is the kind the allow-list entry is for
    _same(BodyModel.load(path), reference)


def test_python2_chumpy_pickle_loads_to_the_npz_arrays(tmp_path, arrays, reference):
    _same(BodyModel.load(write_chumpy_pkl(tmp_path / "basicModel_neutral.pkl", arrays)), reference)


class _Call:
    """Pickles as a call of ``func(*args)``: what a hostile file would carry."""

    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


def _payload(path, value, protocol=2):
    with open(path, "wb") as f:
        pickle.dump({"v_template": value}, f, protocol=protocol)
    return path


def test_a_global_outside_the_allow_list_is_refused_and_does_not_run(tmp_path):
    import os
    marker = tmp_path / "PWNED"
    path = _payload(tmp_path / "evil.pkl", _Call(os.system, f"touch {marker}"))
    with pytest.raises(BodyModelError, match=r"refused.*(posix|os)\.system"):
        BodyModel.load(path)
    assert not marker.exists()


def test_codecs_encode_is_allowed_only_as_latin1_text_to_bytes(tmp_path):
    import _codecs
    path = _payload(tmp_path / "zlib.pkl", _Call(_codecs.encode, b"x" * 64, "zlib"))
    with pytest.raises(BodyModelError, match=r"refused.*_codecs\.encode.*zlib"):
        BodyModel.load(path)
    path = _payload(tmp_path / "rot.pkl", _Call(_codecs.encode, "abc", "rot13"))
    with pytest.raises(BodyModelError, match=r"refused.*rot13"):
        BodyModel.load(path)
