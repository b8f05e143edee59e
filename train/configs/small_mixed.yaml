# Ours-Small (MobileNetV3-Small, N_f=0 N_c=1 N_b=0 N_x=1): image shards (RGB crops with
# labels, e.g. `xformer generate --images rgb`, or converted real data) mixed with MoCap.
#   xformer train --config small_mixed --data images=data/images:0.5 mocap=data/mocap/train:0.5 \
#       --val images=data/images_val
# Initialise the keypoint side from a keypoint_mocap run with model.init_from=RUN/checkpoints/best.pt
model:
  name: small
  body_model: open
  keypoint_set: coco17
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
