"""Parametric motion primitives: each is a smooth function of time with randomised parameters.

A primitive is ``sample(rng) -> params`` and ``evaluate(params, t, style) -> (euler, root, trans)``:
``euler`` (T, 24, 3) local joint angles in degrees (conventions in ``limits``), ``root``
(T, 3) = (tilt, heading, lean) degrees, ``trans`` (T, 3) metres in a y-up world. Being
closed-form in t, any frame can be evaluated on its own, in any order. Parameters may
be scalars or per-frame arrays (T,): many sequences of one primitive are evaluated in
one call by repeating each sequence's parameters over its frames.

Angles are written for the left side; ``_set(..., side)`` mirrors them for the right.
"""
from typing import Any, Dict, Tuple, Union

import numpy as np

from .limits import MIRROR

#: a primitive's (or a style's) parameters: name -> scalar, or per-frame array (T,)
Params = Dict[str, Any]
#: what ``evaluate`` returns: euler (T, 24, 3) degrees, root (T, 3) degrees, trans (T, 3) metres
Evaluated = Tuple[np.ndarray, np.ndarray, np.ndarray]

TAU = 2.0 * np.pi
L_HIP, L_KNEE, L_ANKLE, L_FOOT, L_COLLAR, L_SHOULDER, L_ELBOW, L_WRIST = 1, 4, 7, 10, 13, 16, 18, 20
SPINE = (3, 6, 9)
NECK, HEAD = 12, 15


def _set(E, joint, x=0.0, y=0.0, z=0.0, side=1):
    """Add angles to a left joint (side=+1) or to its mirror (side=-1, (x, -y, -z)); side may be (T,)."""
    if np.ndim(side) == 0:
        j = joint if side > 0 else MIRROR[joint]
        E[:, j, 0] += x
        E[:, j, 1] += side * y
        E[:, j, 2] += side * z
        return
    rows = np.arange(E.shape[0])
    j = np.where(np.asarray(side) > 0, joint, MIRROR[joint])
    E[rows, j, 0] += x
    E[rows, j, 1] += side * y
    E[rows, j, 2] += side * z


def _spine(E, x=0.0, y=0.0, z=0.0):
    """Distribute a trunk bend/twist over the three spine joints."""
    for j, w in zip(SPINE, (0.4, 0.35, 0.25)):
        E[:, j, 0] += x * w
        E[:, j, 1] += y * w
        E[:, j, 2] += z * w


def smoothstep(x: Union[float, np.ndarray]) -> np.ndarray:
    """3x^2 - 2x^3 of x clipped to [0, 1], elementwise (x any shape)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def bump(t: np.ndarray, start: Union[float, np.ndarray], rise: Union[float, np.ndarray],
         hold: Union[float, np.ndarray], fall: Union[float, np.ndarray]) -> np.ndarray:
    """0 -> 1 -> 0 envelope (T,) of times t (T,) s: rises over ``rise`` s from ``start``, holds, falls."""
    return smoothstep((t - start) / rise) * (1.0 - smoothstep((t - start - rise - hold) / fall))


def sample_style(rng: np.random.Generator) -> Params:
    """Per-sequence posture: how this 'person' stands and holds their arms."""
    return {
        "arm_down": rng.uniform(66, 80), "arm_fwd": rng.uniform(-8, 10), "elbow": rng.uniform(6, 22),
        "hip_abd": rng.uniform(0, 5), "lean": rng.uniform(-3, 6), "head": rng.uniform(-10, 10),
        "neck_turn": rng.uniform(-15, 15), "collar": rng.uniform(-3, 6), "phase": rng.uniform(0, TAU),
    }


def base(T: int, st: Params) -> np.ndarray:
    """The standing posture of a style, (T, 24, 3) Euler degrees: arms at the sides, slightly bent."""
    E = np.zeros((T, 24, 3))
    for side in (1, -1):
        _set(E, L_SHOULDER, x=-st["arm_fwd"], z=-st["arm_down"], side=side)
        _set(E, L_ELBOW, y=-st["elbow"], side=side)
        _set(E, L_HIP, z=st["hip_abd"], side=side)
        _set(E, L_COLLAR, z=st["collar"], side=side)
    _spine(E, x=st["lean"])
    E[:, HEAD, 0] += st["head"]
    E[:, NECK, 1] += st["neck_turn"]
    return E


def _zero_root(T):
    return np.zeros((T, 3)), np.zeros((T, 3))


# ---- gait: walk, run, turn ---------------------------------------------

def _gait(E, t, p, st):
    """Cyclic leg and arm motion; returns the phase (T,)."""
    ph = TAU * p["freq"] * t + st["phase"]
    for side, off in ((1, 0.0), (-1, np.pi)):
        f = ph + off
        _set(E, L_HIP, x=-(p["hip"] * np.sin(f) + p["hip_bias"]), side=side)
        _set(E, L_KNEE, x=p["knee0"] + p["knee"] * np.maximum(0.0, np.sin(f + np.pi / 3)) ** 2, side=side)
        _set(E, L_ANKLE, x=p["ankle"] * np.sin(f - np.pi / 2), side=side)
        # arms swing opposite to the leg on their side
        _set(E, L_SHOULDER, x=-p["arm"] * np.sin(f + np.pi), side=side)
        _set(E, L_ELBOW, y=-(p["elbow"] + p["elbow_swing"] * (0.5 + 0.5 * np.sin(f + np.pi))), side=side)
    E[:, 0] = 0.0
    _spine(E, x=p["lean"], y=-p["twist"] * np.sin(ph))
    return ph


def sample_walk(rng: np.random.Generator) -> Params:
    return {"freq": rng.uniform(0.75, 1.05), "hip": rng.uniform(18, 32), "hip_bias": rng.uniform(0, 6),
            "knee0": rng.uniform(3, 10), "knee": rng.uniform(40, 60), "ankle": rng.uniform(5, 15),
            "arm": rng.uniform(8, 28), "elbow": rng.uniform(0, 12), "elbow_swing": rng.uniform(0, 15),
            "lean": rng.uniform(0, 5), "twist": rng.uniform(2, 8), "speed": rng.uniform(0.9, 1.5),
            "pelvis": rng.uniform(2, 6), "heading": rng.uniform(-180, 180)}


def sample_run(rng: np.random.Generator) -> Params:
    return {"freq": rng.uniform(1.25, 1.6), "hip": rng.uniform(32, 48), "hip_bias": rng.uniform(8, 18),
            "knee0": rng.uniform(15, 25), "knee": rng.uniform(60, 95), "ankle": rng.uniform(10, 20),
            "arm": rng.uniform(25, 45), "elbow": rng.uniform(65, 90), "elbow_swing": rng.uniform(0, 20),
            "lean": rng.uniform(5, 15), "twist": rng.uniform(5, 12), "speed": rng.uniform(2.5, 4.0),
            "pelvis": rng.uniform(4, 9), "heading": rng.uniform(-180, 180)}


def evaluate_walk(p: Params, t: np.ndarray, st: Params) -> Evaluated:
    T = len(t)
    E = base(T, st)
    ph = _gait(E, t, p, st)
    root = np.zeros((T, 3))
    root[:, 0] = 0.3 * p["lean"]
    root[:, 1] = p["heading"] + p["pelvis"] * np.sin(ph)
    h = np.radians(p["heading"])
    trans = np.zeros((T, 3))
    trans[:, 0] = np.sin(h) * p["speed"] * t
    trans[:, 2] = np.cos(h) * p["speed"] * t
    trans[:, 1] = -0.02 * np.abs(np.cos(ph)) * (p["speed"] / 1.2)
    return E, root, trans


evaluate_run = evaluate_walk


def sample_turn(rng: np.random.Generator) -> Params:
    p = sample_walk(rng)
    p.update({"hip": rng.uniform(6, 16), "knee": rng.uniform(15, 35), "arm": rng.uniform(3, 12),
              "turn": float(rng.choice([-1, 1])) * rng.uniform(90, 200), "turn_time": rng.uniform(1.0, 2.5),
              "start": rng.uniform(0.0, 0.8), "lead": rng.uniform(5, 20)})
    return p


def evaluate_turn(p: Params, t: np.ndarray, st: Params) -> Evaluated:
    """Stepping in place while turning; the upper body leads the pelvis into the turn."""
    T = len(t)
    E = base(T, st)
    ph = _gait(E, t, p, st)
    x = (t - p["start"]) / p["turn_time"]
    rate = 6.0 * np.clip(x, 0, 1) * (1 - np.clip(x, 0, 1))  # derivative of smoothstep
    sign = np.sign(p["turn"])
    _spine(E, y=sign * p["lead"] * rate)
    E[:, NECK, 1] += sign * 0.5 * p["lead"] * rate
    root = np.zeros((T, 3))
    root[:, 1] = p["heading"] + p["turn"] * smoothstep(x) + 0.5 * p["pelvis"] * np.sin(ph)
    trans = np.zeros((T, 3))
    trans[:, 1] = -0.01 * np.abs(np.cos(ph))
    return E, root, trans


# ---- squat and sit -------------------------------------------------------

def _legs_flexed(E, s, thigh, tilt, side_abd=0.0, knee_ratio=1.7):
    """Thighs at ``thigh`` deg from vertical with the pelvis tilted ``tilt`` forward; feet flat."""
    knee = np.clip(knee_ratio * thigh, 0, 140) * s
    hip = (thigh + tilt) * s
    for side in (1, -1):
        _set(E, L_HIP, x=-hip, z=side_abd * s, side=side)
        _set(E, L_KNEE, x=knee, side=side)
        _set(E, L_ANKLE, x=-(knee - thigh * s) * 0.8, side=side)  # shin angle, most of it taken by the ankle
    return knee


def sample_squat(rng: np.random.Generator) -> Params:
    return {"freq": rng.uniform(0.2, 0.5), "depth": rng.uniform(0.5, 1.0), "thigh": rng.uniform(60, 90),
            "tilt": rng.uniform(15, 35), "back": rng.uniform(0, 15), "arms": rng.uniform(0, 80),
            "abd": rng.uniform(5, 18), "heading": rng.uniform(-180, 180)}


def evaluate_squat(p: Params, t: np.ndarray, st: Params) -> Evaluated:
    T = len(t)
    E = base(T, st)
    s = p["depth"] * (0.5 - 0.5 * np.cos(TAU * p["freq"] * t + st["phase"]))
    _legs_flexed(E, s, p["thigh"], p["tilt"], p["abd"])
    _spine(E, x=p["back"] * s)
    E[:, HEAD, 0] -= 0.6 * p["tilt"] * s  # keep looking ahead
    for side in (1, -1):  # arms come forward to balance
        _set(E, L_SHOULDER, x=-p["arms"] * s, side=side)
    root = np.zeros((T, 3))
    root[:, 0] = p["tilt"] * s
    root[:, 1] = p["heading"]
    trans = np.zeros((T, 3))
    trans[:, 1] = -0.45 * s * np.sin(np.radians(p["thigh"]))
    return E, root, trans


def sample_sit(rng: np.random.Generator) -> Params:
    return {"down": rng.uniform(0.3, 1.5), "rise": rng.uniform(0.8, 1.5), "hold": rng.uniform(1.0, 4.0),
            "up": rng.uniform(0.8, 1.5), "thigh": rng.uniform(80, 95), "tilt": rng.uniform(-5, 8),
            "lean": rng.uniform(15, 30), "hands_fwd": rng.uniform(20, 45), "hands_elbow": rng.uniform(30, 70),
            "abd": rng.uniform(3, 12), "fidget": rng.uniform(0, 8), "heading": rng.uniform(-180, 180)}


def evaluate_sit(p: Params, t: np.ndarray, st: Params) -> Evaluated:
    """Standing, sitting down (leaning forward on the way), sitting, standing up."""
    T = len(t)
    E = base(T, st)
    s = bump(t, p["down"], p["rise"], p["hold"], p["up"])
    transit = 4.0 * s * (1.0 - s)  # the forward lean peaks half-way down
    tilt = p["tilt"] + p["lean"] * transit
    _legs_flexed(E, s, p["thigh"], tilt, p["abd"], knee_ratio=1.0)  # shins vertical, as on a chair
    for side in (1, -1):  # forearms towards the thighs, arms relaxed
        _set(E, L_SHOULDER, x=-p["hands_fwd"] * s, z=8 * s, side=side)
        _set(E, L_ELBOW, y=-p["hands_elbow"] * s, side=side)
    _spine(E, y=p["fidget"] * np.sin(TAU * 0.3 * t) * s)
    E[:, NECK, 1] += p["fidget"] * np.sin(TAU * 0.17 * t + 1.0)
    root = np.zeros((T, 3))
    root[:, 0] = tilt * s
    root[:, 1] = p["heading"]
    trans = np.zeros((T, 3))
    trans[:, 1] = -0.45 * s
    trans[:, 2] = -0.25 * s
    return E, root, trans


# ---- arm primitives: reach, wave -----------------------------------------

def sample_reach(rng: np.random.Generator) -> Params:
    return {"side": float(rng.choice([-1, 1])), "elev": rng.uniform(40, 150), "spread": rng.uniform(0, 50),
            "elbow_end": rng.uniform(0, 20), "start": rng.uniform(0.0, 0.6), "rise": rng.uniform(0.5, 1.2),
            "hold": rng.uniform(0.2, 1.5), "fall": rng.uniform(0.5, 1.2), "lean": rng.uniform(0, 25),
            "twist": rng.uniform(0, 20), "period": rng.uniform(2.5, 4.5), "heading": rng.uniform(-180, 180)}


def evaluate_reach(p: Params, t: np.ndarray, st: Params) -> Evaluated:
    """One arm reaches to a target in front (possibly high or to the side) and comes back, repeatedly."""
    T = len(t)
    E = base(T, st)
    tc = np.mod(t, p["period"])
    s = bump(tc, p["start"], p["rise"], p["hold"], p["fall"])
    side = p["side"]
    _set(E, L_SHOULDER, x=-p["elev"] * s, z=p["spread"] * s, side=side)
    # the arm straightens as it reaches: remove the style's elbow bend, keep elbow_end
    _set(E, L_ELBOW, y=(st["elbow"] - p["elbow_end"]) * s, side=side)
    low = np.clip((110.0 - p["elev"]) / 70.0, 0.0, 1.0)  # low targets bend the trunk
    _spine(E, x=p["lean"] * low * s, y=side * p["twist"] * s)
    root = np.zeros((T, 3))
    root[:, 1] = p["heading"]
    return E, root, np.zeros((T, 3))


def sample_wave(rng: np.random.Generator) -> Params:
    return {"side": float(rng.choice([-1, 1])), "elev": rng.uniform(-12, 12), "elbow": rng.uniform(70, 115),
            "amp": rng.uniform(15, 30), "freq": rng.uniform(1.5, 3.0), "start": rng.uniform(0.0, 0.6),
            "rise": rng.uniform(0.4, 0.9), "hold": rng.uniform(1.0, 3.0), "fall": rng.uniform(0.4, 0.9),
            "both": float(rng.uniform() < 0.2), "heading": rng.uniform(-180, 180)}


def evaluate_wave(p: Params, t: np.ndarray, st: Params) -> Evaluated:
    """Upper arm out to the side and rotated outwards, forearm up, hand waving side to side."""
    T = len(t)
    E = base(T, st)
    s = bump(t, p["start"], p["rise"], p["hold"], p["fall"])
    wave = p["amp"] * np.sin(TAU * p["freq"] * t) * s
    for side, w in ((p["side"], 1.0), (-p["side"], p["both"])):  # the other arm only when waving with both
        # undo the style's arm-down angle, rotate the arm outwards about its own axis (x when
        # horizontal), then flex the elbow: the forearm points up
        _set(E, L_SHOULDER, x=w * (st["arm_fwd"] - 90.0) * s, z=w * (st["arm_down"] + p["elev"]) * s, side=side)
        _set(E, L_ELBOW, y=w * (-(p["elbow"] - st["elbow"]) * s - wave), side=side)
    _spine(E, z=-p["side"] * 4.0 * s)
    root = np.zeros((T, 3))
    root[:, 1] = p["heading"]
    return E, root, np.zeros((T, 3))


# ---- kick ------------------------------------------------------------------

def sample_kick(rng: np.random.Generator) -> Params:
    return {"side": float(rng.choice([-1, 1])), "height": rng.uniform(45, 90), "wind": rng.uniform(10, 25),
            "period": rng.uniform(1.6, 2.6), "start": rng.uniform(0.0, 0.5), "chamber": rng.uniform(60, 100),
            "arms": rng.uniform(20, 40), "back": rng.uniform(5, 15), "heading": rng.uniform(-180, 180)}


def evaluate_kick(p: Params, t: np.ndarray, st: Params) -> Evaluated:
    """Wind-up (thigh back), fast forward kick with the knee extending at the top, recovery."""
    T = len(t)
    E = base(T, st)
    tc = np.mod(t - p["start"], p["period"]) / p["period"]  # phase of one kick in [0, 1)
    wind = np.sin(np.pi * np.clip(tc / 0.3, 0, 1))            # 0..0.3: wind-up
    kick = np.sin(np.pi * np.clip((tc - 0.3) / 0.45, 0, 1))   # 0.3..0.75: kick out and back
    ext = smoothstep((tc - 0.35) / 0.2) * (1 - smoothstep((tc - 0.55) / 0.2))  # knee straightens at the top
    side = p["side"]
    _set(E, L_HIP, x=p["wind"] * wind - p["height"] * kick, side=side)
    _set(E, L_KNEE, x=p["chamber"] * (0.6 * wind + kick) * (1.0 - 0.9 * ext), side=side)
    _set(E, L_ANKLE, x=25.0 * kick, side=side)
    _set(E, L_KNEE, x=12.0, side=-side)  # the support leg softens
    act = np.maximum(wind, kick)
    for s_ in (1, -1):  # arms out for balance
        _set(E, L_SHOULDER, z=p["arms"] * act, x=-10.0 * s_ * side * kick, side=s_)
    _spine(E, x=-p["back"] * kick)
    root = np.zeros((T, 3))
    root[:, 0] = -0.5 * p["back"] * kick
    root[:, 1] = p["heading"]
    root[:, 2] = side * 4.0 * act  # weight over the support leg (Rz > 0 tips the top to -x)
    return E, root, np.zeros((T, 3))


PRIMITIVES = {
    "walk": (sample_walk, evaluate_walk), "run": (sample_run, evaluate_run), "turn": (sample_turn, evaluate_turn),
    "squat": (sample_squat, evaluate_squat), "sit": (sample_sit, evaluate_sit),
    "reach": (sample_reach, evaluate_reach), "wave": (sample_wave, evaluate_wave), "kick": (sample_kick, evaluate_kick),
}
