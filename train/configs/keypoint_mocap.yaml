# The keypoint branch alone, trained on MoCap shards only (`xformer generate` output).
# The first thing to run:
#   xformer generate --out data/mocap/train ...      (and a held-out set for validation)
#   xformer train --config keypoint_mocap --data mocap=data/mocap/train --val mocap=data/mocap/val
# The keypoint-only model's weights initialise the full model later (model.init_from).
model:
  name: keypoint-only        # keypoint branch + modality switch, no backbone
  body_model: open           # must be the body model the shards were generated with
  keypoint_set: coco17
data:
  train:
    mocap: {path: data/mocap/train, kind: mocap, weight: 1.0}
  val:
    mocap: {path: data/mocap/val, kind: mocap, clean_input: true}   # held-out motions, clean 2D
  augment:                   # on top of the shards' own jitter (paper recipe); off by default
    flip_prob: 0.5
  batch_size: 64
  val_batch_size: 256
  num_workers: 0
optim:
  name: adam                 # the paper: Adam
  lr: 3.0e-4
  weight_decay: 0.0
  grad_clip: 1.0
schedule:
  name: cosine
  warmup_steps: 200
  min_lr_ratio: 0.05
train:
  max_steps: 20000
  seed: 0
  out_dir: runs/keypoint_mocap
  ckpt_every: 500
  val_every: 500
  log_every: 50
  val_max_samples: 2000
  best_metric: pa_mpjpe
