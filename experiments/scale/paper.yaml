# @package _global_
# Paper scale of the paper-table sweeps (RobustLoc, AAAI 2023, "Implementation"): ResNet34
# pre-trained on ImageNet, shorter side 128, batch 64, Adam lr 2e-4 / weight decay 5e-4, 300 epochs,
# 8 attention heads, integration times t0=0, t1=1, t2=2, on one GPU per job. DATA_ROOT points at
# the prepared real data (robustloc-prepare robotcar / 4seasons / perturb); the ImageNet weights
# must be in the local torchvision cache. Included by every experiments/sweep/paper/<table>.yaml.
defaults:
  - override /trainer: gpu
  - override /optimizer: adam
  - override /progress_bar: tqdm

model:
  backbone: resnet34
  weights: imagenet
  heads: 8
  t0: 0.0
  t1: 1.0
  t2: 2.0

data:
  # The paper's Loop (cross-day) result (4.68 m) is the 9-frame column of its frames table
  # (robustloc.tables.TABLE_FRAMES); the frames table sweeps 3..11 (the paper's maximum).
  n_frames: 9
  image_size: 128
  batch_size: 64
  num_workers: 8

optimizer:
  lr: 2.0e-4
  weight_decay: 5.0e-4

trainer:
  max_epochs: 300

hydra:
  sweep:
    dir: ${oc.env:SWEEPS_DIR,sweeps}/${hydra.runtime.choices.sweep}
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [sweep]
