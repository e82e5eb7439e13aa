# @package _global_
# CPU scale, paper Table 1 (tab:robotcar): RobustLoc on Loop (within-day) and Full;
# Loop (cross-day) is the perturbed sweep's run (trained once, tested clean and perturbed).
#   robustloc-train -m --config-dir experiments +sweep=cpu/robotcar
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu

hydra:
  sweeper:
    params:
      data: synth_robotcar_within,synth_robotcar
      seed: 0,1,2,3,4
