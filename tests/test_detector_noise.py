"""Detector-like 2D errors (synth.detector_noise): statistics of shards written by `xformer generate
--detector-noise`, the pure functions, and what must not change (targets, other datasets, bytes)."""
import filecmp
import json
import os

import h5py
import numpy as np
import pytest
from scipy.stats import spearmanr
from synth_helpers import cli, scratch, tmp_path  # noqa: F401

from smpl_layer import COCO17
from synth import detector_noise as D
from synth import rng as R
from synth.config import ConfigError, DetectorNoiseConfig, GenerateConfig

# Written out here, not read from the code: COCO's OKS sigmas and Pose2Mesh's rates (docs/synth.md)
SIGMA = dict(zip(COCO17, [.026, .025, .025, .035, .035, .079, .079, .072, .072, .062, .062,
                          .107, .107, .087, .087, .089, .089]))
JITTER = {"nose": .10, "eye": .15, "ear": .15, "shoulder": .15, "elbow": .15, "wrist": .15, "hip": .20,
          "knee": .10, "ankle": .10}
MISS = {"nose": .02, "eye": .02, "ear": .02, "shoulder": .05, "elbow": .10, "wrist": .10, "hip": .10,
        "knee": .10, "ankle": .05}
SWAP = {"eye": .01, "ear": .01, "shoulder": .03, "elbow": .03, "wrist": .03, "hip": .06, "knee": .06, "ankle": .06}
TYPE = [n[2:] if n[:2] in ("L_", "R_") else n for n in COCO17]
SIG = np.array([SIGMA[n] for n in COCO17])
S2_PER_BOX = 0.53 * 1.49  # area factor x COCO-17 keypoints' box -> body box (docs/synth.md)
SIZE = 224
N = 3000
BASE = ("--num-samples", N, "--seed", 5, "--quiet", "samples_per_shard=1000", "source.procedural_sequences=12",
        "vertices=none")


def _ok(r):
    assert r.returncode == 0, f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    return r


def _read(d, with_names=False):
    out = {}
    names = []
    for p in sorted(os.listdir(d)):
        if not p.startswith("shard-"):
            continue
        with h5py.File(os.path.join(d, p), "r") as f:
            for k in f:
                if k != "sources":
                    out.setdefault(k, []).append(f[k][()])
            src = [s.decode() if isinstance(s, bytes) else str(s) for s in f["sources"][()]]
            names.append(np.array(src)[f["source_id"][()]])
    out = {k: np.concatenate(v) for k, v in out.items()}
    out["sequence"] = np.concatenate(names)
    return out


def _radii(target):
    wh = target.max(1) - target.min(1)
    s2 = S2_PER_BOX * wh[:, 0] * wh[:, 1]
    return {ks: np.sqrt(-2 * np.log(ks) * s2[:, None]) * 2 * SIG[None] for ks in (0.85, 0.5, 0.1)}


@pytest.fixture(scope="module")
def noisy(scratch):
    out = scratch / "noisy"
    _ok(cli("generate", "--out", out, "--detector-noise", *BASE))
    return out


def _isolated(scratch, name, *overrides):
    """Displacement classes and swaps alone: nothing missing, no bias, occlusion not raising the rates."""
    cfg = scratch / "isolated.yaml"
    cfg.write_text("noise:\n  model: detector\n  detector:\n    occlusion_rate_factor: 1.0\n")
    out = scratch / name
    _ok(cli("generate", "--out", out, "--config", cfg, *BASE, "noise.detector.truncation_prob=0",
            "noise.detector.face_absent_prob=0", "noise.detector.dropout_prob=0",
            "noise.detector.occlusion_missing_prob=0", "noise.detector.bias=0", *overrides))
    s = _read(out)
    outside = ((s["keypoints_2d_target"] < 0) | (s["keypoints_2d_target"] >= SIZE)).any(-1)
    assert ((s["keypoints_2d"][..., 2] > 0) == ~outside).all()  # nothing missing but keypoints outside the crop
    return s


@pytest.fixture(scope="module")
def classes_only(scratch):
    return _isolated(scratch, "classes", "noise.detector.swap_scale=0")


@pytest.fixture(scope="module")
def swaps_only(scratch):
    return _isolated(scratch, "swaps", "noise.detector.jitter_scale=0", "noise.detector.miss_scale=0")


def test_default_config_stores_no_detector_settings():
    d = GenerateConfig().to_dict()["noise"]
    assert "model" not in d and "detector" not in d  # configs (and shard bytes) of the paper's recipe unchanged
    c = GenerateConfig()
    c.noise.model, c.noise.detector.truncation_prob = "detector", 0.25
    back = GenerateConfig.from_dict(json.loads(c.to_json()))
    assert back == c and back.noise.detector.truncation_prob == 0.25 and back.hash != GenerateConfig().hash


def test_only_the_input_keypoints_change(noisy, tmp_path):
    clean = tmp_path / "clean"
    _ok(cli("generate", "--out", clean, *BASE))
    a, b = _read(noisy), _read(clean)
    assert set(a) == set(b)
    for k in a:
        if k != "keypoints_2d":
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert not np.array_equal(a["keypoints_2d"], b["keypoints_2d"])
    # the target stays the exact projection of the 3D keypoints through the stored camera
    cam = a["camera"].astype(np.float64)
    proj = cam[:, None, :1] * (a["keypoints_3d"][..., :2] + cam[:, None, 1:])
    np.testing.assert_allclose(a["keypoints_2d_target"], proj, atol=1e-3)


def test_identical_bytes_whatever_the_workers_and_jobs(noisy, tmp_path):
    out, jobs = tmp_path / "w2", tmp_path / "jobs"
    _ok(cli("generate", "--out", out, "--detector-noise", "--workers", 2, *BASE))
    for i in range(2):
        _ok(cli("generate", "--out", jobs, "--detector-noise", "--job-index", i, "--job-count", 2, *BASE))
    shards = sorted(n for n in os.listdir(noisy) if n.startswith("shard-"))
    assert len(shards) == 3
    for n in shards:
        assert filecmp.cmp(noisy / n, out / n, shallow=False), n
        assert filecmp.cmp(noisy / n, jobs / n, shallow=False), n


def test_swap_rates(swaps_only):
    s = swaps_only
    kp, tgt = s["keypoints_2d"].astype(np.float64), s["keypoints_2d_target"].astype(np.float64)
    r = _radii(tgt)[0.85]
    for i, j in [(COCO17.index(n), COCO17.index("R_" + n[2:])) for n in COCO17 if n.startswith("L_")]:
        # every detection is within its good radius: of its own keypoint, or of its pair's when swapped
        far = np.linalg.norm(tgt[:, i] - tgt[:, j], axis=1) > 1.01 * (r[:, i] + r[:, j]) + 1e-3
        far &= (kp[:, [i, j], 2] > 0).all(1)
        own = np.linalg.norm(kp[:, i, :2] - tgt[:, i], axis=1) < r[:, i] * 1.001
        swapped = np.linalg.norm(kp[:, i, :2] - tgt[:, j], axis=1) < r[:, j] * 1.001
        assert (own | swapped)[far].all()
        n, want = far.sum(), SWAP[TYPE[i]]
        assert n > 300, COCO17[i]
        got = swapped[far].mean()
        assert abs(got - want) < 4 * np.sqrt(want * (1 - want) / n) + 1e-3, (COCO17[i], got, want)
        pair_swapped = np.linalg.norm(kp[:, j, :2] - tgt[:, i], axis=1) < r[:, i] * 1.001
        assert (swapped == pair_swapped)[far].all()  # the pair's two detections trade places


def test_class_shares_and_radii(classes_only):
    s = classes_only
    kp, tgt = s["keypoints_2d"].astype(np.float64), s["keypoints_2d_target"].astype(np.float64)
    r = _radii(tgt)
    d = np.linalg.norm(kp[..., :2] - tgt, axis=-1)
    # away from the crop border (where detections are clipped to the image)
    inner = ((tgt > r[0.1][..., None]) & (tgt < SIZE - r[0.1][..., None])).all(-1)
    assert inner.mean() > 0.5
    assert (d[inner] < r[0.1][inner] * 1.001 + 1e-3).all(), "a displacement beyond the miss ring"
    cls = np.where(d < r[0.85], 0, np.where(d < r[0.5], 1, 2))
    for k, name in enumerate(COCO17):
        m = inner[:, k]
        n = m.sum()
        for c, want in ((1, JITTER[TYPE[k]]), (2, MISS[TYPE[k]])):
            got = (cls[m, k] == c).mean()
            assert abs(got - want) < 4 * np.sqrt(want * (1 - want) / n) + 2e-3, (name, c, got, want)
    # radius uniform within each ring (Pose2Mesh's draw): the good class's mean d / r85 is 1/2
    good = inner & (cls == 0)
    assert abs((d[good] / r[0.85][good]).mean() - 0.5) < 0.01


def test_truncated_keypoints_missing_never_visible_outside(noisy):
    s = _read(noisy)
    kp, tgt = s["keypoints_2d"], s["keypoints_2d_target"]
    vis = kp[..., 2] > 0
    assert ((kp[..., 0] >= 0) & (kp[..., 0] < SIZE) & (kp[..., 1] >= 0) & (kp[..., 1] < SIZE))[vis].all()
    assert (kp[~vis] == 0).all()  # missing: x = y = confidence = 0
    outside = ((tgt < 0) | (tgt >= SIZE)).any(-1)
    assert not vis[outside].any()
    d = DetectorNoiseConfig()
    win = D.truncation_window(s["seed"], tgt, SIZE, d.truncation_prob, d.truncation_cut, d.truncation_sides)
    cut = (win != [0, 0, SIZE, SIZE]).any(1)
    assert abs(cut.mean() - d.truncation_prob) < 4 * np.sqrt(0.09 / N)
    beyond = ~D.inside_window(tgt, win)
    assert beyond[cut].any(1).all()
    assert not vis[beyond].any()  # cut keypoints missing
    for ax in (0, 1):  # visible detections lie inside the window
        assert (kp[..., ax][vis] >= np.repeat(win[:, None, ax], 17, 1)[vis]).all()
        assert (kp[..., ax][vis] < np.repeat(win[:, None, 2 + ax], 17, 1)[vis]).all()
    # the line crosses the keypoints' box between 10% and 50% of its extent: some, not all, are cut
    share = beyond[cut].mean(1)
    assert share.min() > 0 and share.max() < 1 and 0.1 < share.mean() < 0.5


def test_occluded_more_often_missing_and_face_group_absent(noisy):
    s = _read(noisy)
    vis = s["keypoints_2d"][..., 2] > 0
    occ = _occluded(s["keypoints_3d"], s["joints_3d"])
    assert 0.02 < occ.mean() < 0.3
    d = DetectorNoiseConfig()
    win = D.truncation_window(s["seed"], s["keypoints_2d_target"], SIZE, d.truncation_prob, d.truncation_cut,
                              d.truncation_sides)
    face = np.arange(5)
    absent = (~vis[:, face]).all(1)
    assert abs(absent.mean() - (d.face_absent_prob + 0.01)) < 0.025
    plain = (win == [0, 0, SIZE, SIZE]).all(1) & ~absent
    miss_occ, miss_free = (~vis[plain][occ[plain]]).mean(), (~vis[plain][~occ[plain]]).mean()
    assert miss_occ > d.occlusion_missing_prob * 0.8 and miss_free < 0.06 and miss_occ > 3 * miss_free


def _occluded(kp3, joints):
    """Independent capsule test, one sample at a time (the module's is vectorised)."""
    from smpl_layer import SMPL_PARENTS
    out = np.zeros(kp3.shape[:2], bool)
    radius = {1: .09, 2: .09, 3: .12, 4: .07, 5: .07, 6: .12, 7: .05, 8: .05, 9: .12, 10: .04, 11: .04, 12: .07,
              13: .08, 14: .08, 15: .09, 16: .05, 17: .05, 18: .05, 19: .05, 20: .04, 21: .04, 22: .04, 23: .04}
    for n in range(len(kp3)):
        for k in range(kp3.shape[1]):
            p = kp3[n, k].astype(np.float64)
            for c in range(1, 24):
                a, b = joints[n, SMPL_PARENTS[c]].astype(np.float64), joints[n, c].astype(np.float64)
                ab = b[:2] - a[:2]
                t = np.clip(np.dot(p[:2] - a[:2], ab) / max(np.dot(ab, ab), 1e-12), 0, 1)
                q = a + t * (b - a)
                if np.sum((p[:2] - q[:2]) ** 2) < radius[c] ** 2 and q[2] < p[2] - radius[c]:
                    out[n, k] = True
                    break
    return out


def test_occlusion_matches_independent_test(noisy):
    s = _read(noisy)
    np.testing.assert_array_equal(D.self_occlusion(s["keypoints_3d"][:300], s["joints_3d"][:300]),
                                  _occluded(s["keypoints_3d"][:300], s["joints_3d"][:300]))


def test_confidence_falls_with_error(noisy):
    s = _read(noisy)
    kp, tgt = s["keypoints_2d"].astype(np.float64), s["keypoints_2d_target"].astype(np.float64)
    vis = kp[..., 2] > 0
    err = np.linalg.norm(kp[..., :2] - tgt, axis=-1) / _radii(tgt)[0.85]
    rho = spearmanr(err[vis], kp[..., 2][vis]).statistic
    assert rho < -0.5
    c = kp[..., 2][vis]
    assert c.min() > 0 and c.max() <= 1
    assert np.unique(c).size > 1000  # scores, not visibility flags


def test_bias_shared_within_a_sequence(noisy):
    s = _read(noisy)
    kp, tgt = s["keypoints_2d"].astype(np.float64), s["keypoints_2d_target"].astype(np.float64)
    e = (kp[..., :2] - tgt) / _radii(tgt)[0.85][..., None]
    ok = (kp[..., 2] > 0) & (np.linalg.norm(e, axis=-1) < 1.6)  # good class plus the bias: no jitter, miss, swaps
    first, second = [], []
    for name in np.unique(s["sequence"]):
        rows = np.nonzero(s["sequence"] == name)[0]
        h = len(rows) // 2
        for k in range(17):
            a, b = rows[:h][ok[rows[:h], k]], rows[h:][ok[rows[h:], k]]
            if len(a) > 20 and len(b) > 20:
                first.append(e[a, k].mean(0))
                second.append(e[b, k].mean(0))
    first, second = np.array(first).ravel(), np.array(second).ravel()
    assert len(first) > 200
    assert np.corrcoef(first, second)[0, 1] > 0.6
    # and the bias follows the sequence, not the sample: shuffled halves of different sequences do not agree
    assert abs(np.corrcoef(first, np.roll(second, 34))[0, 1]) < 0.2


def test_pure_radii_and_oks():
    s2 = np.array([900.0, 4e4])
    for ks in (0.85, 0.5, 0.1):
        r = D.ks_radius(ks, s2, SIG)
        np.testing.assert_allclose(D.oks(r, s2, SIG), ks, rtol=1e-12)
    np.testing.assert_allclose(D.oks_sigmas(COCO17), SIG)
    assert D.flip_pairs(COCO17).tolist() == [[1, 2], [3, 4], [5, 6], [7, 8], [9, 10], [11, 12], [13, 14], [15, 16]]


def test_sequence_keys_by_name():
    a = R.sequence_key(7, ["walk_0", "run_1", "walk_0"])
    b = R.sequence_key(7, ["run_1", "walk_0"])
    assert a[0] == a[2] == b[1] and a[1] == b[0] and a[0] != a[1]
    assert R.sequence_key(8, ["walk_0"])[0] != a[0]
    bias = D.sequence_bias(a, 17)
    np.testing.assert_array_equal(bias[0], bias[2])
    assert (np.linalg.norm(bias, axis=-1) <= 1).all()


def test_head_group_on_sets_that_have_it():
    from smpl_layer import H36M17
    keys = R.sample_key(0, np.arange(4000))
    absent = D.group_absent(keys, H36M17, 0.1, 0.3)
    head = [H36M17.index("neck"), H36M17.index("head")]
    assert abs(absent[:, head[0]].mean() - 0.3) < 0.03
    assert (absent[:, head[0]] == absent[:, head[1]]).all()
    others = [i for i in range(17) if i not in head]
    assert not absent[:, others].any()  # H36M-17 has no face points
    assert not D.group_absent(keys, COCO17, 0.0, 1.0).any()  # COCO-17: no neck or head


def test_bad_detector_config_is_a_clear_error():
    with pytest.raises(ConfigError, match="miss_rate.*missing"):
        GenerateConfig.from_dict({"noise": {"model": "detector", "detector": {"miss_rate": {"hip": 0.1}}}})
    with pytest.raises(ConfigError, match="gaussian model"):
        GenerateConfig.from_dict({"noise": {"model": "detector", "std_px": 2.0}})
    r = cli("generate", "--out", "unused", "--detector-noise", "noise.detector.truncation_prob=1.5")
    assert r.returncode == 2 and "truncation_prob" in r.stderr and "Traceback" not in r.stderr
    for model in ((), ("noise.model=gaussian",)):  # the detector's settings without its model
        r = cli("generate", "--out", "unused", *model, "noise.detector.bias=0.2")
        assert r.returncode == 2 and "noise.detector is the detector model's" in r.stderr
        assert "--detector-noise" in r.stderr and "Traceback" not in r.stderr


def test_image_crops_cut_as_the_inputs(tmp_path):
    """RGB crops show nothing beyond the border line; the cut keypoints are not in the crop (code 0)."""
    try:
        import synth.render.crops  # noqa: F401
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"synth.render not importable: {e}")
    from scipy.ndimage import binary_dilation

    from synth.shards.images import decode_jpeg
    out = tmp_path / "img"
    r = cli("generate", "--out", out, "--quiet", "--num-samples", 8, "--detector-noise",
            "source.procedural_sequences=2", "images=rgb", "vertices=none", "noise.detector.truncation_prob=1")
    if r.returncode != 0 and ("EGL" in r.stderr or "GL" in r.stderr or "RenderError" in r.stderr):
        pytest.skip(f"offscreen GL unavailable: {r.stderr.strip().splitlines()[-1]}")
    _ok(r)
    with h5py.File(out / "shard-00000.h5", "r") as f:
        tgt, keys, vis = f["keypoints_2d_target"][()], f["seed"][()], f["keypoint_visibility"][()]
        kp = f["keypoints_2d"][()]
        images = [decode_jpeg(b) for b in f["images"][()]]
    d = DetectorNoiseConfig()
    win = D.truncation_window(keys, tgt, SIZE, 1.0, d.truncation_cut, d.truncation_sides)
    inside = D.inside_window(tgt, win)
    assert (~inside).any(1).all()
    assert (vis[~inside] == 0).all() and (kp[~inside] == 0).all()
    c = np.arange(SIZE) + 0.5
    for im, (x0, y0, x1, y1) in zip(images, win):
        keep = ((c >= y0) & (c < y1))[:, None] & ((c >= x0) & (c < x1))[None]
        blank = ~binary_dilation(keep, iterations=3)  # JPEG rings a few pixels past the line
        assert blank.sum() > 1000 and im[blank].max() <= 16 and im[keep].mean() > 30


@pytest.mark.parametrize("kset", ["coco17", "smpl24"])
def test_box_ratio_matches_the_mesh(tmp_path, kset):
    """The keypoints' box -> body box ratio the recipe uses is the median over the projected meshes."""
    out = tmp_path / kset
    _ok(cli("generate", "--out", out, "--source", "cmu", "--num-samples", 600, "--seed", 3, "--quiet",
            f"body.keypoints={kset}"))
    s = _read(out)
    cam, v = s["camera"].astype(np.float64), s["vertices"].astype(np.float64)
    uv = cam[:, None, :1] * (v[..., :2] + cam[:, None, 1:])
    t = s["keypoints_2d_target"]
    ratio = np.prod(uv.max(1) - uv.min(1), 1) / np.prod(t.max(1) - t.min(1), 1)
    assert abs(np.median(ratio) / D.BODY_BOX_OVER_KEYPOINT_BOX[kset] - 1) < 0.05


def test_trainer_reads_the_scores(noisy):
    """Both training readers keep the stored score as the confidence, and a flip moves it with its keypoint."""
    from smpl_layer.keypoints import COCO17_FLIP, SMPL24_FLIP
    from train.config import AugmentConfig
    from train.data.augment import FlipMaps
    from train.data.shard_source import MocapSource
    stored = _read(noisy)["keypoints_2d"]
    index = np.array([0, 7, 999, 1000, 2999])
    for flip in (0.0, 1.0):
        src = MocapSource(noisy, augment=AugmentConfig(flip_prob=flip, shift_px=0, scale_min=1, scale_max=1),
                          flip_maps=FlipMaps(COCO17_FLIP, SMPL24_FLIP, None))
        perm = COCO17_FLIP if flip else list(range(17))
        b = src.get_batch(index, np.arange(len(index)), seed=1)
        np.testing.assert_allclose(b["keypoints_2d"][..., 2], stored[index][:, perm, 2], rtol=1e-6)
        for row, i in enumerate(index):
            s = src.get(int(i), np.random.default_rng(0))
            np.testing.assert_allclose(s["keypoints_2d"][:, 2], stored[i][perm, 2], rtol=1e-6)
    c = stored[index][..., 2]
    assert ((c > 0) & (c < 0.99)).sum() > 20  # scores, not 0/1


def test_verify_recomputes_the_inputs(noisy, tmp_path):
    import shutil

    from synth.atomic_io import sha256_file
    r = cli("verify", noisy)
    assert r.returncode == 0 and "OK" in r.stdout, r.stdout
    bad = tmp_path / "bad"
    shutil.copytree(noisy, bad)
    with h5py.File(bad / "shard-00001.h5", "r+") as f:
        kp = f["keypoints_2d"][7]
        k = int(np.argmax(kp[:, 2]))
        f["keypoints_2d"][7, k, 0] = kp[k, 0] + 0.5  # a moved detection: still a plausible one
    man = json.loads((bad / "manifest.json").read_text())
    man["shards"][1]["sha256"] = sha256_file(bad / "shard-00001.h5")
    (bad / "manifest.json").write_text(json.dumps(man))
    r = cli("verify", bad)
    assert r.returncode == 1 and "detector-noise recipe" in r.stdout, r.stdout


def test_clean_share_leaves_samples_exact_and_the_others_as_they_were(noisy, scratch):
    """noise.detector.clean_prob=P: a share P of the samples exact with confidence 1 (as ground-truth 2D gives
    them), drawn per sample; every other sample's input is the recipe's without the share."""
    out = scratch / "clean_share"
    _ok(cli("generate", "--out", out, "--detector-noise", *BASE, "noise.detector.clean_prob=0.4"))
    a, b = _read(noisy), _read(out)
    kp, tgt = b["keypoints_2d"], b["keypoints_2d_target"]
    exact = (kp[..., :2] == tgt).all(axis=(1, 2)) & (kp[..., 2] == 1).all(axis=1)
    assert abs(exact.mean() - 0.4) < 4 * np.sqrt(0.4 * 0.6 / N), exact.mean()
    np.testing.assert_array_equal(exact, D.clean_samples(b["seed"], 0.4))
    np.testing.assert_array_equal(kp[~exact], a["keypoints_2d"][~exact])
    assert not (a["keypoints_2d"][exact] == kp[exact]).all()  # those were noisy without the share
    for k in ("keypoints_2d_target", "camera", "joints_3d", "pose"):
        np.testing.assert_array_equal(a[k], b[k])
