# @package _global_
# Paper scale, paper Table 3 (tab:noisy robotcar), rows not in the paper: retrieval (the pose of the
# nearest training frame by the trunk descriptor of the RobustLoc run of the same cell) and oracle
# retrieval (retrieval.oracle=true). Run with the retrieval app once the perturbed sweep is done:
#   python -m robustloc.training.retrieval -m --config-dir experiments +sweep=paper/retrieval
# (python -m robustloc.paper.reproduce runs every sweep, only the missing cells.)
defaults:
  - /scale: paper

# The descriptor's network: the RobustLoc run of this cell (a run folder stands for its best
# checkpoint). Oracle retrieval reads no checkpoint.
ckpt_path: ${oc.env:SWEEPS_DIR,sweeps}/paper/perturbed/data=${hydra:runtime.choices.data}

hydra:
  sweeper:
    params:
      data: robotcar_perturbed_medium,robotcar_perturbed_hard
      retrieval.oracle: false,true
