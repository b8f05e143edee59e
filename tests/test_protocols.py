"""The field's protocols: joint subsets, pelvis alignment, Procrustes, PCK / AUC, P2 cameras, PVE,
checked against hand-computed values, an oracle that predicts the ground truth, and the CLI."""
import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from real_data_helpers import SMPL24, SPIN24, TINY_NET, posed_persons, tiny_body_file, write_spin_npz
from synth_helpers import cli, scratch, tmp_path  # noqa: F401 (own temp folders: concurrent sessions)
from train_stubs import OracleNet, model_spec_for

from train.data.spin_npz import SpinNpzSource, parse_imgname
from train.evaluation.protocol_eval import ProtocolError, ProtocolOptions, evaluate_protocol
from train.evaluation.protocols import (
    aggregate,
    auc_counts,
    frontal_rows,
    h36m_regressor_rows,
    pck_counts,
    protocol_metrics,
    vertex_errors,
)
from train.tasks.task import Task

torch.set_num_threads(1)
H36M_NAMES = ["pelvis", "R_hip", "R_knee", "R_ankle", "L_hip", "L_knee", "L_ankle", "spine", "thorax", "neck",
              "head", "L_shoulder", "L_elbow", "L_wrist", "R_shoulder", "R_elbow", "R_wrist"]
CAMS = ["54138969", "55011271", "58860488", "60457274"]


# --- the math --------------------------------------------------------------------------------------
def test_numpy_protocol_metrics_equal_the_torch_metrics():
    """protocols (numpy, the field's files) and metrics / evaluate (torch, the trainer's batches) agree."""
    from train.evaluation.evaluate import batch_metrics
    from train.evaluation.metrics import mpjpe, pa_mpjpe, pve

    rng = np.random.default_rng(7)
    n, j, v = 6, 14, 40
    gt, gv = rng.normal(0, 0.3, (n, j, 3)), rng.normal(0, 0.3, (n, v, 3))
    pred, pv = gt + rng.normal(0, 0.05, gt.shape), gv + rng.normal(0, 0.05, gv.shape)
    mask = rng.random((n, j)) > 0.2
    mask[:, 0] = True  # the root is labelled
    ours = protocol_metrics(pred, gt, mask, pred[:, 0], gt[:, 0])
    t = torch.from_numpy
    m = t(mask)
    np.testing.assert_allclose(ours["mpjpe"], mpjpe(t(pred), t(gt), root=0, mask=m, reduction="none").numpy(),
                               rtol=1e-12)
    np.testing.assert_allclose(ours["pa_mpjpe"], pa_mpjpe(t(pred), t(gt), mask=m, reduction="none").numpy(),
                               rtol=1e-9)
    np.testing.assert_allclose(vertex_errors(pv, gv, pred[:, 0], gt[:, 0]),
                               pve(t(pv), t(gv), t(pred[:, 0]), t(gt[:, 0]), reduction="none").numpy(), rtol=1e-12)
    # the evaluator's per-batch form (float32, unlabelled joints as NaN rows)
    batch = {"joints_3d": t(np.where(mask[..., None], gt, np.nan)), "has_3d": torch.ones(n),
             "vertices": t(gv), "has_vertices": torch.ones(n)}
    theirs = batch_metrics({"joints": t(pred), "vertices": t(pv)}, batch, root=0)
    for key, want in (("mpjpe", ours["mpjpe"]), ("pa_mpjpe", ours["pa_mpjpe"]),
                      ("pve", vertex_errors(pv, gv, pred[:, 0], gt[:, 0]))):
        np.testing.assert_allclose(theirs[key].double().numpy(), want, rtol=1e-4, atol=1e-3)


def test_pelvis_alignment_procrustes_and_a_moved_joint():
    rng = np.random.default_rng(0)
    gt = rng.normal(0, 0.3, (3, 14, 3))
    root = gt[:, 2:4].mean(1)
    mask = np.ones((3, 14), bool)
    shifted = gt + [0.5, -0.2, 3.0]                      # a translation: nothing after pelvis alignment
    v = protocol_metrics(shifted, gt, mask, root + [0.5, -0.2, 3.0], root)
    np.testing.assert_allclose(v["mpjpe"], 0, atol=1e-9)
    np.testing.assert_allclose(v["pa_mpjpe"], 0, atol=1e-6)
    c, s = np.cos(0.7), np.sin(0.7)
    rot = 1.3 * gt @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T  # rotation + scale: PA removes it
    assert protocol_metrics(rot, gt, mask, root, root)["pa_mpjpe"].max() < 1e-6
    moved = gt.copy()
    moved[:, 0, 0] += 0.030                                # one ankle 30 mm off
    np.testing.assert_allclose(protocol_metrics(moved, gt, mask, root, root)["mpjpe"], 30 / 14)
    mask[:, 0] = False                                     # ... unlabelled: left out
    np.testing.assert_allclose(protocol_metrics(moved, gt, mask, root, root)["mpjpe"], 0, atol=1e-9)


def test_pck_and_auc_thresholds():
    err = np.array([[0.0, 100.0, 150.0, 150.5, 72.0]])
    mask = np.ones((1, 5), bool)
    ok, n = pck_counts(err, mask)
    assert ok[0] == 4 and n[0] == 5                        # <= 150 mm counts
    # AUC over 0, 5, ..., 150: an error e is within (31 - ceil(e / 5)) thresholds
    within = [31, 11, 1, 0, 16]
    a, _ = auc_counts(err, mask)
    assert a[0] == pytest.approx(sum(within) / 31)
    mask[0, 1] = False
    ok, n = pck_counts(err, mask)
    assert ok[0] == 3 and n[0] == 4
    per = {"mpjpe": np.array([10.0, np.nan, 30.0]), "pck": np.array([3.0, 0, 1]), "joints": np.array([4.0, 0, 4]),
           "auc": np.array([2.0, 0, 1]), "pa_pck": np.array([4.0, 0, 4]), "pa_auc": np.array([4.0, 0, 4])}
    agg = aggregate(per)
    assert agg["mpjpe"] == 20 and agg["count"] == 2 and agg["pck"] == 50 and agg["auc"] == 37.5


def test_frontal_camera_and_imgnames():
    names = [f"S9_Directions_1.{c}_000001.jpg" for c in CAMS] + ["S11_Walking 1.60457274_000100.jpg"]
    info = [parse_imgname(n) for n in names]
    assert [i.group for i in info] == ["Directions"] * 4 + ["Walking"] and info[0].sequence == "S9_Directions_1"
    assert frontal_rows([i.camera for i in info]).tolist() == [False, False, False, True, True]
    assert frontal_rows(["54138969"] * 3).all()            # one camera: P2 = P1
    assert parse_imgname("imageFiles/downtown_walking_00/image_00001.jpg").group == "downtown_walking_00"
    assert parse_imgname("mpi_inf_3dhp_test_set/TS3/imageSequence/img_000001.jpg").sequence == "TS3"


def _h36m_regressor(template, swap_legs):
    """(17, V) rows of nearest vertices to H36M-like joint positions (left at +x), legs swapped or not."""
    pos = {"pelvis": (0, 0, 0), "R_hip": (-0.1, -0.05, 0), "R_knee": (-0.1, -0.5, 0), "R_ankle": (-0.1, -0.9, 0),
           "L_hip": (0.1, -0.05, 0), "L_knee": (0.1, -0.5, 0), "L_ankle": (0.1, -0.9, 0), "spine": (0, 0.2, 0),
           "thorax": (0, 0.45, 0), "neck": (0, 0.55, 0), "head": (0, 0.7, 0), "L_shoulder": (0.2, 0.45, 0),
           "L_elbow": (0.45, 0.45, 0), "L_wrist": (0.7, 0.45, 0), "R_shoulder": (-0.2, 0.45, 0),
           "R_elbow": (-0.45, 0.45, 0), "R_wrist": (-0.7, 0.45, 0)}
    order = list(H36M_NAMES)
    if swap_legs:
        order[1:7] = order[4:7] + order[1:4]
    reg = np.zeros((17, len(template)))
    for r, n in enumerate(order):
        reg[r, np.argsort(np.linalg.norm(template - pos[n], axis=1))[:3]] = 1 / 3
    return reg, order


@pytest.mark.parametrize("swap", [False, True])
def test_h36m_regressor_sides_from_geometry(swap):
    g = np.stack(np.meshgrid(np.linspace(-0.8, 0.8, 17), np.linspace(-1, 0.8, 19), [0.0]), -1).reshape(-1, 3)
    reg, order = _h36m_regressor(g, swap)
    lsp, j17, note = h36m_regressor_rows(reg, g)
    want = ["R_ankle", "R_knee", "R_hip", "L_hip", "L_knee", "L_ankle", "R_wrist", "R_elbow", "R_shoulder",
            "L_shoulder", "L_elbow", "L_wrist", "thorax", "head"]
    assert [order[r] for r in lsp] == want and [order[r] for r in j17[14:]] == ["pelvis", "spine", "neck"]
    assert ("swapped" in note) == swap


# --- the runner, with an oracle network ------------------------------------------------------------
class OracleTask(Task):
    """Returns, for a row's input keypoints, given joints (SMPL-24 names) and vertices."""

    def __init__(self, inputs, joints, vertices, template):
        self.model = OracleNet(torch.as_tensor(inputs), torch.as_tensor(joints), torch.as_tensor(vertices))
        self.assets = SimpleNamespace(joint_names=SMPL24, num_vertices=vertices.shape[1],
                                      template_vertices=torch.as_tensor(template, dtype=torch.float32))
        self.root_index = 0

    def forward(self, model, batch):
        return model(batch["keypoints_2d"])

    def predictions(self, out):
        return {"kp": {"joints": out[0], "vertices": out[1]}}


def _h36m_file(tmp_path, persons, cams=CAMS):
    n = len(persons["image_id"])
    names = [f"images/S{9 + 2 * (k % 2)}_{['Directions', 'Eating'][k % 2]}_1.{cams[k % len(cams)]}_{k:06d}.jpg"
             for k in range(n)]
    f = write_spin_npz(tmp_path / "h36m.npz", persons, imgnames=names)
    d = dict(np.load(f))
    d["S"][:, 13] = d["S"][:, 18] + [0, -0.1, 0, 0]  # a labelled LSP head top, 10 cm above the H36M head:
    np.savez(f, **d)                                  # the evaluation must take 18, not 13
    return f


def _oracle(src, persons, joint_offset=None):
    inputs = src.keypoint_input(np.arange(len(src)))
    s = src.arrays.S
    joints = np.zeros((len(src), 24, 3))
    for j, n in enumerate(SMPL24):  # the ground truth's own joints under the SMPL names
        if n in SPIN24:
            joints[:, j] = s[:, SPIN24.index(n), :3]
    if joint_offset is not None:
        joints += joint_offset
    return OracleTask(inputs, joints, np.zeros((len(src), 5, 3)), np.zeros((5, 3)))


def test_oracle_scores_zero_and_p2_keeps_the_frontal_camera(tmp_path, scratch):  # noqa: F811
    body = tiny_body_file(scratch / "body.npz")
    p = posed_persons(body, 8, seed=2)
    src = SpinNpzSource(_h36m_file(tmp_path, p))
    r = evaluate_protocol(_oracle(src, p), src, ProtocolOptions("h36m-p1"))
    m = r["metrics"]
    assert m["count"] == 8 and m["mpjpe"] < 1e-9 and m["pa_mpjpe"] < 1e-6
    assert r["group_by"] == "action" and set(r["groups"]) == {"Directions", "Eating"}
    assert any("stand in" in n for n in r["notes"])
    r2 = evaluate_protocol(_oracle(src, p), src, ProtocolOptions("h36m-p2"))
    assert r2["metrics"]["count"] == 2  # rows 3 and 7 are camera 60457274
    r3 = evaluate_protocol(_oracle(src, p), src, ProtocolOptions("3dhp"))
    assert r3["metrics"]["pck"] == 100 and r3["metrics"]["auc"] == 100 and r3["joints"] == 14
    # the right ankle 52 mm off on every sample: MPJPE 52 / 14, PCK still 100, AUC loses 11 of 31 thresholds
    off = np.zeros((24, 3))
    off[SMPL24.index("R_ankle"), 1] = 0.052
    r4 = evaluate_protocol(_oracle(src, p, off), src, ProtocolOptions("3dhp"))
    assert r4["metrics"]["mpjpe"] == pytest.approx(52 / 14) and r4["metrics"]["pck"] == 100
    assert r4["metrics"]["auc"] == pytest.approx(100 * (14 * 31 - 11) / (14 * 31))
    with pytest.raises(ProtocolError, match="no rows left"):
        evaluate_protocol(_oracle(src, p), src, ProtocolOptions("h36m-p2", frontal_camera="12345678"))


def test_3dpw_ground_truth_from_smpl_and_pve(tmp_path, scratch):  # noqa: F811
    """No S: the ground truth is the (gendered) SMPL mesh through the regressor; PVE on the same mesh."""
    from smpl_layer import BodyModel

    body_path = tiny_body_file(scratch / "body.npz")
    body = BodyModel.load(body_path)
    n = 4
    rng = np.random.default_rng(3)
    pose = rng.normal(0, 0.2, (n, 72))
    shape = rng.normal(0, 1, (n, 10))
    p = posed_persons(body_path, n, seed=3)
    names = [f"imageFiles/{['courtyard_a_00', 'office_b_01'][k % 2]}/image_{k:05d}.jpg" for k in range(n)]
    f = write_spin_npz(tmp_path / "3dpw.npz", p, with_s=False, imgnames=names, pose=pose, shape=shape,
                       gender=np.array(["m", "f", "f", "m"]))
    src = SpinNpzSource(f)
    verts = body(pose.astype(np.float32), shape.astype(np.float32)).vertices.astype(np.float64)
    reg, _ = _h36m_regressor(body.v_template, swap_legs=True)
    moved = verts.copy()
    free = np.nonzero(reg[0] == 0)[0][:30]            # vertices the pelvis row does not use
    moved[:, free, 0] += 0.010
    task = OracleTask(src.keypoint_input(np.arange(n)), np.zeros((n, 24, 3)), moved, body.v_template)
    opts = ProtocolOptions("3dpw", j_regressor=reg, smpl=lambda g: body)
    r = evaluate_protocol(task, src, opts)
    want_pve = 10.0 * len(free) / body.num_vertices
    assert r["metrics"]["pve"] == pytest.approx(want_pve, rel=1e-4)
    assert r["group_by"] == "sequence" and set(r["groups"]) == {"courtyard_a_00", "office_b_01"}
    task0 = OracleTask(src.keypoint_input(np.arange(n)), np.zeros((n, 24, 3)), verts, body.v_template)
    r0 = evaluate_protocol(task0, src, opts)["metrics"]
    assert r0["mpjpe"] < 1e-4 and r0["pve"] < 1e-4
    with pytest.raises(ProtocolError, match="--smpl-model"):
        evaluate_protocol(task0, src, ProtocolOptions("3dpw"))


# --- the command line ---------------------------------------------------------------------------------
def test_eval_cli_tables_and_json(tmp_path, scratch):  # noqa: F811
    from train.engine.checkpoint import save_checkpoint
    from train.tasks.spec import build_task

    body = tiny_body_file(scratch / "body.npz")
    spec = model_spec_for({"name": "keypoint-only", "body_model": body, "xformer": TINY_NET})
    ck = save_checkpoint(tmp_path / "ck.pt", {"model": build_task(spec).model.state_dict(), "model_spec": spec,
                                              "step": 7})
    f = _h36m_file(tmp_path, posed_persons(body, 8, seed=4))
    out = tmp_path / "res.json"
    r = cli("eval", ck, f"h36m={f}", "--protocol", "h36m-p2", "--json", out)
    assert r.returncode == 0, r.stderr
    assert "h36m (h36m-p2)" in r.stdout and "  Eating" in r.stdout and "stand in" in r.stdout
    res = json.loads(out.read_text())["results"][0]
    assert res["metrics"]["count"] == 2 and res["protocol"] == "h36m-p2" and res["joints"] == 14
    assert set(res["groups"]) == {"Eating"} and res["metrics"]["mpjpe"] > 0  # camera 60457274: rows 3, 7
    bad = cli("eval", ck, f"h36m={f}", "--protocol", "3dpw", "--j-regressor", tmp_path / "none.npy")
    assert bad.returncode == 2 and "none.npy" in bad.stderr and "Traceback" not in bad.stderr


# --- the 17-joint files of MMPose's body3d datasets ------------------------------------------------------
@pytest.mark.parametrize("order", ["h36m17", "3dhp17"])
def test_17_joint_files_read_by_name_and_scored_like_the_24(tmp_path, scratch, order):  # noqa: F811
    """The same persons in SPIN's 24 and in a 17-joint order: the oracle on the SMPL-named joints scores 0
    on both (each joint in its slot), an ankle moved by 52 mm gives 52 / 14 on both."""
    from real_data_helpers import H36M17, MPI3DHP17, write_body3d_npz

    body = tiny_body_file(scratch / "body.npz")
    p = posed_persons(body, 6, seed=5)
    names = [f"images/S9_Walking_1.{CAMS[k % 4]}_{k:06d}.jpg" for k in range(6)]
    f17 = write_body3d_npz(tmp_path / f"{order}.npz", p, H36M17 if order == "h36m17" else MPI3DHP17, names)
    z = np.load(f17)
    assert z["part"].shape == (6, 17, 3) and z["S"].shape == (6, 17, 4)
    src = SpinNpzSource(f17)
    assert src.arrays.joint_order == order            # told apart by the geometry
    assert SpinNpzSource(f17, joint_order=order).arrays.joint_order == order
    inputs = src.keypoint_input(np.arange(6))
    assert inputs[..., 2].sum(1).tolist() == [12] * 6  # the 12 limb keypoints COCO-17 shares

    def oracle(offset=0.0):
        return OracleTask(inputs, p["joints"] + offset, np.zeros((6, 5, 3)), np.zeros((5, 3)))
    for protocol in ("h36m-p1", "3dhp"):
        r = evaluate_protocol(oracle(), src, ProtocolOptions(protocol))
        assert r["metrics"]["count"] == 6 and r["metrics"]["mpjpe"] < 1e-9 and r["joints"] == 14
        assert any("17-joint order: 14 of the 14" in n for n in r["notes"]), r["notes"]
    off = np.zeros((24, 3))
    off[SMPL24.index("L_ankle"), 0] = 0.052
    assert evaluate_protocol(oracle(off), src, ProtocolOptions("h36m-p1"))["metrics"]["mpjpe"] == pytest.approx(52 / 14)
    # with a Human3.6M regressor MPI-INF-3DHP's 17 are the 14 + pelvis, spine, jaw: a 3DHP file has no jaw
    if order == "3dhp17":
        from train.evaluation.protocol_eval import _joint_order_notes

        assert _joint_order_notes(src.arrays, True) == ["MPI-INF-3DHP's 17-joint order: 16 of the 17 evaluation "
                                                        "joints (no jaw)"]


def test_eval_cli_on_a_17_joint_file(tmp_path, scratch):  # noqa: F811
    from real_data_helpers import H36M17, write_body3d_npz

    from train.engine.checkpoint import save_checkpoint
    from train.tasks.spec import build_task

    body = tiny_body_file(scratch / "body.npz")
    spec = model_spec_for({"name": "keypoint-only", "body_model": body, "xformer": TINY_NET})
    ck = save_checkpoint(tmp_path / "ck.pt", {"model": build_task(spec).model.state_dict(), "model_spec": spec,
                                              "step": 7})
    f = write_body3d_npz(tmp_path / "h36m_test.npz", posed_persons(body, 4, seed=6), H36M17)
    r = cli("eval", ck, f"h36m={f}", "--protocol", "h36m-p1", "--json", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    assert "Human3.6M's 17-joint order: 14 of the 14" in r.stdout
    bad = cli("eval", ck, f"h36m={f}", "--protocol", "h36m-p1", "--joint-order", "spin24")
    assert bad.returncode == 2 and "holds 17 joints" in bad.stderr and "Traceback" not in bad.stderr
