# @package _global_
# CPU scale, paper Table 3 (tab:noisy robotcar) and the networks of Table 1's Loop (cross-day):
# each network trained once on the clean synth_loop traversals, tested on the clean test
# traversals and on their Medium and Hard copies (robustloc-prepare perturb presets).
#   robustloc-train -m --config-dir experiments +sweep=cpu/perturbed                (RobustLoc)
#   robustloc-train -m --config-dir experiments +sweep=cpu/perturbed model=mapnet data.n_frames=3
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_loop

extra_tests:
  synth_loop_perturbed_medium:
    scene: synth_loop_perturbed_medium
  synth_loop_perturbed_hard:
    scene: synth_loop_perturbed_hard

hydra:
  sweeper:
    params:
      data: synth_loop
      seed: 0,1,2,3,4
