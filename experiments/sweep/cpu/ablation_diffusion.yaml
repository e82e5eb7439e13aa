# @package _global_
# CPU scale, paper Table 4 (tab:ablation study), diffusion at stage 3 and 3,4 on Loop (cross-day).
# 'diffusion at stage 4' (= the full model) is the perturbed sweep's RobustLoc run.
#   robustloc-train -m --config-dir experiments +sweep=cpu/ablation_diffusion
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_loop

hydra:
  sweeper:
    params:
      diffusion_stage: stage3,stage34
      seed: 0,1,2,3,4
