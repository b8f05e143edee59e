"""Numpy SMPL-family body layer (SMPL, SMPL-H, SMPL-X, and the open body model)."""
from .errors import BodyModelError, InputError
from .global_rotation import rotate_about_pelvis
from .keypoints import COCO17, H36M17, SMPL_JOINTS, SMPL_PARENTS, KeypointSet
from .model import BodyModel, BodyOutput

__all__ = ["BodyModel", "BodyOutput", "BodyModelError", "InputError", "KeypointSet", "rotate_about_pelvis",
           "COCO17", "H36M17", "SMPL_JOINTS", "SMPL_PARENTS"]
__version__ = "0.1.0"
