"""The frames of the sample recipe and the rotations between them (pure numpy, batched, float64).

Frames (docs/conventions.md): the body/world frame is y-up with the rest body
facing +z; the camera frame is x right, y down, z forward. A y-up body upright
and facing the camera has root orientation ``R0 = Rx(pi)`` in the camera frame.
"""
import numpy as np

from smpl_layer.rotations import Angle, rot_x, rot_y, rot_z

# y-up body frame -> camera frame (x right, y down, z forward): upright, facing the camera.
CANONICAL = np.diag([1.0, -1.0, -1.0])
# AMASS z-up world -> y-up world: Rx(-90 deg) maps (x, y, z) to (x, z, -y).
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def camera_rotation(roll: Angle, pitch: Angle, yaw: Angle) -> np.ndarray:
    """The paper's random global rotation (..., 3, 3) about the camera axes, angles (...) radians.

    R = Rz(roll) @ Rx(pitch) @ Ry(yaw): roll about the optical axis z, pitch about
    the horizontal image axis x, yaw about the vertical image axis y (the body
    turning left/right). Yaw is applied first, in the body's upright pose, so it
    stays a pure turn whatever the roll and pitch.
    """
    return rot_z(roll) @ rot_x(pitch) @ rot_y(yaw)


def heading_angle(R: np.ndarray) -> np.ndarray:
    """Heading (rotation about the vertical y axis) of y-up world orientations (..., 3, 3).

    Swing-twist decomposition R = Ry(h) @ S, with S a swing about a horizontal
    axis: h is the twist angle of R's quaternion about y. Well defined for every
    orientation but a 180-degree swing (then h = 0), unlike the projected
    forward vector, which breaks down for a body lying face up or down.
    """
    R = np.asarray(R, np.float64)
    # With the quaternion (w, x, y, z) of R, the twist angle is 2 atan2(y, w), and
    # R02 - R20 = 4 w y, R00 + R22 = 2 (w^2 - y^2): the same angle without square roots.
    return np.arctan2(R[..., 0, 2] - R[..., 2, 0], R[..., 0, 0] + R[..., 2, 2])


def canonical_transform(world_root: np.ndarray) -> np.ndarray:
    """G (..., 3, 3) taking a y-up world body to the canonical camera-facing orientation.

    G = R0 @ Ry(-h): removes the heading h of the root and maps y-up to the camera
    frame; the body's own lean (the swing part) is kept.
    """
    return CANONICAL @ rot_y(-heading_angle(world_root))
