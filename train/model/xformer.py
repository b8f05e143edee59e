"""The XFormer network (two branches, XFormer blocks, modality switch, fusion)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import torch
from torch import nn

from .assets import BodyAssets
from .backbones import build_backbone
from .config import XFormerConfig
from .heads import BranchHead, MeshUpsampler
from .heatmaps import decode_heatmaps
from .keypoint_decoder import KeypointDecoder
from .keypoint_norm import camera_from_normalized, normalize_keypoints
from .tokens import ImageTokenizer, KeypointTokenizer
from .xformer_block import ConsistencyPair, XFormerBlock

__all__ = ["XFormer", "XFormerOutput", "BranchOutput"]


@dataclass
class BranchOutput:
    joints: torch.Tensor                    # (B, J, 3)
    vertices: Tuple[Optional[torch.Tensor], ...]  # per mesh level, finest first: (B, V, 3), (B, V1, 3), (B, Vc, 3)
    camera: torch.Tensor                    # (B, 3) = (s > 0, tx, ty)

    @property
    def full_vertices(self) -> torch.Tensor:
        return self.vertices[0]


@dataclass
class XFormerOutput:
    joints: torch.Tensor                    # fused (B, J, 3)
    vertices: Optional[torch.Tensor]        # fused full mesh (B, V, 3); None when not asked for
    camera: torch.Tensor                    # fused (B, 3)
    kp: BranchOutput                        # keypoint branch
    img: Optional[BranchOutput]             # image branch; rows without an image are zero
    has_image: torch.Tensor                 # (B,) bool
    keypoints: torch.Tensor                 # (B, K, 2) 2D input of the keypoint branch
    keypoint_confidence: torch.Tensor       # (B, K)
    heatmaps: Optional[torch.Tensor] = None  # (B, K, H/4, W/4); zero rows without an image
    offsets: Optional[torch.Tensor] = None   # (B, K, 2, H/4, W/4)
    #: (F_kp^MHA, F_kp^MLP) per cross-modal layer, rows = samples with images
    consistency: List[ConsistencyPair] = field(default_factory=list)


def _scatter_rows(sub: torch.Tensor, index: torch.Tensor, batch: int) -> torch.Tensor:
    out = sub.new_zeros((batch,) + tuple(sub.shape[1:]))
    return out.index_copy(0, index, sub)


class XFormer(nn.Module):
    """XFormer (``cfg.use_image``) or its keypoint-only model (``not cfg.use_image``).

    Built from tensors only: ``assets`` (template mesh, regressors, skeleton) and
    the mesh hierarchy arrays (``up_index`` / ``up_weight`` / ``select_full``,
    e.g. from :func:`train.model.mesh_hierarchy.compute_mesh_hierarchy`).
    """

    def __init__(self, cfg: XFormerConfig, assets: BodyAssets, hierarchy):
        super().__init__()
        self.cfg = cfg
        self.num_joints = assets.num_joints
        self.num_keypoints = assets.num_keypoints
        coarse_idx = torch.as_tensor(hierarchy.select_full[-1], dtype=torch.long)
        self.num_coarse = int(coarse_idx.numel())
        self.num_vertices = assets.num_vertices
        self.mesh_sizes = tuple(int(s) for s in hierarchy.sizes)
        template = torch.cat([assets.template_joints, assets.template_vertices[coarse_idx]], dim=0)
        # joint tokens first, then coarse-vertex tokens
        self.register_buffer("template", template.float(), persistent=False)

        d = cfg.d_model
        self.keypoint_branch = KeypointTokenizer(
            assets.num_keypoints, assets.skeleton_edges, d, cfg.gcn_hidden, cfg.gcn_blocks,
            cfg.use_keypoint_confidence, cfg.template_octaves, cfg.global_pool, cfg.keypoint_tokens,
        )
        self.blocks = nn.ModuleList([XFormerBlock(cfg, with_image=cfg.use_image) for _ in range(cfg.n_blocks)])
        self.kp_head = BranchHead(d, self.num_joints, self.num_coarse, cfg.cam_scale_init, cfg.template_residual)
        self.upsampler = MeshUpsampler(
            [torch.as_tensor(i) for i in hierarchy.up_index],
            [torch.as_tensor(w) for w in hierarchy.up_weight],
            learnable=cfg.learn_upsampling,
        )
        if cfg.use_image:
            self.backbone = build_backbone(cfg.backbone)
            chans = tuple(self.backbone.out_channels)
            self.keypoint_decoder = KeypointDecoder(chans, assets.num_keypoints, cfg.decoder_channels)
            self.image_branch = ImageTokenizer(chans[-1], d, cfg.grid_tokens, cfg.template_octaves)
            self.img_head = BranchHead(d, self.num_joints, self.num_coarse, cfg.cam_scale_init,
                                       cfg.template_residual)
            if getattr(self.backbone, "channels_last", False):
                # the maps are channels-last, and so are the convolutions' weight gradients: weights in
                # the same layout keep them matching (DDP's gradient buckets follow the weights' strides)
                self.backbone.to(memory_format=torch.channels_last)
                self.keypoint_decoder.to(memory_format=torch.channels_last)
        else:
            self.backbone = self.keypoint_decoder = self.image_branch = self.img_head = None

    # ------------------------------------------------------------------------------
    def _branch(self, head: BranchHead, tokens: torch.Tensor, full_mesh: bool = True) -> BranchOutput:
        joints, coarse, cam = head(tokens, self.template)
        return BranchOutput(joints, self.upsampler(coarse, 0 if full_mesh else 1), cam)

    def forward(
        self,
        images: Optional[torch.Tensor] = None,
        keypoints: Optional[torch.Tensor] = None,
        keypoint_confidence: Optional[torch.Tensor] = None,
        has_image: Optional[torch.Tensor] = None,
        use_decoded_keypoints: Optional[torch.Tensor] = None,
        need_consistency: Optional[bool] = None,
        full_mesh: bool = True,
        branch_meshes: bool = True,
    ) -> XFormerOutput:
        """Run the network on a (possibly mixed) batch.

        images: (B, 3, H, W) or only the rows with images (n_img, 3, H, W); ImageNet-normalised.
        keypoints: (B, K, 2) normalised 2D keypoints for the keypoint branch; if
            None they are decoded from the heatmaps (every sample needs an image).
        keypoint_confidence: (B, K), default ones.
        has_image: (B,) bool; default: all True when ``images`` is given, else all False.
            The image side is computed only for rows with an image.
        use_decoded_keypoints: (B,) bool; rows (with an image) whose keypoint-branch
            input is replaced by the decoded keypoints.  Decoded keypoints are
            detached: the decoder learns from L_map only.
        need_consistency: return (F_kp^MHA, F_kp^MLP) pairs for L_cons; default: in training mode.
        full_mesh: False leaves the full mesh out (``vertices[0]`` and the fused vertices are None):
            training steps whose loss reads only the coarser levels skip its up-sampling.
        branch_meshes: False leaves each branch's full mesh out (``kp.vertices[0]`` and
            ``img.vertices[0]`` None) when both branches run: the fused mesh is then up-sampled once,
            from the fused coarse mesh, which is the same mesh (the up-sampling is linear).
        """
        if need_consistency is None:
            need_consistency = self.training
        if images is not None and not self.cfg.use_image:
            raise ValueError("the keypoint-only model takes no images")
        rows = self._image_rows(images, keypoints, has_image)
        feats, heat, off = self._image_side(images, rows)
        keypoints, keypoint_confidence = self._keypoint_input(
            keypoints, keypoint_confidence, use_decoded_keypoints, heat, off, rows)
        branch_full = full_mesh and (branch_meshes or not rows.any_img)
        kp_out, img_out, consistency = self._branches(keypoints, keypoint_confidence, feats, rows,
                                                      need_consistency, branch_full)
        if img_out is not None and not rows.all_img:
            heat, off = rows.scatter(heat), rows.scatter(off)
        joints, vertices, camera = self._fuse(kp_out, img_out, rows, full_mesh)
        return XFormerOutput(
            joints=joints, vertices=vertices, camera=camera, kp=kp_out, img=img_out,
            has_image=rows.has_image, keypoints=keypoints, keypoint_confidence=keypoint_confidence,
            heatmaps=heat, offsets=off, consistency=consistency,
        )

    # --- the steps of forward -------------------------------------------------------------
    @staticmethod
    def _image_rows(images, keypoints, has_image) -> "_ImageRows":
        """Which rows of the batch have an image."""
        if keypoints is not None:
            batch = keypoints.shape[0]
        elif images is not None:
            batch = images.shape[0] if has_image is None else has_image.shape[0]
        else:
            raise ValueError("give images and/or keypoints")
        device = (keypoints if keypoints is not None else images).device
        if has_image is None:  # static case (tracing / export): all rows or none
            all_img = images is not None
            n_img = batch if all_img else 0
            has_image = (torch.ones if all_img else torch.zeros)(batch, dtype=torch.bool, device=device)
        else:
            has_image = has_image.to(torch.bool)
            if images is None and bool(has_image.any()):
                raise ValueError("has_image marks rows with images but no images were given")
            n_img = int(has_image.sum()) if images is not None else 0
            all_img = n_img == batch
        index = None if all_img or n_img == 0 else torch.nonzero(has_image).flatten()
        return _ImageRows(batch, has_image, n_img, index, all_img)

    def _image_side(self, images, rows: "_ImageRows"):
        """Backbone features and the keypoint decoder's heatmaps / offsets of the image rows."""
        if not rows.any_img:
            return None, None, None
        if images.shape[0] == rows.batch and not rows.all_img:
            images = images.index_select(0, rows.index)
        elif images.shape[0] != rows.n_img:
            raise ValueError(f"images has {images.shape[0]} rows; expected {rows.batch} or {rows.n_img}")
        feats = self.backbone(images)
        heat, off = self.keypoint_decoder(feats)
        return feats, heat, off

    @staticmethod
    def _keypoint_input(keypoints, confidence, use_decoded, heat, off, rows: "_ImageRows"):
        """The keypoint branch's 2D input: the given keypoints, decoded ones where asked, or only decoded."""
        if keypoints is None:
            if not rows.all_img:
                raise ValueError("without keypoints every sample needs an image")
            return decode_heatmaps(heat.detach(), off.detach())
        if confidence is None:
            confidence = keypoints.new_ones(keypoints.shape[:2])
        if use_decoded is not None and rows.any_img:
            dec, dec_conf = decode_heatmaps(heat.detach(), off.detach())
            if not rows.all_img:
                dec, dec_conf = rows.scatter(dec), rows.scatter(dec_conf)
            sel = use_decoded.to(torch.bool) & rows.has_image
            keypoints = torch.where(sel[:, None, None], dec, keypoints)
            confidence = torch.where(sel[:, None], dec_conf, confidence)
        return keypoints, confidence

    def _branches(self, keypoints, confidence, feats, rows: "_ImageRows", need_consistency: bool,
                  full_mesh: bool):
        """Tokens of both branches through the XFormer blocks, then each branch's head and up-sampling."""
        cfg = self.cfg
        if cfg.normalize_input:
            kp_in, kp_centre, kp_scale = normalize_keypoints(keypoints, confidence)
        else:
            kp_in = keypoints
        f_kp = self.keypoint_branch(kp_in, confidence, self.template)
        kp_context = None
        if cfg.keypoint_tokens and cfg.keypoint_context != "tokens":
            n_out = self.num_joints + self.num_coarse
            f_kp, kp_context = f_kp[:, :n_out], f_kp[:, n_out:]
        f_img = self.image_branch(feats[-1], self.template) if rows.any_img else None
        consistency: List[ConsistencyPair] = []
        for block in self.blocks:
            f_kp, f_img, cons = block(f_kp, f_img, rows.index, need_consistency, kp_context,
                                      cfg.keypoint_context == "only")
            consistency.extend(cons)
        kp_out = self._branch(self.kp_head, f_kp, full_mesh)
        if cfg.normalize_input:
            kp_out.camera = camera_from_normalized(kp_out.camera, kp_centre, kp_scale)
        img_out = None
        if rows.any_img:
            img_out = self._branch(self.img_head, f_img, full_mesh)
            if not rows.all_img:
                img_out = BranchOutput(rows.scatter(img_out.joints),
                                       tuple(None if v is None else rows.scatter(v) for v in img_out.vertices),
                                       rows.scatter(img_out.camera))
        return kp_out, img_out, consistency

    def _fuse(self, kp_out: BranchOutput, img_out: Optional[BranchOutput], rows: "_ImageRows", full_mesh: bool):
        """J = lambda J_kp + (1 - lambda) J_img on rows with an image; the keypoint branch alone elsewhere."""
        if img_out is None:
            return kp_out.joints, kp_out.full_vertices, kp_out.camera
        lam = self.cfg.fusion_lambda
        if rows.all_img:
            w = w3 = lam
        else:
            w = torch.where(rows.has_image, lam, 1.0).to(kp_out.joints.dtype)[:, None]
            w3 = w[:, :, None]
        # lerp(img, kp, w) = w kp + (1 - w) img in one call per tensor (exactly kp where w = 1)
        joints = torch.lerp(img_out.joints, kp_out.joints, w3)
        vertices = None
        if full_mesh and kp_out.full_vertices is not None:
            vertices = torch.lerp(img_out.full_vertices, kp_out.full_vertices, w3)
        elif full_mesh:
            vertices = self.upsampler(torch.lerp(img_out.vertices[-1], kp_out.vertices[-1], w3))[0]
        camera = torch.lerp(img_out.camera, kp_out.camera, w)
        return joints, vertices, camera


@dataclass
class _ImageRows:
    """The rows of a batch that have an image: ``index`` of them (None when all or none do)."""

    batch: int
    has_image: torch.Tensor      # (B,) bool
    n_img: int
    index: Optional[torch.Tensor]  # None when every row or no row has an image
    all_img: bool

    @property
    def any_img(self) -> bool:
        return self.n_img > 0

    def scatter(self, sub: torch.Tensor) -> torch.Tensor:
        """Rows of the image samples -> the whole batch (zeros elsewhere)."""
        return _scatter_rows(sub, self.index, self.batch)


class XFormerInference(nn.Module):
    """Image -> (joints, vertices, camera, keypoints) tensors, for tracing / ONNX export."""

    def __init__(self, model: XFormer):
        super().__init__()
        self.model = model
        self.train(model.training)

    def forward(self, images: torch.Tensor):
        out = self.model(images, need_consistency=False, branch_meshes=False)
        return out.joints, out.vertices, out.camera, out.keypoints


class KeypointInference(nn.Module):
    """(keypoints, confidence) -> (joints, vertices, camera), for tracing / ONNX export."""

    def __init__(self, model: XFormer):
        super().__init__()
        self.model = model
        self.train(model.training)

    def forward(self, keypoints: torch.Tensor, confidence: torch.Tensor):
        out = self.model(keypoints=keypoints, keypoint_confidence=confidence, need_consistency=False)
        return out.joints, out.vertices, out.camera
