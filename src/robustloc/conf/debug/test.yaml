# @package _global_
# The test suite's network and data (robustloc-train debug=test): a RobustLoc small enough for a
# CPU step in well under a second, on 32 px windows of 3 consecutive frames, loaded in-process.
# Each test adds the trainer limits it needs (trainer.max_steps=..., limit_*_batches=...).
# Not for numbers.
defaults:
  - override /progress_bar: none

# The numbers only: the tests of the plot, the curves and the report page set figures=true.
figures: false

model:
  backbone: resnet18

robustloc_width:
  heads: 2
  vector_blocks: 1
  decoder_hidden: 32

data:
  image_size: 32
  n_frames: 3
  skip: 1
  batch_size: 4
  eval_batch_size: 8
  num_workers: 0
  persistent_workers: false

trainer:
  log_every_n_steps: 1
