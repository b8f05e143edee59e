"""`xformer generate / verify / merge` run as a user would (subprocesses), on real files."""
import filecmp
import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from synth_helpers import (  # noqa: F401
    REPO,
    cli,
    expected_count,
    scratch,
    tmp_path,
    write_corrupt,
    write_model,
    write_shape_files,
    write_smplh,
    write_smplx,
)

from synth.recipe import fit_camera, project
from synth.shards.reader import ShardDataset


@pytest.fixture(scope="module")
def model(scratch):
    return write_model(scratch / "test_body.npz")


@pytest.fixture(scope="module")
def amass_root(scratch):
    root = scratch / "amass"
    write_smplh(root / "CMU/01/01_01_poses.npz", n=241, fps=120.00004577636719, gender="female")
    write_smplh(root / "CMU/01/01_02_poses.npz", n=100, fps=30.0, gender="male", as_bytes=True, dmpls=False,
                num_betas=10, rate_key="mocap_frame_rate")
    write_smplx(root / "HDM05/bk/walk_stageii.npz", n=150, fps=59.94005994005994, gender="male", as_bytes=True)
    write_shape_files(root / "CMU/01")
    write_corrupt(root / "CMU/02/02_01_poses.npz")
    write_corrupt(root / "CMU/02/02_02_poses.npz", "nan")
    return root


def _ok(r):
    assert r.returncode == 0, f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    return r


def _read_all(d):
    ds = ShardDataset(d)
    out = {}
    for p in ds.shards:
        with h5py.File(p, "r") as f:
            for k in f:
                if k != "sources":
                    out.setdefault(k, []).append(f[k][()])
    return {k: np.concatenate(v) for k, v in out.items()}


# ---- AMASS: counts, skipped files, genders, verify, errors ----------------------------

def test_amass_counts_skips_genders_and_verify(tmp_path, model, amass_root):
    out = tmp_path / "amass_out"
    r = _ok(cli("generate", "--amass-root", amass_root, "--out", out, "--quiet", f"body.model={model}",
                "source.fps=10", "vertices=float32", "samples_per_shard=30"))
    assert "02_01_poses.npz" in r.stderr and "02_02_poses.npz" in r.stderr  # one line per skipped file
    man = json.loads((out / "manifest.json").read_text())
    skipped = {s["path"]: s["reason"] for s in man["skipped"]}
    assert set(skipped) == {"CMU/02/02_01_poses.npz", "CMU/02/02_02_poses.npz"}
    assert "NaN" in skipped["CMU/02/02_02_poses.npz"]
    counts = {s["name"]: s["samples"] for s in man["sources"]}
    want = {"CMU/01/01_01_poses.npz": expected_count(241, 120.00004577636719, 10),
            "CMU/01/01_02_poses.npz": expected_count(100, 30.0, 10),
            "HDM05/bk/walk_stageii.npz": expected_count(150, 59.94005994005994, 10)}
    assert counts == want and want["CMU/01/01_01_poses.npz"] == 21
    assert man["num_samples"] == sum(want.values()) and man["num_shards"] == 3
    d = _read_all(out)
    assert len(d["seed"]) == sum(want.values())
    ds = ShardDataset(out)
    by_source = {}
    for i in range(len(ds)):
        s = ds[i]
        by_source.setdefault(s["source"], []).append((int(s["frame_index"]), int(s["gender"])))
    # nearest frames in time; the file's gender (str or bytes); a single model file: not gendered
    frames = [f for f, _ in by_source["CMU/01/01_01_poses.npz"]]
    assert frames == [int(np.floor(k * 12.0000045776 + 0.5)) for k in range(21)]
    assert [f for f, _ in by_source["CMU/01/01_02_poses.npz"]] == list(range(0, 100, 3))
    assert {g for _, g in by_source["CMU/01/01_01_poses.npz"]} == {2}
    assert {g for _, g in by_source["CMU/01/01_02_poses.npz"]} == {1}
    v = _ok(cli("verify", out))
    assert "OK" in v.stdout and "model forward max error" in v.stdout
    # --strict turns a skipped file into a failure that names it
    s = cli("generate", "--amass-root", amass_root, "--out", tmp_path / "strict", "--quiet", "--strict",
            f"body.model={model}", "vertices=none")
    assert s.returncode == 2 and "02_01_poses.npz" in s.stderr  # bad input: exit 2


def test_gendered_model_folder(tmp_path, amass_root):
    folder = tmp_path / "models"
    folder.mkdir()
    for i, g in enumerate(("NEUTRAL", "MALE", "FEMALE")):
        write_model(folder / f"SMPL_{g}.npz", seed=i)
    out = tmp_path / "g"
    _ok(cli("generate", "--amass-root", amass_root, "--out", out, "--quiet", f"body.model={folder}", "vertices=none"))
    man = json.loads((out / "manifest.json").read_text())
    assert set(man["body_models"]) == {"neutral", "male", "female"}
    assert "OK" in _ok(cli("verify", out)).stdout  # each sample re-posed with its own gender's model


def test_file_broken_after_the_scan_fails_naming_it(tmp_path, model):
    root = tmp_path / "am"
    f = write_smplh(root / "CMU/01/01_01_poses.npz", n=60)
    out = tmp_path / "o"
    _ok(cli("generate", "--amass-root", root, "--out", out, "--quiet", f"body.model={model}", "vertices=none"))
    st = os.stat(f)
    data = bytearray(open(f, "rb").read())
    data[60:120] = b"x" * 60  # same size, same mtime: the scan cache still trusts it
    open(f, "wb").write(data)
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    for n in os.listdir(out):
        if n.startswith("shard-"):
            os.remove(out / n)
    r = cli("generate", "--amass-root", root, "--out", out, "--quiet", f"body.model={model}", "vertices=none")
    assert r.returncode == 1 and "01_01_poses.npz" in r.stderr and "rescan" in r.stderr


def test_open_model_default(tmp_path, amass_root):
    """The shipped open model: default generation, and AMASS with gendered files and sampled shapes."""
    out = tmp_path / "open"
    _ok(cli("generate", "--out", out, "--quiet", "--num-samples", 24, "source.procedural_sequences=3"))
    man = json.loads((out / "manifest.json").read_text())
    assert man["body_model"] == "open_body_neutral"
    with h5py.File(out / "shard-00000.h5", "r") as f:
        assert f["vertices"].dtype == np.float16 and f["vertices"].shape[1:] == (13348, 3)
        assert list(f.attrs["keypoint_names"])[:3] == ["nose", "L_eye", "R_eye"]
    assert "OK" in _ok(cli("verify", out)).stdout
    out2 = tmp_path / "open_amass"
    _ok(cli("generate", "--amass-root", amass_root, "--out", out2, "--quiet", "vertices=none"))
    d = _read_all(out2)
    assert set(np.unique(d["gender"])) == {1, 2}
    assert set(json.loads((out2 / "manifest.json").read_text())["body_models"]) == {"neutral", "male", "female"}
    file_betas = np.load(amass_root / "CMU/01/01_01_poses.npz")["betas"][:10]
    first = d["betas"][:21]  # the first sequence's samples: one sampled shape, not the file's
    assert np.allclose(first, first[0]) and not np.allclose(first[0], file_betas, atol=1e-3)
    assert "OK" in _ok(cli("verify", out2)).stdout


@pytest.mark.parametrize("args,needle", [
    (["source.fps=-1"], "source.fps"),
    (["rotation.yaw_deg=[30,-30]"], "rotation.yaw_deg"),
    (["--num-samples", "0"], "--num-samples"),
    (["vertices=float8"], "vertices must be none, float16 or float32"),
    (["--job-index", "2", "--job-count", "2"], "--job-index"),
    (["body.keypoints=h36m17"], "h36m17"),
    (["body.model=/nonexistent/model.npz"], "no such file"),
    (["--source", "amass"], "amass_root"),
    (["--amass-root", "/nonexistent/amass"], "not a folder"),
    (["--frobnicate"], "unrecognized"),
    (["--yaw", "-10", "10"], "unrecognized arguments: --yaw"),  # not a flag: the key is rotation.yaw_deg
])
def test_bad_arguments_exit_2(tmp_path, model, args, needle):
    overrides = [a for a in args if "=" in a]
    r = cli("generate", "--out", tmp_path / "x", "--quiet", *[a for a in args if a not in overrides],
            f"body.model={model}", *overrides)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr


# ---- key.sub=value overrides and the keys' help ------------------------------------

def _main(capsys, *args):
    """The CLI in this process: (exit code, stderr)."""
    from tools.cli import main

    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def test_override_sets_the_typed_field_and_reaches_the_shards(tmp_path):
    from tools.cli import build_parser
    from tools.cmd_generate import build_config

    settings = ("noise.detector.clean_prob=0.25", "crop.size=128", "source.duration_s=[1,3]", "seed=9")
    cfg = build_config(build_parser().parse_args(["generate", "--out", "unused", "--seed", "3", "--detector-noise",
                                                  *settings]))
    assert cfg.noise.model == "detector" and cfg.noise.detector.clean_prob == 0.25
    assert cfg.crop.size == 128 and type(cfg.crop.size) is int and cfg.source.duration_s == (1.0, 3.0)
    assert cfg.seed == 9  # the override comes after the flag
    out = tmp_path / "o"
    _ok(cli("generate", "--out", out, "--quiet", "--num-samples", 4, "--detector-noise", *settings,
            "source.procedural_sequences=1", "vertices=none"))
    with h5py.File(out / "shard-00000.h5", "r") as f:
        c = json.loads(f.attrs["config"])
    assert c["crop"]["size"] == 128 and c["noise"]["model"] == "detector" and c["seed"] == 9
    assert c["noise"]["detector"]["clean_prob"] == 0.25 and c["source"]["duration_s"] == [1.0, 3.0]


def test_override_paths_start_at_home_and_are_made_absolute(tmp_path, monkeypatch):
    """A key.sub=value word gets no ~ expansion from the shell: the config's paths get it here."""
    from tools.cli import build_parser
    from tools.cmd_generate import build_config

    monkeypatch.setenv("HOME", str(tmp_path))
    np.save(tmp_path / "reg.npy", np.zeros((17, 4)))
    args = build_parser().parse_args(["generate", "--out", "unused", "body.keypoint_regressor=~/reg.npy",
                                      "background_dir=~/missing"])
    cfg = build_config(args)
    assert cfg.body.keypoint_regressor == str(tmp_path / "reg.npy")
    assert cfg.background_dir == "~/missing"  # a path that does not exist stays as given


@pytest.mark.parametrize("override, message", [
    ("noise.detector.jiter_scale=2", "unknown config key 'noise.detector.jiter_scale' "
                                     "(did you mean 'noise.detector.jitter_scale'?); valid keys of noise.detector: "),
    ("crop.sise=128", "unknown config key 'crop.sise' (did you mean 'crop.size'?); valid keys of crop: size, margin"),
    ("num_sample=3", "unknown config key 'num_sample' (did you mean 'num_samples'?)"),
    ("crop.size=big", "crop.size: expected an integer, got 'big'"),
    ("rotation.yaw_deg=[1,2,3]", "rotation.yaw_deg: expected a list of 2 values, got [1, 2, 3]"),
    ("seed", "override 'seed' is not of the form key.sub=value"),
])
def test_bad_override_exits_2_naming_the_dotted_key(tmp_path, capsys, override, message):
    code, err = _main(capsys, "generate", "--out", tmp_path / "x", "--quiet", override)
    assert code == 2 and err.startswith(f"xformer generate: error: {message}"), err
    assert not (tmp_path / "x").exists()


def test_train_and_generate_say_the_same_of_a_bad_key(tmp_path, capsys):
    """One converter: the message of an unknown key is the same for both commands' configs."""
    from synth.config import CropConfig
    from train.config import OptimConfig
    from typed_config import unknown_key

    code, err = _main(capsys, "generate", "--out", tmp_path / "x", "crop.sise=1")
    assert code == 2 and err == f"xformer generate: error: {unknown_key(CropConfig, 'sise', 'crop')}\n"
    code, err = _main(capsys, "train", "--print-config", "optim.lrr=1")
    assert code == 2 and err == f"xformer train: {unknown_key(OptimConfig, 'lrr', 'optim')}\n"


def test_help_lists_every_key_with_its_dataclass_default(capsys):
    from synth.config import GenerateConfig
    from tools.cli import main
    from typed_config import config_keys

    with pytest.raises(SystemExit):
        main(["generate", "--help"])
    text = capsys.readouterr().out
    keys = list(config_keys(GenerateConfig))
    assert len(keys) > 60 and all(help for _, _, help in keys)  # every key says what it does
    for key, default, _ in keys:
        assert f"\n  {key}={default}" in text, key
    for line in ("  crop.size=224", "  rotation.yaw_deg=[-60.0, 60.0]", "  num_samples=null",
                 "  noise.detector.clean_prob=0.0",
                 "  source.primitives=[walk, run, squat, reach, wave, sit, kick, turn]"):
        assert "\n" + line in text, line
    assert "share of samples left exact with confidence 1" in text  # the field's help, from its metadata
    assert "--yaw" not in text and "--detector-clean" not in text and "--detector-noise" in text
    assert "--model" in text and "--num-samples" in text


# ---- procedural: the recipe's statistics ---------------------------------------------

def test_recipe_statistics(tmp_path, model):
    out = tmp_path / "stats"
    _ok(cli("generate", "--out", out, "--quiet", "--num-samples", 3000, "--workers", 2, f"body.model={model}",
            "vertices=none", "source.procedural_sequences=60", "noise.std_px=2", "noise.dropout_prob=0.1",
            "samples_per_shard=1000"))
    d = _read_all(out)
    n = len(d["seed"])
    assert n == 3000
    # rotation angles: in range and uniform (Kolmogorov-Smirnov distance to U[lo, hi])
    for col, (lo, hi) in enumerate([(-30, 30), (-30, 30), (-60, 60)]):
        a = np.sort(np.degrees(d["global_rotation"][:, col]))
        assert lo <= a[0] and a[-1] <= hi
        ks = np.abs(np.arange(1, n + 1) / n - (a - lo) / (hi - lo)).max()
        assert ks < 0.04, (col, ks)
    # re-projection of keypoints_3d through the camera is the target, exactly
    err = np.abs(project(d["keypoints_3d"], d["camera"]) - d["keypoints_2d_target"]).max()
    assert err < 1e-3
    # the crop-level jitter, recovered from the stored camera against a fresh fit: U[0.9, 1.1], U[-20, 20]
    cam0 = fit_camera(d["keypoints_3d"], 224, 0.1)
    cam = d["camera"].astype(np.float64)
    a = cam[:, 0] / cam0[:, 0]
    shift = cam[:, :1] * cam[:, 1:] - a[:, None] * (cam0[:, :1] * cam0[:, 1:] - 112) - 112
    assert 0.9 - 1e-4 <= a.min() and a.max() <= 1.1 + 1e-4
    assert abs(a.mean() - 1) < 0.005 and abs(a.std() - 0.2 / np.sqrt(12)) < 0.004
    assert np.abs(shift).max() <= 20 + 1e-3
    assert np.abs(shift.mean(0)).max() < 0.8 and np.abs(shift.std(0) - 40 / np.sqrt(12)).max() < 0.5
    # detector noise and dropout touch the input only
    vis = d["keypoints_2d"][..., 2]
    assert abs((vis == 0).mean() - 0.1) < 0.01
    diff = (d["keypoints_2d"][..., :2] - d["keypoints_2d_target"])[vis == 1]
    assert abs(diff.std() - 2.0) < 0.05
    # upright on average: the head above the ankles in the image
    assert (d["keypoints_3d"][:, 0, 1] < d["keypoints_3d"][:, 15, 1]).mean() > 0.97
    assert "OK" in _ok(cli("verify", out)).stdout


def test_yaml_config_with_overrides(tmp_path, model):
    cfg = tmp_path / "gen.yaml"
    cfg.write_text("seed: 42\nrotation:\n  yaw_deg: [-90, 90]\n  roll_deg: [0, 0]\nsamples_per_shard: 25\n"
                   "vertices: none\nsource:\n  procedural_sequences: 8\n")
    out = tmp_path / "y"
    _ok(cli("generate", "--config", cfg, "--out", out, "--quiet", "--num-samples", 50, "rotation.yaw_deg=[-10,10]",
            f"body.model={model}"))
    with h5py.File(out / "shard-00000.h5", "r") as f:
        c = json.loads(f.attrs["config"])
        assert c["seed"] == 42 and c["rotation"]["yaw_deg"] == [-10, 10] and c["rotation"]["roll_deg"] == [0, 0]
        assert f["seed"].shape == (25,) and "vertices" not in f
    bad = tmp_path / "bad.yaml"
    bad.write_text("rotation:\n  yew_deg: [0, 1]\n")
    r = cli("generate", "--config", bad, "--out", tmp_path / "z", "--quiet", f"body.model={model}")
    assert r.returncode == 2 and "yew_deg" in r.stderr


# ---- determinism, job partitions, crash and resume -----------------------------------

GEN = ["--num-samples", 2400, "--seed", 7, "--quiet", "samples_per_shard=60", "source.procedural_sequences=40"]


@pytest.fixture(scope="module")
def reference(scratch, model):
    out = scratch / "ref"
    _ok(cli("generate", "--out", out, "--workers", 1, *GEN, f"body.model={model}"))
    return out


def _same_dataset(a, b):
    names = sorted(n for n in os.listdir(a) if n.startswith("shard-") or n == "manifest.json")
    assert names == sorted(n for n in os.listdir(b) if n.startswith("shard-") or n == "manifest.json")
    assert len(names) == 41
    for n in names:
        assert filecmp.cmp(os.path.join(a, n), os.path.join(b, n), shallow=False), n


def test_identical_bytes_whatever_the_workers(tmp_path, model, reference):
    out = tmp_path / "w2"
    _ok(cli("generate", "--out", out, "--workers", 2, *GEN, f"body.model={model}"))
    _same_dataset(reference, out)


def test_array_jobs_then_merge(tmp_path, model, reference):
    out = tmp_path / "jobs"
    for i in range(3):
        _ok(cli("generate", "--out", out, "--job-index", i, "--job-count", 3, *GEN, f"body.model={model}"))
        if i < 2:  # not mergeable while a job is missing
            r = cli("merge", out)
            assert r.returncode == 1 and "no manifest" in r.stderr
    _ok(cli("merge", out))
    os.makedirs(tmp_path / "cmp")
    for n in os.listdir(out):
        if n.startswith("shard-") or n == "manifest.json":
            os.link(out / n, tmp_path / "cmp" / n)
    _same_dataset(reference, tmp_path / "cmp")


def test_kill_9_then_resume_gives_the_same_dataset(tmp_path, model, reference):
    out = tmp_path / "killed"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=REPO)
    p = subprocess.Popen([sys.executable, "-m", "tools.cli", "generate", "--out", str(out), "--workers", "2",
                          *map(str, GEN), f"body.model={model}"], cwd=REPO, env=env, start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 120:
        if out.exists() and len([n for n in os.listdir(out) if n.endswith(".h5")]) >= 3:
            break
        time.sleep(0.005)
    os.killpg(p.pid, signal.SIGKILL)  # the CLI and its workers, mid-run
    p.wait()
    time.sleep(0.2)
    done = [n for n in os.listdir(out) if n.endswith(".h5")]
    assert not (out / "manifest.json").exists() and 3 <= len(done) < 40, done
    r = _ok(cli("generate", "--out", out, "--workers", 2, *[a for a in GEN if a != "--quiet"], f"body.model={model}"))
    assert "resuming" in r.stderr
    assert not [n for n in os.listdir(out) if ".tmp-" in n]
    _same_dataset(reference, out)


def test_refuses_to_mix_datasets(tmp_path, model, reference):
    r = cli("generate", "--out", reference, *GEN, "seed=8", f"body.model={model}")
    assert r.returncode == 1 and "different dataset" in r.stderr


def test_verify_catches_tampering(tmp_path, reference):
    import shutil
    bad = tmp_path / "bad"
    shutil.copytree(reference, bad)
    with h5py.File(bad / "shard-00003.h5", "r+") as f:
        f["keypoints_2d_target"][5, 3, 0] += 0.5
    r = cli("verify", bad)
    assert r.returncode == 1 and "sha256" in r.stdout
    man = json.loads((bad / "manifest.json").read_text())
    from synth.atomic_io import sha256_file
    man["shards"][3]["sha256"] = sha256_file(bad / "shard-00003.h5")
    (bad / "manifest.json").write_text(json.dumps(man))
    r = cli("verify", bad)
    assert r.returncode == 1 and "re-projected" in r.stdout
    assert cli("verify", tmp_path / "missing").returncode == 2


# ---- the reader ---------------------------------------------------------------------

def test_shard_dataset_in_dataloader_workers(reference):
    import pickle
    torch = pytest.importorskip("torch")
    ds = ShardDataset(reference)
    assert len(ds) == 2400 and ds.keypoint_names[0] == "nose" and ds.crop_size == 224
    first = ds[61]
    assert first["index"] == 61 and first["source"].startswith("procedural/")
    assert first["vertices"].dtype == np.float16 and first["keypoints_2d"].shape == (17, 3)
    ds2 = pickle.loads(pickle.dumps(ds))  # after files were opened: handles are not pickled
    np.testing.assert_array_equal(ds2[61]["joints_3d"], first["joints_3d"])
    sub = torch.utils.data.Subset(ds, list(range(0, 2400, 97)))
    dl = torch.utils.data.DataLoader(sub, batch_size=5, num_workers=2,
                                     collate_fn=lambda b: [x["index"] for x in b])
    seen = [i for batch in dl for i in batch]
    assert seen == list(range(0, 2400, 97))


def test_render_hooks(tmp_path, model):
    """silhouettes / images call synth.render; skipped where it or offscreen GL is unavailable."""
    try:
        import synth.render.crops  # noqa: F401
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"synth.render not importable: {e}")
    out = tmp_path / "sil"
    r = cli("generate", "--out", out, "--quiet", "--num-samples", 12, f"body.model={model}", "vertices=none",
            "silhouettes=true", "images=rgb", "source.procedural_sequences=4")
    if r.returncode != 0 and ("EGL" in r.stderr or "GL" in r.stderr or "RenderError" in r.stderr):
        pytest.skip(f"offscreen GL unavailable: {r.stderr.strip().splitlines()[-1]}")
    _ok(r)
    with h5py.File(out / "shard-00000.h5", "r") as f:
        assert f["silhouette"].shape == (12, 224, 28) and f["silhouette"].chunks == (1, 224, 28)
        assert "vertices" not in f and f["images"].shape == (12,)
    s = ShardDataset(out)[3]
    assert s["silhouette"].shape == (224, 224) and s["silhouette"].dtype == bool and s["silhouette"].any()
    assert bytes(s["images"][:2]) == b"\xff\xd8"  # JPEG
