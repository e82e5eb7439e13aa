# @package _global_
# CPU scale, paper Table 6 (tab:additional insight): 5, 7, 9, 11 input frames on Loop (cross-day).
# 3 frames (every other table's setting at this scale) is the perturbed sweep's RobustLoc run; the
# speed row comes from benchmarks/bench_network.py (robustloc.paper.reproduce writes
# frames/benchmark.json).
#   robustloc-train -m --config-dir experiments +sweep=cpu/frames
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_loop

hydra:
  sweeper:
    params:
      data.n_frames: 5,7,9,11
      seed: 0,1,2
