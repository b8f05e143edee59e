"""Pose and shape of a body model from its joints and a few of its vertices (per-part rigid fits).

Given posed target joints (B, J, 3) and target positions of a fixed subset of the model's
vertices (B, n, 3) - e.g. the coarse mesh a network predicts - :func:`fit_body` returns axis-angle
pose (B, 3J) and betas (B, S) of the model whose joints and vertices come closest:

1. **Per-part rotations** (:func:`part_rotations`): the points rigid with joint j's transform
   (joint j, its children, and the subset vertices whose largest skinning weight is j's) are
   matched to the same points of the shaped rest body by a weighted Kabsch fit, joint by joint
   in tree order; the parent's global rotation is a weak prior, so a part with too few points
   (a hand on a 54-vertex mesh) takes its parent's rotation instead of a degenerate one; with
   ``FitConfig.twist_limits`` each local rotation's twist about its bone is clamped
   (:func:`clamp_twist`).
2. **Local rotations** (:func:`local_rotations`): ``R_local = R_parent^T R_global``.
3. **Betas** (:func:`solve_betas`): for fixed rotations the posed joints and the posed vertices
   (pose correctives held at the current pose) are affine in betas (:func:`posed_points_affine`),
   so betas and a translation follow from one ridge-regularised linear least squares.

Steps 1 and 3 alternate ``FitConfig.iterations`` times; between them the targets are corrected by
how far skinning moves each vertex from its part's rigid transform (:func:`blend_correction`), so
that on exact input the alternation converges to the skinned body.  Everything is batched numpy, float64;
:class:`FitPlan` holds what does not change per call (part point weights, rest arrays).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np

from .rotations import axis_angle_to_matrix, matrix_to_axis_angle, nearest_rotation

__all__ = ["FitConfig", "FitPlan", "fit_body", "kabsch", "part_covariances", "rotation_from_covariance",
           "part_rotations", "local_rotations", "global_rotations", "posed_points_affine", "solve_betas",
           "blend_correction", "bone_axes", "twist_angle", "twist_from_axis_angle", "clamp_twist"]


@dataclass(frozen=True)
class FitConfig:
    iterations: int = 2           # alternations of rotations and betas
    num_betas: int = 10           # betas solved for (at most the model's)
    beta_prior: float = 1e-2      # ridge on betas, in m^2 per unit beta^2 (summed over points)
    #: betas clipped to +- this (None: free): shapes beyond the training distribution's (the
    #: generator clips its sampled betas at 3) are a network's errors, not people
    beta_limit: Optional[float] = 3.0
    joint_weight: float = 30.0    # weight of a joint against a vertex in the fits
    parent_prior: float = 3e-3    # pull of a part's rotation towards its parent's, in m^2
    #: (J, 2) degrees or None: each joint's twist about its bone (local rotation) clamped to
    #: [low, high], e.g. the range of a motion set (train.predict.body_params): a part's few vertices
    #: determine its twist poorly (on a network's 54 coarse vertices the limits took the faces
    #: turned against the true surface from 3.4 % to 2.4 %, docs/performance.md)
    twist_limits: Optional[Tuple[Tuple[float, float], ...]] = None


class FitPlan:
    """The constants of fits against one body model and one vertex subset.

    ``vertex_ids`` (n,): which model vertices the target vertices are.  Points are ordered
    joints first, then the subset vertices: P = J + n.
    """

    def __init__(self, body, vertex_ids, config: FitConfig = FitConfig()):
        self.config = config
        vid = np.asarray(vertex_ids, np.int64)
        J = body.num_joints
        S = min(int(config.num_betas), body.num_betas)
        self.num_joints, self.num_betas, self.vertex_ids = J, S, vid
        self.parents = np.asarray(body.parents, np.int64)
        W = np.asarray(body.weights, np.float64)[vid]                      # (n, J)
        self.skin_weights = W
        jr = np.asarray(body.J_regressor, np.float64)
        self.joint_template = jr @ np.asarray(body.v_template, np.float64)  # (J, 3)
        sd = np.asarray(body.shapedirs, np.float64)[:, :, :S]
        self.joint_shapedirs = np.einsum("jv,vcs->jcs", jr, sd)             # (J, 3, S)
        self.vertex_template = np.asarray(body.v_template, np.float64)[vid]  # (n, 3)
        self.vertex_shapedirs = sd[vid]                                      # (n, 3, S)
        pd = body.posedirs
        self.posedirs = None if pd is None else np.asarray(pd, np.float64)[vid]  # (n, 3, 9(J-1))
        # part point weights (J, P): the joint itself and its children, and the vertices it dominates
        P = J + vid.size
        pw = np.zeros((J, P))
        pw[np.arange(J), np.arange(J)] = config.joint_weight
        for j in range(1, J):
            pw[self.parents[j], j] = config.joint_weight
        owner = W.argmax(1)
        pw[owner, J + np.arange(vid.size)] = W[np.arange(vid.size), owner]
        self.part_weights = pw
        self.point_weights = np.concatenate([np.full(J, config.joint_weight), np.ones(vid.size)])  # (P,)
        depth = np.zeros(J, np.int64)
        for j in range(1, J):
            depth[j] = depth[self.parents[j]] + 1
        self.depth_groups: List[np.ndarray] = [np.flatnonzero(depth == d) for d in range(depth.max() + 1)]
        self.twist_axes = bone_axes(self.joint_template, self.parents)
        # rest points as one product: (P, 3) + betas @ (S, 3P)
        self.rest_template = np.concatenate([self.joint_template, self.vertex_template], 0)
        self.rest_shapedirs = np.ascontiguousarray(
            np.concatenate([self.joint_shapedirs, self.vertex_shapedirs], 0).transpose(2, 0, 1).reshape(S, -1))
        self.owner = owner
        lim = config.twist_limits
        self.twist_limits = None if lim is None else np.radians(np.asarray(lim, np.float64).reshape(J, 2))

    def rest_points(self, betas: np.ndarray) -> np.ndarray:
        """betas (B, S) -> shaped rest joints and subset vertices (B, P, 3) float64 (no pose correctives)."""
        B = betas.shape[0]
        return self.rest_template + (betas @ self.rest_shapedirs).reshape(B, -1, 3)


def bone_axes(joints: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(J, 3) unit twist axis of each joint's local rotation at rest: towards its only child, for a
    leaf the direction of its own bone; zero for the root and joints with several children (no twist)."""
    J = len(parents)
    axes = np.zeros((J, 3))
    for j in range(1, J):
        children = np.flatnonzero(parents == j)
        if len(children) > 1:
            continue
        d = joints[children[0]] - joints[j] if len(children) else joints[j] - joints[parents[j]]
        n = np.linalg.norm(d)
        axes[j] = d / n if n > 0 else 0.0
    return axes


def twist_angle(local_rot: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """(B, m, 3, 3) local rotations, (m, 3) unit axes -> (B, m) twist angles (radians, (-pi, pi])
    of the swing-twist decomposition R = S T(axis, angle)."""
    return twist_from_axis_angle(matrix_to_axis_angle(local_rot), axes)


def twist_from_axis_angle(aa: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """(B, m, 3) axis-angle rotations, (m, 3) unit axes -> (B, m) twist angles (radians, (-pi, pi])."""
    th = np.linalg.norm(aa, axis=-1)
    w = np.cos(th / 2)
    vs = np.sinc(th / (2 * np.pi)) / 2 * np.einsum("bmc,mc->bm", aa, axes)  # sin(th/2) (axis . a)
    return 2 * np.arctan2(vs, w)


def clamp_twist(local_rot: np.ndarray, axes: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """(B, m, 3, 3) local rotations with their twist clamped to limits (m, 2) radians:
    R' = R T(axis, clamped - twist) (twists about one axis commute)."""
    tw = twist_angle(local_rot, axes)
    delta = np.clip(tw, limits[:, 0], limits[:, 1]) - tw
    return local_rot @ axis_angle_to_matrix(delta[..., None] * axes)


def part_covariances(target: np.ndarray, rest: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted cross-covariances H (B, m, 3, 3) = sum_p w_p (y_p - ȳ)(x_p - x̄)^T of every part.

    target, rest (B, P, 3); weights (m, P) >= 0 per part.
    """
    s = weights.sum(1)                                                   # (m,)
    yc = (weights @ target) / s[None, :, None]                           # (B, m, 3)
    xc = (weights @ rest) / s[None, :, None]
    B, P = target.shape[:2]
    outer = (target[:, :, :, None] * rest[:, :, None, :]).reshape(B, P, 9)
    H = np.matmul(weights, outer).reshape(B, -1, 3, 3)                 # sum w y x^T
    H -= s[None, :, None, None] * yc[..., :, None] * xc[..., None, :]
    return H


def kabsch(target: np.ndarray, rest: np.ndarray, weights: np.ndarray, prior: np.ndarray,
           prior_weight: float) -> np.ndarray:
    """Weighted rotations R (B, m, 3, 3) minimising sum_p w_p |R (x_p - x̄) - (y_p - ȳ)|^2
    + prior_weight |R - prior|^2 (proper rotations, det +1).

    target, rest (B, P, 3); weights (m, P) >= 0 per part; prior (B, m, 3, 3).
    """
    return rotation_from_covariance(part_covariances(target, rest, weights), prior, prior_weight)


def rotation_from_covariance(H: np.ndarray, prior: np.ndarray, prior_weight: float) -> np.ndarray:
    """(B, m, 3, 3) covariances, priors -> the proper rotations maximising tr(R^T (H + w prior))."""
    return nearest_rotation(H + prior_weight * prior)


def part_rotations(plan: FitPlan, target: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Global rotations (B, J, 3, 3) of every part, tree depth by depth (the parent's as prior).

    target (B, P, 3) posed points, rest (B, P, 3) the shaped rest points (``FitPlan.rest_points``).
    """
    B, J = target.shape[0], plan.num_joints
    G = np.empty((B, J, 3, 3))
    eye = np.broadcast_to(np.eye(3), (B, 1, 3, 3))
    w_scale = plan.config.parent_prior
    H = part_covariances(target, rest, plan.part_weights)  # every part at once; the priors go in per depth
    for group in plan.depth_groups:
        prior = eye if group[0] == 0 else G[:, plan.parents[group]]
        Rg = rotation_from_covariance(H[:, group], prior, w_scale)
        if plan.twist_limits is not None and group[0] != 0:
            loc = clamp_twist(np.swapaxes(prior, -1, -2) @ Rg, plan.twist_axes[group], plan.twist_limits[group])
            Rg = prior @ loc
        G[:, group] = Rg
    return G


def local_rotations(global_rot: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(B, J, 3, 3) global -> local rotations R_parent^T R_j (the root's stays global)."""
    loc = global_rot.copy()
    loc[:, 1:] = np.swapaxes(global_rot[:, parents[1:]], -1, -2) @ global_rot[:, 1:]
    return loc


def global_rotations(local_rot: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(B, J, 3, 3) local -> global rotations (parents precede children)."""
    G = local_rot.copy()
    for j in range(1, local_rot.shape[1]):
        G[:, j] = G[:, parents[j]] @ local_rot[:, j]
    return G


def posed_points_affine(plan: FitPlan, local_rot: np.ndarray,
                        global_rot: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Posed joints and subset vertices as c + L beta for fixed rotations, pelvis at the rest pelvis.

    local_rot (B, J, 3, 3) (and their global rotations, if known). Returns c (B, P, 3) and
    L (B, P, 3, S), float64. Linear blend skinning with the pose correctives (if the model has
    them) at this pose, which do not depend on betas.
    """
    par = plan.parents
    G = global_rotations(local_rot, par) if global_rot is None else global_rot
    B, J = G.shape[:2]
    S = plan.num_betas
    jt, jsd = plan.joint_template, plan.joint_shapedirs
    a = np.empty((B, J, 3))          # posed joints at betas 0
    D = np.empty((B, J, 3, S))
    a[:, 0], D[:, 0] = jt[0], jsd[0]
    for j in range(1, J):
        p = par[j]
        a[:, j] = a[:, p] + G[:, p] @ (jt[j] - jt[p])
        D[:, j] = D[:, p] + G[:, p] @ (jsd[j] - jsd[p])
    W = plan.skin_weights
    n = W.shape[0]
    vt = plan.vertex_template[None, :, :, None]
    if plan.posedirs is not None:
        feat = (local_rot[:, 1:] - np.eye(3)).reshape(B, -1)
        vt = vt + np.einsum("vcp,bp->bvc", plan.posedirs, feat)[..., None]
    # sum_j w_ij [G_j (x_i - J_j) + Jposed_j]; the blended rotation sum_j w_ij G_j acts on x_i
    Rb = (W @ G.reshape(B, J, 9)).reshape(B, n, 3, 3)
    cv = (Rb @ vt)[..., 0] + W @ (a - (G @ jt[:, :, None])[..., 0])
    Lv = Rb @ plan.vertex_shapedirs[None] + (W @ (D - G @ jsd[None]).reshape(B, J, 3 * S)).reshape(B, n, 3, S)
    return np.concatenate([a, cv], 1), np.concatenate([D, Lv], 1)


def solve_betas(plan: FitPlan, target: np.ndarray, c: np.ndarray, L: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Betas (B, S) and translation (B, 3) minimising sum_p w_p |c_p + L_p beta + t - y_p|^2 + prior |beta|^2.

    target (B, P, 3); c (B, P, 3), L (B, P, 3, S) from :func:`posed_points_affine`.
    """
    B, P, _, S = L.shape
    w = plan.point_weights
    # unknowns [beta (S), t (3)]: the translation's columns are the identity per point
    A = np.empty((B, P, 3, S + 3))
    A[..., :S] = L
    A[..., S:] = np.eye(3)
    A = A.reshape(B, 3 * P, S + 3)
    r = (target - c).reshape(B, 3 * P)
    w3 = np.repeat(w, 3)
    Aw = A * w3[None, :, None]
    N = np.swapaxes(Aw, 1, 2) @ A
    N[:, np.arange(S), np.arange(S)] += plan.config.beta_prior
    rhs = np.swapaxes(Aw, 1, 2) @ r[..., None]
    x = np.linalg.solve(N, rhs)[..., 0]
    betas, trans = x[:, :S], x[:, S:]
    lim = plan.config.beta_limit
    if lim is not None and np.any(np.abs(betas) > lim):
        # clipped betas: the translation that is best for them, the weighted mean residual
        betas = np.clip(betas, -lim, lim)
        res = target - c - np.einsum("bpcs,bs->bpc", L, betas)
        trans = np.einsum("p,bpc->bc", w, res) / w.sum()
    return betas, trans


def blend_correction(plan: FitPlan, global_rot: np.ndarray, betas: np.ndarray, c: np.ndarray,
                     L: np.ndarray) -> np.ndarray:
    """How far skinning moves each point from where its part's rigid transform alone puts it (B, P, 3).

    Subtracted from the targets before the next rigid fits, it makes them the points a rigid
    part would have produced, so the alternation converges to the skinned body's own pose.
    global_rot (B, J, 3, 3), betas (B, S); c, L of :func:`posed_points_affine` at that pose.
    """
    posed = c + (L @ betas[:, None, :, None])[..., 0]
    J = plan.num_joints
    rest = plan.rest_points(betas)
    owner = plan.owner
    rigid = posed[:, owner] + (global_rot[:, owner] @ (rest[:, J:] - rest[:, owner])[..., None])[..., 0]
    corr = np.zeros_like(posed)
    corr[:, J:] = posed[:, J:] - rigid
    return corr


def fit_body(plan: FitPlan, joints: np.ndarray, vertices: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose (B, 3J) axis-angle (local rotations, the root's in the targets' frame), betas (B, S)
    and the fitted body's pelvis (B, 3) in the targets' frame, float64.

    joints (B, J, 3) and vertices (B, n, 3) (the plan's vertex subset) in one frame, any translation.
    """
    target = np.concatenate([joints, vertices], 1).astype(np.float64)
    B = target.shape[0]
    betas = np.zeros((B, plan.num_betas))
    corr = 0.0
    for _ in range(max(1, plan.config.iterations)):
        G = part_rotations(plan, target - corr, plan.rest_points(betas))
        loc = local_rotations(G, plan.parents)
        c, L = posed_points_affine(plan, loc, G)
        betas, trans = solve_betas(plan, target, c, L)
        corr = blend_correction(plan, G, betas, c, L)
    pelvis = c[:, 0] + (L[:, 0] @ betas[..., None])[..., 0] + trans
    return matrix_to_axis_angle(loc).reshape(B, -1), betas, pelvis
