"""`xformer export CHECKPOINT --onnx out.onnx [--keypoint-only]`: ONNX, checked against PyTorch.

Full model: ``images (B,3,H,W)`` -> ``joints, vertices, camera, keypoints``.
Keypoint-only (``--keypoint-only``, or a checkpoint of the keypoint-only
model): ``keypoints (B,K,2), confidence (B,K)`` -> ``joints, vertices, camera``.
The batch dimension is dynamic.  After writing, the file is run with
onnxruntime on fresh random inputs (another batch size than the export's)
and compared with PyTorch; ``--atol`` is the largest difference accepted.
``onnx`` (and ``onnxruntime`` for the check) are optional dependencies: without
them the command explains what to install and exits with code 3.
"""
import sys
from pathlib import Path


def add_arguments(p):
    p.add_argument("checkpoint", help="checkpoint file or run folder")
    p.add_argument("--onnx", required=True, help="output .onnx file")
    p.add_argument("--keypoint-only", action="store_true", help="export only the keypoint branch")
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--atol", type=float, default=1e-4, help="max |onnx - torch| accepted (metres / [-1,1])")
    p.add_argument("--no-check", action="store_true", help="skip the onnxruntime comparison")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="full unpickling of the checkpoint (only for files you wrote yourself: a pickle can run code)")


def _wrappers():
    from torch import nn

    class Keypoints(nn.Module):
        """(keypoints, confidence) -> (joints, vertices, camera); ``has_image`` is passed as a
        batch-shaped tensor so that neither exporter meets a data-dependent ``torch.full``."""

        def __init__(self, model):
            super().__init__()
            self.model = model

        def forward(self, keypoints, confidence):
            no_image = keypoints[:, 0, 0] != keypoints[:, 0, 0]  # all False (NaN-free input), traced
            out = self.model(keypoints=keypoints, keypoint_confidence=confidence, has_image=no_image,
                             need_consistency=False)
            return out.joints, out.vertices, out.camera

    class Full(nn.Module):
        """images -> (joints, vertices, camera, keypoints): keypoints decoded from the heatmaps."""

        def __init__(self, model):
            super().__init__()
            self.model = model

        def forward(self, images):
            with_image = images[:, 0, 0, 0] == images[:, 0, 0, 0]  # all True
            out = self.model(images, has_image=with_image, need_consistency=False)
            return out.joints, out.vertices, out.camera, out.keypoints

    return Keypoints, Full


def _missing(name):
    try:
        __import__(name)
        return False
    except ImportError:
        return True


def _export(module, inputs, path, input_names, output_names, opset):
    """Try the TorchScript exporter, then the dynamo exporter; return the error text of both on failure."""
    import inspect
    import warnings

    import torch

    # the network's Python branches on batch composition are constant for a fixed input kind
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.onnx.*")
    dyn = {n: {0: "batch"} for n in input_names}
    errors = []
    try:
        # torch < 2.5 has no `dynamo` switch: its export is the TorchScript one
        legacy = {"dynamo": False} if "dynamo" in inspect.signature(torch.onnx.export).parameters else {}
        torch.onnx.export(module, inputs, str(path), input_names=input_names, output_names=output_names,
                          dynamic_axes=dyn, opset_version=opset, **legacy)
        return None
    except Exception as e:  # noqa: BLE001 - report and try the other exporter
        errors.append(f"torchscript exporter: {type(e).__name__}: {str(e).splitlines()[0][:300]}")
    if not _missing("onnxscript"):
        try:
            batch = torch.export.Dim("batch", min=1, max=4096)
            shapes = tuple({0: batch} for _ in input_names)
            torch.onnx.export(module, inputs, str(path), input_names=input_names, output_names=output_names,
                              dynamic_shapes=shapes, opset_version=max(opset, 18), dynamo=True)
            return None
        except Exception as e:  # noqa: BLE001
            errors.append(f"dynamo exporter: {type(e).__name__}: {str(e).splitlines()[0][:300]}")
    else:
        errors.append("dynamo exporter: onnxscript not installed")
    return "; ".join(errors)


def run(args):
    from tools.cli import missing_extra_message

    if _missing("onnx"):
        print(missing_extra_message("export", "onnx", "export"), file=sys.stderr)
        return 2
    import numpy as np
    import torch

    from train.config import ConfigError
    from train.engine.checkpoint import CheckpointError
    from train.tasks.weights import load_task
    KeypointInference, XFormerInference = _wrappers()

    try:
        model = load_task(args.checkpoint, trust=args.trust_checkpoint).task.model
    except (ConfigError, CheckpointError) as e:
        print(f"xformer export: {e}", file=sys.stderr)
        return 2
    keypoint_only = args.keypoint_only or not model.cfg.use_image
    g = torch.Generator().manual_seed(0)
    k = model.num_keypoints

    def make_inputs(b):
        if keypoint_only:
            return (torch.rand(b, k, 2, generator=g) * 1.6 - 0.8, torch.ones(b, k))
        return (torch.randn(b, 3, args.image_size, args.image_size, generator=g),)

    if keypoint_only:
        module = KeypointInference(model)
        in_names, out_names = ["keypoints", "confidence"], ["joints", "vertices", "camera"]
    else:
        module, in_names, out_names = XFormerInference(model), ["images"], ["joints", "vertices", "camera", "keypoints"]
    module.eval()
    out = Path(args.onnx)
    out.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        err = _export(module, make_inputs(2), out, in_names, out_names, args.opset)
    if err:
        print(f"xformer export: the network could not be exported to ONNX ({err})", file=sys.stderr)
        return 1
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB): inputs {in_names} -> outputs {out_names}")
    if args.no_check:
        return 0
    if _missing("onnxruntime"):
        print(f"{missing_extra_message('export', 'onnxruntime', 'export')}; {out} was written but NOT checked "
              "against PyTorch (--no-check skips the check)", file=sys.stderr)
        return 2
    import onnxruntime as ort

    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    inputs = make_inputs(3)
    with torch.no_grad():
        ref = module(*inputs)
    got = sess.run(None, {n: t.numpy() for n, t in zip(in_names, inputs)})
    worst = 0.0
    for name, a, b in zip(out_names, got, ref):
        d = float(np.abs(a - b.numpy()).max())
        worst = max(worst, d)
        print(f"  {name:10s} {tuple(a.shape)}  max |onnx - torch| = {d:.2e}")
    if worst > args.atol:
        print(f"xformer export: onnxruntime differs from PyTorch by {worst:.2e} > --atol {args.atol}", file=sys.stderr)
        return 1
    print(f"checked against PyTorch with onnxruntime: max difference {worst:.2e} <= {args.atol}")
    return 0
