"""`xformer export`: ONNX of the full and the keypoint-only model, checked against PyTorch."""
import pytest
import torch
from model_writers import random_model, write_npz
from train_stubs import model_spec_for

from train.engine.checkpoint import save_checkpoint
from train.tasks.spec import build_task

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    body = str(write_npz(d / "body.npz", random_model(num_vertices=300, num_faces=600)))
    spec = model_spec_for({"name": "small", "body_model": body, "keypoint_set": "smpl24",
                           "xformer": {"d_model": 32, "num_heads": 2, "gcn_hidden": 32, "gcn_blocks": 1,
                                       "decoder_channels": [16, 16, 16]}})
    task = build_task(spec)
    return save_checkpoint(d / "ck.pt", {"model": task.model.state_dict(), "model_spec": spec, "step": 0})


@pytest.mark.parametrize("extra", [[], ["--keypoint-only"]])
def test_export_matches_pytorch(checkpoint, tmp_path, extra, capsys):
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from tools.cli import main

    out = tmp_path / "m.onnx"
    rc = main(["export", str(checkpoint), "--onnx", str(out), "--image-size", "64", *extra])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert out.exists() and "checked against PyTorch" in text.out
