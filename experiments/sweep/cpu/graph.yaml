# @package _global_
# CPU scale, paper Table 5 (tab:graph), graph design on Full: grid and self-cross graphs.
# 'complete graph' (= the paper's model) is Table 1's Full run.
#   robustloc-train -m --config-dir experiments +sweep=cpu/graph
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_robotcar

hydra:
  sweeper:
    params:
      graph: grid,self_cross
      seed: 0,1,2,3,4
