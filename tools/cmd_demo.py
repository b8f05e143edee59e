"""`xformer demo`: the main job end to end on built-in defaults (grows with the project)."""
from tools.cmd_info import summarise

from smpl_layer import BodyModel, BodyModelError


def add_arguments(p):
    p.add_argument("--model", default="open", help="body model (default: the shipped open model)")
    p.add_argument("--out", default="demo_out", help="folder for everything the demo writes")


def run(args):
    try:
        model = BodyModel.load(args.model)
    except BodyModelError as e:
        print(f"xformer demo: {e}")
        return 2
    print(summarise(model))
    return 0
