# @package _global_
# CPU scale, paper Table 5 (tab:graph), rotation representation on Business Campus: quaternion, Lie
# group, rotation matrix. 'log (quaternion)' (= the paper's model) is Table 2's run.
#   robustloc-train -m --config-dir experiments +sweep=cpu/rotation
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_loop_a

hydra:
  sweeper:
    params:
      rotation: quat,lie,matrix
      seed: 0,1,2,3,4
