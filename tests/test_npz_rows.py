"""Rows read from .npz members without the rest of them (synth.motion.npz_rows), and the AMASS loads built on them."""
import os
import zipfile

import numpy as np
import pytest
from synth_helpers import scratch, tmp_path, write_smplh, write_smplx  # noqa: F401

from synth.motion import amass
from synth.motion.npz_rows import member_rows

ROWS = np.array([0, 3, 3, 7, 12, 299])


def _arrays():
    rng = np.random.default_rng(5)
    return {"plain": rng.normal(size=(300, 156)), "f32": rng.normal(size=(300, 3)).astype(np.float32),
            "big_endian": rng.normal(size=(300, 4)).astype(">f8"), "ints": rng.integers(0, 9, (300,)),
            "fortran": np.asfortranarray(rng.normal(size=(300, 5))), "empty": np.zeros((0, 3))}


@pytest.mark.parametrize("save", [np.savez, np.savez_compressed])
def test_rows_are_the_bytes_of_indexing_the_loaded_member(tmp_path, save):
    arrays = _arrays()
    path = tmp_path / "a.npz"
    save(path, **arrays)
    stored = save is np.savez
    assert all((i.compress_type == zipfile.ZIP_STORED) == stored for i in zipfile.ZipFile(path).infolist())
    with np.load(path) as z:
        for key, a in arrays.items():
            rows = ROWS if len(a) else ROWS[:0]
            got, shape = member_rows(z, key, rows)
            want = a[rows]
            assert shape == a.shape and got.dtype == want.dtype and got.shape == want.shape
            assert got.tobytes() == want.tobytes()
        with pytest.raises(ValueError, match="rows 0..300 asked of an array of 300"):
            member_rows(z, "plain", [0, 300])
        with pytest.raises(ValueError, match="rows -1"):
            member_rows(z, "f32", [-1])


def _patch(path, old, new):
    data = open(path, "rb").read()
    assert data.count(old) == 1 and len(old) == len(new)
    open(path, "wb").write(data.replace(old, new))


def test_a_header_claiming_more_rows_than_the_member_holds_is_an_error(tmp_path):
    path = tmp_path / "a.npz"
    np.savez(path, poses=np.zeros((300, 156)))
    _patch(path, b"(300, 156)", b"(900, 156)")  # the zip still opens; only the .npy header lies
    with np.load(path) as z:
        with pytest.raises(ValueError, match="poses.npy holds"):
            member_rows(z, "poses", [899])


def test_amass_loads_read_in_place_equal_the_whole_file_read(tmp_path):
    """A stored (np.savez) and a compressed copy of each release layout load to the same bytes,
    and both equal the conversion of the arrays the test wrote."""
    for name, write in (("CMU/01/01_01_poses.npz", write_smplh), ("HDM05/bk/walk_stageii.npz", write_smplx)):
        write(tmp_path / "stored" / name)
        with np.load(tmp_path / "stored" / name) as z:
            arrays = {k: z[k] for k in z.files}
        os.makedirs(os.path.dirname(tmp_path / "compressed" / name), exist_ok=True)
        np.savez_compressed(tmp_path / "compressed" / name, **arrays)
    loads = {}
    for kind in ("stored", "compressed"):
        src = amass.AmassSource(tmp_path / kind)
        frames = [np.arange(0, s.num_frames, 12) for s in src.sequences()]
        loads[kind] = [src.load(i, f) for i, f in enumerate(frames)]
    for a, b in zip(*loads.values()):
        assert a.pose.tobytes() == b.pose.tobytes() and a.trans.tobytes() == b.trans.tobytes()
    with np.load(tmp_path / "stored" / "CMU/01/01_01_poses.npz") as z:
        f = np.arange(0, len(z["poses"]), 12)
        want = amass.to_smpl_pose(z["poses"][f])
        root, trans = amass.z_up_to_y_up(want[:, :3], z["trans"][f])
        want[:, :3] = root
    m = loads["stored"][0]
    np.testing.assert_array_equal(m.pose, want.astype(np.float32))
    np.testing.assert_array_equal(m.trans, trans.astype(np.float32))


def test_a_file_that_changed_after_the_scan_gives_a_clear_error(tmp_path):
    p = write_smplh(tmp_path / "CMU/01/01_01_poses.npz", n=241)
    src = amass.AmassSource(tmp_path)
    _patch(p, b"(241, 156)", b"(941, 156)")
    with pytest.raises(amass.BadSequence, match=r"01_01_poses.npz: .*poses.npy holds .* changed since it was scanned"):
        src.load(0, np.arange(0, 241, 12))
    write_smplh(p, n=100)  # now shorter than the plan's frames
    with pytest.raises(amass.BadSequence, match="changed since it was scanned"):
        src.load(0, np.arange(0, 241, 12))
    p2 = write_smplh(tmp_path / "CMU/01/01_01_poses.npz", n=241)
    data = np.load(p2)["poses"]
    data[24, 5] = np.nan
    with np.load(p2) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["poses"] = data
    np.savez(p2, **arrays)
    with pytest.raises(amass.BadSequence, match="NaN or inf.*changed since it was scanned"):
        src.load(0, np.arange(0, 241, 12))  # frame 24 is one of those read
    assert src.load(0, np.arange(1, 241, 12)).pose.shape == (20, 72)  # the frames read are finite
