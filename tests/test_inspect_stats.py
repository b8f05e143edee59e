"""`xformer inspect` / `xformer stats` run as a user would (subprocesses) on a generated
image dataset, and the stored silhouettes / images checked against the stored labels."""
import os

import h5py
import numpy as np
import pytest
from PIL import Image
from raster_reference import project, rasterize
from scipy import ndimage
from synth_helpers import cli

CROP = 96


def _gl_skip(r):
    if r.returncode != 0 and ("EGL" in r.stderr or "RenderError" in r.stderr or "GL context" in r.stderr):
        if os.environ.get("XFORMER_REQUIRE_GL"):
            pytest.fail(f"offscreen GL required but unavailable: {r.stderr[-400:]}")
        pytest.skip(f"offscreen GL unavailable: {r.stderr.strip().splitlines()[-1]}")


def _ok(r):
    assert r.returncode == 0, f"exit {r.returncode}\nstdout:\n{r.stdout[-2000:]}\nstderr:\n{r.stderr[-2000:]}"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("images") / "ds"
    r = cli("generate", "--out", out, "--quiet", "--num-samples", 24, "samples_per_shard=12",
            "source.procedural_sequences=3", f"crop.size={CROP}", "silhouettes=true", "images=rgb",
            "noise.dropout_prob=0.15", "noise.std_px=1.5")
    _gl_skip(r)
    _ok(r)
    return out


def _png(path):
    img = np.asarray(Image.open(path).convert("RGB"))
    return img


def _non_trivial(img):
    flat = img.reshape(-1, 3)
    colours = len(np.unique(flat[:: max(1, len(flat) // 20000)], axis=0))
    return img.std() > 10 and colours > 50


def test_inspect_contact_sheet(dataset, tmp_path):
    out = tmp_path / "sheet.png"
    r = cli("inspect", dataset, "--out", out, "--indices", 0, 13, 23)
    _ok(r)
    img = _png(out)
    # 5 columns (keypoints, silhouette, mesh, side, image) of 96 px panels, 4 px gaps;
    # two header lines of 20 px, then per sample an 18 px caption + panel + gap
    assert img.shape == (2 * 20 + 4 + 3 * (18 + CROP + 4), 5 * CROP + 6 * 4, 3)
    assert _non_trivial(img)
    # each panel of each row has content (not a flat colour)
    for row in range(3):
        y = 44 + row * (18 + CROP + 4) + 18
        for c in range(5):
            x = 4 + c * (CROP + 4)
            assert img[y:y + CROP, x:x + CROP].std() > 5, (row, c)


def test_inspect_random_and_panel_size(dataset, tmp_path):
    out = tmp_path / "r.png"
    _ok(cli("inspect", dataset / "shard-00001.h5", "--out", out, "--random", 2, "--panel", 64))
    assert _png(out).shape == (44 + 2 * (18 + 64 + 4), 5 * 64 + 6 * 4, 3)


def test_inspect_gif_of_one_sequence(dataset, tmp_path):
    out = tmp_path / "run.gif"
    r = cli("inspect", dataset, "--out", out, "--format", "gif", "--indices", 1, "--frames", 5)
    _ok(r)
    with Image.open(out) as gif:
        assert gif.n_frames >= 2
        assert gif.size == (5 * CROP + 6 * 4, 20 + 4 + 18 + CROP + 4)
        frames = []
        for i in range(gif.n_frames):
            gif.seek(i)
            frames.append(np.asarray(gif.convert("RGB")))
    assert all(_non_trivial(f) for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # consecutive frames move
    # all frames come from the sequence of sample 1, in order
    with h5py.File(dataset / "shard-00000.h5", "r") as f:
        src, frame = f["source_id"][()], f["frame_index"][()]
    n = len(frames)
    assert (src[1:1 + n] == src[1]).all() and (np.diff(frame[1:1 + n]) > 0).all()


def test_inspect_errors(dataset, tmp_path):
    r = cli("inspect", tmp_path / "missing", "--out", tmp_path / "x.png")
    assert r.returncode == 2 and "no such file" in r.stderr
    r = cli("inspect", dataset, "--out", tmp_path / "x.png", "--indices", 999)
    assert r.returncode == 2 and "out of range" in r.stderr


def test_stats_png_and_numbers(dataset, tmp_path):
    out, js = tmp_path / "stats.png", tmp_path / "stats.json"
    r = cli("stats", dataset, "--out", out, "--json", js)
    _ok(r)
    img = _png(out)
    assert img.shape == (1000, 1600, 3) and _non_trivial(img)
    assert "samples: 24" in r.stdout and "roll (deg)" in r.stdout and "samples per source" in r.stdout
    import json
    s = json.loads(js.read_text())
    assert s["num_samples"] == 24 and s["num_shards"] == 2 and sum(s["samples_per_source"].values()) == 24
    assert -30 <= s["rotation_deg"]["roll"]["min"] and s["rotation_deg"]["yaw"]["max"] <= 60
    assert 0.6 < np.mean(list(s["input_visible"].values())) < 1.0   # 15% dropout
    r = cli("stats", tmp_path / "missing", "--out", out)
    assert r.returncode == 2 and "no such file" in r.stderr


def _open(dataset, shard=0):
    f = h5py.File(dataset / f"shard-{shard:05d}.h5", "r")
    return f, {k: f[k][()] for k in ("keypoints_2d_target", "keypoints_3d", "joints_3d", "camera", "vertices",
                                       "keypoint_visibility")}


def test_shard_silhouettes_line_up_with_keypoints_and_vertices(dataset):
    from smpl_layer import BodyModel
    from synth.shards.masks import unpack_masks
    f, d = _open(dataset)
    with f:
        masks = unpack_masks(f["silhouette"][()], CROP)
    assert masks.shape == (12, CROP, CROP)
    faces = BodyModel.load("open").faces
    for i in range(12):
        m = ndimage.binary_dilation(masks[i])  # one pixel of slack at the border
        # joints lie inside the body: their projections fall inside its silhouette
        uv = project(d["joints_3d"][i], d["camera"][i])
        inside = (uv >= 0).all(1) & (uv < CROP).all(1)
        c, r = np.floor(uv[inside]).astype(int).T
        assert m[r, c].mean() >= 0.95, (i, m[r, c])
        np.testing.assert_allclose(project(d["keypoints_3d"][i], d["camera"][i]), d["keypoints_2d_target"][i],
                                   atol=1e-3)
    for i in (0, 7):  # the stored mask against an independent rasterisation of the stored vertices
        v = d["vertices"][i].astype(np.float64)
        ref, _, _ = rasterize(project(v, d["camera"][i]), v[:, 2], faces, (CROP, CROP))
        border = ndimage.binary_dilation(ref) & ~ndimage.binary_erosion(ref)
        assert not ((masks[i] != ref) & ~border).any()
        assert abs(int(masks[i].sum()) - int(ref.sum())) <= max(3, 0.02 * border.sum())


def test_image_shard_labels(dataset):
    from synth.shards.images import decode_jpeg
    f, d = _open(dataset, 1)
    with f:
        images = [decode_jpeg(f["images"][i]) for i in range(12)]
        masks = f["silhouette"][()]
    assert all(im.shape == (CROP, CROP, 3) for im in images)
    vis = d["keypoint_visibility"]
    assert vis.shape == d["keypoints_2d_target"].shape[:2] and vis.dtype == np.uint8
    tgt = d["keypoints_2d_target"]
    outside = ~((tgt >= 0).all(-1) & (tgt < CROP).all(-1))
    assert (vis[outside] == 0).all() and (vis[~outside] > 0).all()
    assert (vis == 2).mean() > 0.7
    # the body differs from its surroundings: images are not blank backgrounds
    from synth.shards.masks import unpack_masks
    m = unpack_masks(masks, CROP)
    for im, mk in zip(images, m):
        inner, outer = ndimage.binary_erosion(mk, iterations=2), ~ndimage.binary_dilation(mk, iterations=2)
        assert im.std() > 5 and inner.any() and outer.any()
