# @package _global_
# Paper scale of the paper-table sweeps: the paper's training settings of conf/experiment/paper.yaml
# (RobustLoc, AAAI 2023, "Implementation": ResNet34 pre-trained on ImageNet, shorter side 128,
# batch 64, Adam lr 2e-4 / weight decay 5e-4, 300 epochs, 8 attention heads, t0=0, t1=1, t2=2,
# 9 frames, one GPU per job) on the prepared real data under DATA_ROOT (robustloc-prepare
# robotcar / 4seasons / perturb); the ImageNet weights must be in the local torchvision cache.
# Included by every experiments/sweep/paper/<table>.yaml; this file adds the sweep layout.
defaults:
  - override /experiment: paper

hydra:
  sweep:
    # <SWEEPS_DIR>/<scale>/<sweep>/<overrides>: one deterministic folder per table cell.
    dir: ${oc.env:SWEEPS_DIR,sweeps}/${hydra.runtime.choices.sweep}
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [sweep]
