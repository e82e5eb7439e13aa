# @package _global_
# Smoke scale, paper Table 3 (tab:noisy robotcar), rows not in the paper: retrieval (the pose of the
# nearest training frame by the trunk descriptor of the RobustLoc run of the same cell) and oracle
# retrieval (retrieval.oracle=true). Run with the retrieval app once the perturbed sweep is done:
#   python -m robustloc.training.retrieval -m --config-dir experiments +sweep=smoke/retrieval
# (python -m robustloc.paper.reproduce runs every sweep, only the missing cells.)
defaults:
  - /scale: smoke

# The descriptor's network: the RobustLoc run of this cell (a run folder stands for its best
# checkpoint). Oracle retrieval reads no checkpoint.
ckpt_path: ${oc.env:SWEEPS_DIR,sweeps}/smoke/perturbed/data=${hydra:runtime.choices.data}

hydra:
  sweeper:
    params:
      data: synth_robotcar_medium,synth_robotcar_hard
      retrieval.oracle: false,true
