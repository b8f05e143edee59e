"""The newer torch APIs the code uses are guarded, so the declared floor (torch 2.0) is not broken by them:
each guard, with the newer API taken away as older torch lacks it, falls back to what that torch has."""
import torch

from train.model import graph_capture


def test_graph_capture_check_without_torch_compiler_is_exporting(monkeypatch):
    import torch._dynamo  # noqa: F401 (imported now: this torch's dynamo itself needs torch.compiler)

    monkeypatch.delattr(torch.compiler, "is_exporting")       # torch < 2.5
    compiling, exporting = graph_capture._compiler_checks()
    assert exporting() is False and compiling() is False
    monkeypatch.delattr(torch.compiler, "is_compiling")       # torch < 2.3: dynamo's own flag
    compiling, _ = graph_capture._compiler_checks()
    assert compiling is torch._dynamo.is_compiling  # (this torch's calls back into torch.compiler: not called)
    monkeypatch.delattr(torch, "compiler")                    # torch 2.0
    compiling, exporting = graph_capture._compiler_checks()
    assert compiling is torch._dynamo.is_compiling and exporting() is False
    monkeypatch.delattr(torch._dynamo, "is_compiling")        # nothing to ask: never compiling
    compiling, _ = graph_capture._compiler_checks()
    assert compiling() is False


def test_grad_scaler_without_torch_amp_grad_scaler(monkeypatch):
    from train.engine.trainer import _grad_scaler

    assert isinstance(_grad_scaler(False), torch.amp.GradScaler)
    monkeypatch.delattr(torch.amp, "GradScaler")              # torch < 2.3
    s = _grad_scaler(False)
    assert type(s).__module__.startswith("torch.cuda.amp") or type(s).__module__.startswith("torch.amp")
    assert not s.is_enabled()


def test_checkpoint_load_without_mmap(monkeypatch, tmp_path):
    import train.engine.checkpoint as ck

    path = ck.save_checkpoint(tmp_path / "c.pt", {"step": 3, "model": {"w": torch.ones(2)}})
    monkeypatch.setattr(ck, "_LOAD_HAS_MMAP", False)        # torch < 2.1: no mmap argument
    real = torch.load

    def old_load(f, map_location=None, weights_only=False):
        return real(f, map_location=map_location, weights_only=weights_only)
    monkeypatch.setattr(torch, "load", old_load)
    assert ck.load_checkpoint(path, mmap=True)["step"] == 3
