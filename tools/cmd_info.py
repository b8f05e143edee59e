"""`xformer info [MODEL]`: load a body model and print what it holds."""
import numpy as np

from smpl_layer import BodyModel, BodyModelError


def add_arguments(p):
    p.add_argument("model", nargs="?", default="open",
                   help="model file, model folder, or open|open-male|open-female (default: open)")
    p.add_argument("--gender", choices=["neutral", "male", "female"], default=None)


def summarise(model):
    pose = np.zeros((1, 3 * model.num_joints), np.float32)
    out = model(pose)
    v = out.vertices[0]
    lines = [
        repr(model),
        f"  file      {model.path}",
        f"  sha256    {model.sha256}",
        f"  vertices  {model.num_vertices}   faces {len(model.faces)}   joints {model.num_joints}",
        f"  betas     {model.num_betas}   pose correctives {'yes' if model.posedirs is not None else 'no'}",
        f"  rest mesh extent (m) x {np.ptp(v[:, 0]):.3f}  y {np.ptp(v[:, 1]):.3f}  z {np.ptp(v[:, 2]):.3f}",
        f"  keypoint sets {', '.join(model.keypoint_sets)}",
    ]
    if model.metadata:
        lines.append(f"  source    {model.metadata.get('source', '?')}  licence {model.metadata.get('licence', '?')}")
    return "\n".join(lines)


def run(args):
    try:
        model = BodyModel.load(args.model, gender=args.gender)
    except BodyModelError as e:
        print(f"xformer info: {e}")
        return 2
    print(summarise(model))
    return 0
