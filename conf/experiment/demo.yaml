# @package _global_
# The demo (python -m robustloc.demo, make demo): a small RobustLoc trained for a few minutes on
# 2 CPU cores on the synthetic synth_loop scene. Smaller than the paper's model: ResNet18 from
# scratch, 64 px, 3 frames, 4 attention heads, one vector block.
defaults:
  - override /data: synth_loop
  - override /trainer: cpu
  - override /progress_bar: tqdm

# The demo renders synth_loop at its own image size, apart from full-size scenes in data/.
data_root: data/demo

model:
  backbone: resnet18
  weights: none
  heads: 4
  vector_blocks: 1
  decoder_hidden: 64

data:
  image_size: 64
  n_frames: 3
  batch_size: 16
  eval_batch_size: 32
  num_workers: 1

trainer:
  max_epochs: 10
  # A safety cap so the demo stays within minutes on a slow machine (DD:HH:MM:SS).
  max_time: "00:00:06:00"
  log_every_n_steps: 10
