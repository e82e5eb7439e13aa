# @package _global_
# CPU scale, paper Table 3 (tab:noisy robotcar), rows not in the paper: retrieval (the pose of the
# nearest training frame by the trunk descriptor of the RobustLoc run of the same cell) and oracle
# retrieval (retrieval.oracle=true). Run with the retrieval app once the perturbed sweep is done:
#   python -m robustloc.training.retrieval -m --config-dir experiments +sweep=cpu/retrieval
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_loop

extra_tests:
  synth_loop_perturbed_medium:
    scene: synth_loop_perturbed_medium
  synth_loop_perturbed_hard:
    scene: synth_loop_perturbed_hard

# The descriptor's network: the RobustLoc run of this cell (a run folder stands for its best
# checkpoint). Oracle retrieval reads no checkpoint.
ckpt_path: ${oc.env:SWEEPS_DIR,sweeps}/cpu/perturbed/data=${hydra:runtime.choices.data},seed=${seed}

hydra:
  sweeper:
    params:
      data: synth_loop
      retrieval.oracle: false,true
      seed: 0,1,2,3,4
