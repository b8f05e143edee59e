# Ours-Small (MobileNetV3-Small, N_f=0 N_c=1 N_b=0 N_x=1): image shards (RGB crops with
# labels, e.g. `xformer generate images=rgb`, or converted real data) mixed with MoCap.
#   xformer train --config small_mixed --data images=data/images:0.5 mocap=data/mocap/train:0.5 \
#       --val images=data/images_val
# Initialise the keypoint side from a keypoint_mocap run with model.init_from=RUN/checkpoints/best.pt
# Ours-Small as shipped: the keypoint branch of keypoint_mocap (the same model.xformer fields, so
# its checkpoint loads; measured in docs/results.md) plus the MobileNetV3-Small image branch on
# the same 24 joint + 54 coarse-vertex tokens. d_model, num_heads, mesh_sizes, n_back and
# keypoint_tokens shape the image side too (token width, cross-modal heads, its coarse tokens,
# its self-attention layers, what its cross-modal attention reads); the image branch's accuracy
# at these sizes is not measured (docs/model.md).
model:
  name: small
  body_model: open
  keypoint_set: coco17
  xformer:                   # keypoint_mocap's fields on top of the small preset
    mesh_sizes: [216, 54]
    normalize_input: true
    global_pool: concat
    keypoint_tokens: false
    gcn_hidden: 64
    gcn_blocks: 2
    d_model: 64
    num_heads: 4
    n_back: 0
data:
  train:
    images: {path: data/images, kind: images, weight: 0.5}
    mocap: {path: data/mocap/train, kind: mocap, weight: 0.5}
  val:
    images: {path: data/images_val, kind: images}
  augment:
    flip_prob: 0.5
  batch_size: 32
  val_batch_size: 64
  num_workers: 2
  image_size: 224
optim:
  name: adam
  lr: 1.0e-4                 # METRO / Graphormer practice
  weight_decay: 0.0
  grad_clip: 1.0
schedule:
  name: cosine
  warmup_steps: 500
train:
  max_steps: 100000
  out_dir: runs/small_mixed
  ckpt_every: 1000
  val_every: 2000
  log_every: 50
  val_max_samples: 2000
  best_metric: pa_mpjpe
