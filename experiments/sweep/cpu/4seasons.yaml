# @package _global_
# CPU scale, paper Table 2 (tab:4seasons): RobustLoc on Business Campus, Neighborhood, Old Town.
#   robustloc-train -m --config-dir experiments +sweep=cpu/4seasons
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu

hydra:
  sweeper:
    params:
      data: synth_loop_a,synth_loop_b,synth_loop_hard
      seed: 0,1,2,3,4
