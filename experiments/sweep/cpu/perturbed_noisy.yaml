# @package _global_
# CPU scale, paper Table 3 (tab:noisy robotcar), column Hard (+ noisy training): trained with the
# noisy augmentation on the clean synth_loop traversals, tested on the Hard copies.
#   robustloc-train -m --config-dir experiments +sweep=cpu/perturbed_noisy
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_loop
  - override /augmentation: noisy

extra_tests:
  synth_loop_perturbed_hard:
    scene: synth_loop_perturbed_hard

hydra:
  sweeper:
    params:
      data: synth_loop
      seed: 0,1,2
