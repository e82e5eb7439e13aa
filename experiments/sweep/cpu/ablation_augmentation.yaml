# @package _global_
# CPU scale, paper Table 4 (tab:ablation study), less augmentation on Loop (cross-day).
# 'more augmentation' (= the full model) is the perturbed sweep's RobustLoc run.
#   robustloc-train -m --config-dir experiments +sweep=cpu/ablation_augmentation
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_robotcar

hydra:
  sweeper:
    params:
      augmentation: less
      seed: 0,1
