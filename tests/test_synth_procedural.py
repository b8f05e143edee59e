"""Procedural motion: every primitive, limits respected, no self-intersection, determinism."""
import numpy as np
import pytest

from smpl_layer.rotations import axis_angle_to_matrix, euler_xyz_quat
from synth.config import PRIMITIVES
from synth.motion.procedural import ProceduralSource, limits, skeleton
from synth.motion.procedural.source import perturbation


@pytest.fixture(scope="module")
def src():
    return ProceduralSource(seed=5, num_sequences=64, fps=10.0)


def test_all_primitives_balanced(src):
    prims = [s.meta["primitive"] for s in src.sequences()]
    assert set(prims) == set(PRIMITIVES) and all(prims.count(p) == 8 for p in PRIMITIVES)
    assert all(21 <= s.num_frames <= 61 for s in src.sequences())  # 2-6 s at 10 fps


def test_limits_and_no_self_intersection(src):
    reqs = [(k, np.arange(s.num_frames) / 10.0) for k, s in enumerate(src.sequences())]
    E, root, trans, _ = src._euler_many(reqs)
    assert limits.within(E).all()
    assert not skeleton.collisions(skeleton.forward_kinematics(skeleton.local_rotations(E))).any()
    # the perturbations are really there (not all frames fell back to the clean primitive)
    E0 = np.concatenate([src.euler(k, t)[0] for k, t in reqs[:4]])
    assert np.abs(E0).max() > 30


def test_collision_check_catches_crossing_legs_and_arm_in_torso():
    E = np.zeros((3, 24, 3))
    E[0, 1, 2] = -45  # left thigh swung across the right one
    E[1, 16, 2] = -60
    E[1, 16, 1] = -80  # arm swung in front of the body...
    E[1, 18, 1] = -150  # ...and the forearm folded into the chest
    J = skeleton.forward_kinematics(skeleton.local_rotations(E))
    assert skeleton.collisions(J)[0]
    assert not skeleton.collisions(J)[2]  # the T-pose


def test_segment_distance_against_brute_force():
    rng = np.random.default_rng(0)
    p1, q1, p2, q2 = rng.normal(0, 1, (4, 100, 3))
    d = skeleton.segment_distance(p1, q1, p2, q2)
    s = np.linspace(0, 1, 101)
    a = p1[:, None] + s[None, :, None] * (q1 - p1)[:, None]
    b = p2[:, None] + s[None, :, None] * (q2 - p2)[:, None]
    brute = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1).min(axis=(1, 2))
    assert (d <= brute + 1e-9).all() and (brute - d < 4e-2).all()


def test_deterministic_and_any_frame_on_its_own(src):
    other = ProceduralSource(seed=5, num_sequences=64, fps=10.0)
    a = src.load(9, np.arange(20))
    b = other.load(9, np.array([7, 3]))
    np.testing.assert_array_equal(a.pose[[7, 3]], b.pose)
    c = ProceduralSource(seed=6, num_sequences=64, fps=10.0).load(9, np.arange(20))
    assert not np.allclose(a.pose, c.pose)


def test_root_upright_in_y_up(src):
    mo = src.load_many([(k, np.arange(5)) for k in range(16)])
    R = axis_angle_to_matrix(np.concatenate([m.pose[:, :3] for m in mo]).astype(np.float64))
    assert (R[:, 1, 1] > 0.7).all()  # leans at most ~45 degrees (squats, sitting down)


def _all_pairs_collisions(J):
    """Every capsule pair measured exactly (the check before pairs were culled on a bound)."""
    a, b, c, d = (J[:, skeleton._IDX[:, i]] for i in range(4))
    return np.any(skeleton.segment_distance(a, b, c, d) < skeleton._MIN_DIST, axis=1)


def test_culled_collision_check_decides_as_every_pair_measured():
    rng = np.random.default_rng(3)
    E = rng.uniform(-180, 180, (3000, 24, 3))  # wild poses: most collide somewhere
    J = skeleton.forward_kinematics(skeleton.local_rotations(E))
    src = ProceduralSource(seed=2, num_sequences=40, perturbation_deg=30.0)
    E_src = src._euler_many([(k, np.arange(s.num_frames) / 10.0) for k, s in enumerate(src.sequences())])[0]
    J = np.concatenate([J, skeleton.forward_kinematics(skeleton.local_rotations(E_src))])
    # and frames scaled so that their closest pair (relative to its threshold) sits at the
    # threshold, within rounding, on either side: distances scale with the skeleton
    a, b, c, d = (J[:, skeleton._IDX[:, i]] for i in range(4))
    ratio = skeleton.segment_distance(a, b, c, d) / skeleton._MIN_DIST
    free = np.nonzero(ratio.min(axis=1) > 1)[0][:3]
    edge = [J[f] * (1 + eps) / ratio[f].min() for f in free for eps in (-1e-12, -1e-15, 0.0, 1e-15, 1e-12, 1e-9)]
    J = np.concatenate([J, np.array(edge)])
    want = _all_pairs_collisions(J)
    assert 0.05 < want.mean() < 0.95  # both answers well represented
    assert want[-18:].any() and not want[-18:].all()
    np.testing.assert_array_equal(skeleton.collisions(J), want)


def test_perturbation_per_sequence_equals_the_whole_shard_formula(src):
    """The terms of every sequence stacked into one (T, 2, 24, 3) product, as the source computed
    them before: the same bits."""
    reqs = [(k, np.arange(s.num_frames) / 10.0) for k, s in enumerate(src.sequences())]
    pert = np.concatenate([np.repeat(src._params(k)[3][None], len(t), axis=0) for k, t in reqs])
    amp, freq, phase = pert[:, 0], pert[:, 1], pert[:, 2]
    tt = np.concatenate([t for _, t in reqs])[:, None, None, None]
    want = np.sum(amp * np.sin(2 * np.pi * freq * tt + phase), axis=1)
    want[:, 0] = 0.0
    got = np.concatenate([perturbation(src._params(k)[3], t) for k, t in reqs])
    assert got.tobytes() == want.tobytes()


def test_joint_planes_match_forward_kinematics():
    E = np.random.default_rng(4).uniform(-120, 120, (500, 24, 3))
    E[:, 0] = 0.0
    want = skeleton.forward_kinematics(skeleton.local_rotations(E))
    got = skeleton.joint_planes(skeleton.rotation_planes(euler_xyz_quat(np.radians(E))))
    np.testing.assert_allclose(np.moveaxis(got, 0, -1), want, rtol=0, atol=1e-12)


def _at_threshold(E_hit, E_free):
    """Frames (n, 24, 3) on both sides of the collision boundary between two poses, as close to
    it as float64 allows: bisection on a * E_hit + (1 - a) * E_free with the exact check."""
    def hit(a):
        E = (a * E_hit + (1.0 - a) * E_free)[None]
        return skeleton.collisions(skeleton.forward_kinematics(skeleton.local_rotations(E)))[0]
    lo, hi = 0.0, 1.0  # free at lo, colliding at hi
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (lo, mid) if hit(mid) else (mid, hi)
    return np.array([a * E_hit + (1.0 - a) * E_free for a in (lo, hi, lo - 1e-13, hi + 1e-13, lo - 1e-10)])


def test_intersecting_decides_as_the_exact_check():
    """The planes path gives the answer of collisions(forward_kinematics(local_rotations(E))) for
    every frame: wild poses, strongly perturbed procedural motion, and frames at the boundary
    (where it must hand the frame to the exact path)."""
    rng = np.random.default_rng(8)
    wild = rng.uniform(-180, 180, (3000, 24, 3))
    wild[:, 0] = 0.0
    src = ProceduralSource(seed=2, num_sequences=40, perturbation_deg=30.0)
    E_src = src._euler_many([(k, np.arange(s.num_frames) / 10.0) for k, s in enumerate(src.sequences())])[0]
    legs = np.zeros((24, 3))
    legs[1, 2] = -45  # the left thigh across the right one
    arm = np.zeros((24, 3))
    arm[16, 2], arm[16, 1], arm[18, 1] = -60, -80, -150  # the forearm folded into the chest
    edges = np.concatenate([_at_threshold(legs, np.zeros((24, 3))), _at_threshold(arm, np.zeros((24, 3)))])
    E = np.concatenate([wild, E_src, edges])
    want = skeleton.collisions(skeleton.forward_kinematics(skeleton.local_rotations(E)))
    assert 0.05 < want.mean() < 0.95
    assert want[-10:].any() and not want[-10:].all()
    got = skeleton.intersecting(E, euler_xyz_quat(np.radians(E)))
    np.testing.assert_array_equal(got, want)


def test_source_output_equals_the_exact_check_flow(monkeypatch):
    """Against the source before the planes check: decisions by the exact check, quaternions of
    the final angles computed in one pass. The same bytes, fallback frames included."""
    src = ProceduralSource(seed=2, num_sequences=40, perturbation_deg=30.0)
    reqs = [(k, np.arange(s.num_frames) / 10.0) for k, s in enumerate(src.sequences())]
    E, root, _, q = src._euler_many(reqs)
    want_q = euler_xyz_quat(np.radians(E))
    assert q.tobytes() == want_q.tobytes()
    frames = [(k, np.arange(s.num_frames)) for k, s in enumerate(src.sequences())]
    got = src.load_many(frames)
    calls = []

    def exact(E, q):
        calls.append(skeleton.collisions(skeleton.forward_kinematics(skeleton.local_rotations(E))))
        return calls[-1]
    monkeypatch.setattr(skeleton, "intersecting", exact)
    want = src.load_many(frames)
    assert 0.01 < calls[0].mean() < 0.9  # frames fell back to the clean primitive pose
    assert b"".join(m.pose.tobytes() for m in got) == b"".join(m.pose.tobytes() for m in want)
