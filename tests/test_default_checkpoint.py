"""The shipped ``default`` checkpoint: a weights-only file of the keypoint branch as configured in
``keypoint_mocap``, with its model card, and as accurate on held-out CMU motion as its card says
(`xformer eval` with no checkpoint argument uses it)."""
import json

import pytest
import torch
from synth_helpers import cli

from train.engine.checkpoint import DEFAULT_CHECKPOINT
from train.tasks.weights import WEIGHTS_FORMAT


@pytest.fixture(scope="module")
def shipped():
    assert DEFAULT_CHECKPOINT.is_file(), f"{DEFAULT_CHECKPOINT} is not in the package"
    return torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=True)  # no code runs on load


def test_weights_only_file_with_card(shipped):
    assert shipped["format"] == WEIGHTS_FORMAT
    assert DEFAULT_CHECKPOINT.stat().st_size < 5e6  # a few MB at most
    assert set(shipped) <= {"format", "model", "model_spec", "config_json", "card_json", "step"}
    card = json.loads(shipped["card_json"])
    ours, peer = card["results"]["keypoint branch"], card["results"]["MLP lifter (peer)"]
    from tools import heldout_sets

    for sets in (ours["heldout"], peer["heldout"]):
        assert set(sets) == set(heldout_sets.set_names(tuple(heldout_sets.SETS)))
    assert set(ours["body_model"]) == set(ours["heldout"])
    assert ours["params"] == sum(v.numel() for v in shipped["model"].values() if v.is_floating_point())
    assert any("xformer train --config keypoint_mocap" in c for c in card["commands"])
    assert "CMU" in card["data"]["licence"]


def test_network_is_the_keypoint_mocap_recipe(shipped):
    from tools.cmd_train import resolve_config_path
    from train.config import load_config

    recipe = load_config(resolve_config_path("keypoint_mocap")).model.xformer
    stored = shipped["model_spec"]["xformer"]
    for key in ("mesh_sizes", "d_model", "gcn_hidden", "gcn_blocks", "n_back", "keypoint_tokens", "global_pool"):
        got = stored[key]
        want = getattr(recipe, key)
        assert (tuple(got) if isinstance(got, list) else got) == want, key


def test_weights_load_as_stored_and_the_inference_form_gives_the_networks_outputs(shipped):
    from train.model.inference import fast_inference
    from train.tasks.weights import load_task

    model = load_task("default").task.model
    state = model.state_dict()
    assert {k: v.shape for k, v in state.items()} == {k: v.shape for k, v in shipped["model"].items()}
    fast = fast_inference(model)
    g = torch.Generator().manual_seed(0)
    for batch in (1, 4):
        kp, conf = torch.rand(batch, 17, 2, generator=g) * 1.6 - 0.8, torch.rand(batch, 17, generator=g)
        with torch.no_grad():
            ref, got = model(keypoints=kp, keypoint_confidence=conf), fast(keypoints=kp, keypoint_confidence=conf)
        for r, f in ((ref.joints, got.joints), (ref.vertices, got.vertices), (ref.camera, got.camera)):
            torch.testing.assert_close(f, r, atol=1e-4, rtol=1e-5)
    assert all(torch.equal(v, shipped["model"][k]) for k, v in model.state_dict().items())


def test_eval_without_checkpoint_reproduces_the_card(tmp_path, shipped):
    """Held-out subjects generated here, clean and with detector-like 2D (another seed than the card's
    sets): within 25 % of the card; the noisy copy is the harder one, as on the card."""
    from tools.heldout_sets import DETECTOR_NOISE

    base = ["generate", "--model", "open", "--num-samples", 300, "--seed", 7, "--source", "cmu", "--split", "test",
            "--workers", 1, "--quiet", "jitter.shift_px=0", "jitter.scale=[1,1]"]
    for args in (base + ["--out", tmp_path / "clean"], base + list(DETECTOR_NOISE) + ["--out", tmp_path / "noisy"],
                 ["eval", "default", f"subjects={tmp_path / 'clean'}", f"subjects_noisy={tmp_path / 'noisy'}",
                  "--json", tmp_path / "eval.json"]):
        r = cli(*args, timeout=600)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    got = json.loads((tmp_path / "eval.json").read_text())["sources"]
    card = json.loads(shipped["card_json"])["results"]["keypoint branch"]["heldout"]
    for name in ("subjects", "subjects_noisy"):
        g, c = got[name]["kp"], card[name]
        assert g["mpjpe"] < 1.25 * c["mpjpe"] and g["pa_mpjpe"] < 1.25 * c["pa_mpjpe"], (name, g, c)
        assert g["pve"] > g["mpjpe"] > g["pa_mpjpe"] > 0
    assert got["subjects_noisy"]["kp"]["mpjpe"] > got["subjects"]["kp"]["mpjpe"]
