"""ProceduralSource: sequences of randomised motion primitives, deterministic from a seed.

Sequence k plays primitive ``primitives[k % len(primitives)]`` (balanced classes)
with parameters, style, duration and perturbations drawn from a Generator seeded
by (seed, k): any frame of any sequence is reproducible on its own. Every pose is
clipped to the joint limits (``limits``) and checked against self-intersection on
a capsule model of a reference skeleton (``skeleton``); a frame whose perturbed
pose intersects falls back to the unperturbed primitive pose, which is designed
(and tested) to be free of intersections.
"""
import hashlib
import json
from typing import List, Sequence, Tuple

import numpy as np

from smpl_layer.rotations import euler_xyz_quat, quat_to_axis_angle

from ..source import Motion, MotionSource, SequenceInfo
from . import limits, skeleton
from .primitives import PRIMITIVES, sample_style

_TAG_SEQUENCE = 0x5EC


def _rng(seed, k):
    return np.random.default_rng(np.random.SeedSequence([int(seed), _TAG_SEQUENCE, int(k)]))


def perturbation(pert: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The smooth perturbation of a sequence's local angles, degrees (T, 24, 3), root row 0.

    pert (3, 2, 24, 3): amplitude, frequency (Hz) and phase of two sinusoids per angle; t (T,)
    seconds. Per sequence, so the (T, 2, 24, 3) terms of a shard never exist at once.
    """
    amp, freq, phase = pert
    delta = np.sum(amp * np.sin(2 * np.pi * freq * t[:, None, None, None] + phase), axis=1)
    delta[:, 0] = 0.0
    return delta


class ProceduralSource(MotionSource):
    kind = "procedural"

    def __init__(self, seed: int = 0, num_sequences: int = 1000, primitives: Sequence[str] = tuple(PRIMITIVES),
                 fps: float = 10.0, duration_s: Tuple[float, float] = (2.0, 6.0),
                 perturbation_deg: float = 6.0) -> None:
        self.seed = int(seed)
        self.primitives = list(primitives)
        self.fps = float(fps)
        self.duration_s = tuple(duration_s)
        self.perturbation_deg = float(perturbation_deg)
        self._seqs = []
        for k in range(int(num_sequences)):
            prim = self.primitives[k % len(self.primitives)]
            dur = _rng(self.seed, k).uniform(*self.duration_s)
            n = int(np.floor(dur * self.fps)) + 1
            self._seqs.append(SequenceInfo(f"procedural/{prim}/{k:05d}", n, self.fps, "neutral",
                                           {"primitive": prim, "k": k}))

    def sequences(self) -> List[SequenceInfo]:
        return self._seqs

    def _params(self, k):
        g = _rng(self.seed, k)
        g.uniform()  # the duration, drawn in __init__
        prim = self._seqs[k].meta["primitive"]
        style = sample_style(g)
        params = PRIMITIVES[prim][0](g)
        # smooth perturbations: two sinusoids per joint angle, random frequency and phase
        amp = g.normal(0.0, self.perturbation_deg / np.sqrt(2.0), (2, 24, 3))
        freq = g.uniform(0.1, 0.8, (2, 24, 3))
        phase = g.uniform(0.0, 2 * np.pi, (2, 24, 3))
        return prim, params, style, np.stack([amp, freq, phase])

    def euler(self, k: int, t: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Clipped local angles (T, 24, 3), root (T, 3) and trans (T, 3) of sequence k at times t (T,) s."""
        return self._euler_many([(k, np.asarray(t, np.float64))])[:3]

    def _euler_many(self, requests):
        """Evaluate several sequences, then limit and check all their frames in one batch.

        Sequences of one primitive are evaluated together (their parameters repeated over
        their frames): a shard costs 8 primitive calls, not one per sequence. Returns the
        angles E (T, 24, 3) degrees, root (T, 3), trans (T, 3) and the local quaternions of E
        (T, 24, 4), root row identity.
        """
        lens = np.array([len(t) for _, t in requests], np.int64)
        starts = np.concatenate([[0], np.cumsum(lens)])
        T = int(starts[-1])
        E0, root, trans, delta = np.empty((T, 24, 3)), np.empty((T, 3)), np.empty((T, 3)), np.empty((T, 24, 3))
        params = [self._params(k) for k, _ in requests]
        for prim in sorted({p[0] for p in params}):
            which = [i for i, p in enumerate(params) if p[0] == prim]
            rows = np.concatenate([np.arange(starts[i], starts[i + 1]) for i in which])
            n = lens[which]
            t = np.concatenate([requests[i][1] for i in which])
            per_frame = [{key: np.repeat([params[i][j][key] for i in which], n) for key in params[which[0]][j]}
                         for j in (1, 2)]
            E0[rows], root[rows], trans[rows] = PRIMITIVES[prim][1](per_frame[0], t, per_frame[1])
        for i, (_, t) in enumerate(requests):
            delta[starts[i]:starts[i + 1]] = perturbation(params[i][3], t)
        E0 = limits.clip(E0)
        E = limits.clip(E0 + delta)
        q = euler_xyz_quat(np.radians(E))  # the root row of E is 0: identity
        bad = skeleton.intersecting(E, q)
        if bad.any():
            E[bad] = E0[bad]
            q[bad] = euler_xyz_quat(np.radians(E0[bad]))
        return E, root, trans, q

    def load(self, index: int, frames: np.ndarray) -> Motion:
        return self.load_many([(index, frames)])[0]

    def load_many(self, requests: Sequence[Tuple[int, np.ndarray]]) -> List[Motion]:
        times = [np.asarray(f, np.float64) / self.fps for _, f in requests]
        E, root, trans, q = self._euler_many([(k, t) for (k, _), t in zip(requests, times)])
        q[:, 0] = skeleton.root_quat(root)
        pose = quat_to_axis_angle(q).reshape(len(E), 72).astype(np.float32)
        trans = trans.astype(np.float32)
        out, i = [], 0
        for t in times:
            n = len(t)
            out.append(Motion(pose[i:i + n], trans[i:i + n], None, "neutral"))
            i += n
        return out

    def fingerprint(self) -> dict:
        return {"kind": self.kind, "seed": self.seed,
                "sequences": hashlib.sha256(json.dumps([(s.name, s.num_frames) for s in self._seqs]).encode())
                .hexdigest()}
