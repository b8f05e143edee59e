"""Joint limits for procedural poses, in the local xyz Euler angles of ``skeleton.local_rotations``.

Angles in degrees, R = Rx(x) Ry(y) Rz(z) in the joint's rest frame (SMPL: every
rest frame is aligned with the body, y up, facing +z, left at +x). Ranges are
written for the left side; the right side mirrors them through the sagittal
plane, (x, y, z) -> (x, -y, -z). Meanings on the left side:

- hip: x < 0 flexes the thigh forward, z > 0 abducts (outwards), y twists;
- knee: x > 0 flexes; ankle: x > 0 points the toes down;
- spine, neck, head: x > 0 bends forward, y twists, z bends sideways;
- shoulder: z < 0 lowers the arm from the T-pose (about -75 at the side),
  x < 0 swings it forward (x about -90 with the arm down points it forward);
- elbow: y < 0 flexes the forearm towards the front.

They are conservative ranges of motion (roughly the clinical ones, narrowed where
SMPL's linear skinning folds the mesh), not a model of coupled limits.
"""
import numpy as np

LEFT_LIMITS = {  # joint: ((x lo, x hi), (y lo, y hi), (z lo, z hi))
    1: ((-130, 30), (-35, 35), (-8, 40)),      # L_hip
    3: ((-15, 40), (-20, 20), (-15, 15)),      # spine1
    4: ((0, 145), (-5, 5), (-5, 5)),           # L_knee
    6: ((-15, 35), (-20, 20), (-12, 12)),      # spine2
    7: ((-30, 45), (-15, 15), (-15, 15)),      # L_ankle
    9: ((-15, 30), (-20, 20), (-12, 12)),      # spine3
    10: ((-30, 30), (-5, 5), (-5, 5)),         # L_foot
    12: ((-30, 40), (-40, 40), (-20, 20)),     # neck
    13: ((-10, 10), (-15, 15), (-10, 25)),     # L_collar
    15: ((-25, 30), (-40, 40), (-20, 20)),     # head
    16: ((-170, 60), (-60, 60), (-85, 90)),    # L_shoulder
    18: ((-45, 45), (-150, 0), (-5, 5)),       # L_elbow
    20: ((-60, 60), (-60, 60), (-30, 30)),     # L_wrist
    22: ((-20, 20), (-20, 20), (-20, 20)),     # L_hand
}
MIRROR = {1: 2, 4: 5, 7: 8, 10: 11, 13: 14, 16: 17, 18: 19, 20: 21, 22: 23}
CENTRE = (3, 6, 9, 12, 15)


def _table():
    lo = np.zeros((24, 3))
    hi = np.zeros((24, 3))
    for j, rng in LEFT_LIMITS.items():
        r = np.array(rng, np.float64)
        lo[j], hi[j] = r[:, 0], r[:, 1]
        if j in MIRROR:  # (x, y, z) -> (x, -y, -z): flip and swap the y and z bounds
            m = MIRROR[j]
            lo[m] = [r[0, 0], -r[1, 1], -r[2, 1]]
            hi[m] = [r[0, 1], -r[1, 0], -r[2, 0]]
    return lo, hi


LIMITS_LO, LIMITS_HI = _table()  # (24, 3) degrees; the root row (0) is unused (zero)


def clip(euler_deg: np.ndarray) -> np.ndarray:
    """Clip (T, 24, 3) local Euler angles (degrees) to the limits; the root row is left alone."""
    out = np.clip(euler_deg, LIMITS_LO, LIMITS_HI)
    out[:, 0] = euler_deg[:, 0]
    return out


def within(euler_deg: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """(T,) bool: every non-root joint angle of (T, 24, 3) degrees lies inside its limits."""
    e = euler_deg[:, 1:]
    return np.all((e >= LIMITS_LO[1:] - tol) & (e <= LIMITS_HI[1:] + tol), axis=(1, 2))
