# @package _global_
# CPU scale, paper Table 4 (tab:ablation study), module rows and multi-layer concatenation, on Loop
# (cross-day). The base model is the perturbed sweep's control run (ablation=base) and
# '+ multi-level decoding' (= the full model) its RobustLoc run: the same training, once.
#   robustloc-train -m --config-dir experiments +sweep=cpu/ablation
# (python -m robustloc.paper.reproduce --scale cpu runs every sweep, only the missing cells.)
defaults:
  - /scale: cpu
  - override /data: synth_loop

hydra:
  sweeper:
    params:
      ablation: plus_feature_graph,plus_vector_graph,plus_diffusion,plus_branched_decoder,multi_layer_concat
      seed: 0,1,2,3,4
