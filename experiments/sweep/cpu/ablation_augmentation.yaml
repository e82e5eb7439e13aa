# @package _global_
# CPU scale, paper Table 4 (tab:ablation study), more augmentation on Loop (cross-day): at this
# scale the full model trains with less augmentation (experiments/scale/cpu.yaml), so 'less
# augmentation' is the perturbed sweep's RobustLoc run and this sweep trains the paper's 'more'.
#   robustloc-train -m --config-dir experiments +sweep=cpu/ablation_augmentation
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_loop

hydra:
  sweeper:
    params:
      augmentation: more
      seed: 0,1,2,3,4
