# Root config of robustloc-train / robustloc-eval (python -m robustloc.training.train | robustloc.training.evaluate).
# Every instantiated node is the `_target_` of a typed constructor; the selector groups graph,
# rotation, diffusion_stage, ablation, augmentation and thresholds only carry values that the
# model, data and module nodes read by interpolation, so that e.g.
# `-m graph=complete,grid,self_cross` is a plain sweep. The rotation is the model's alone: the
# module encodes the targets from the poses with it.
defaults:
  - _self_
  # Recall thresholds: outdoor by default; listed before data so that a data config can select
  # its family's (the 7-Scenes configs override it with indoor).
  - thresholds: outdoor
  - data: synth_loop
  - model: robustloc
  # The trunk's initial weights and how much of it fine-tunes (scratch, synthetic, imagenet).
  - trunk: scratch
  # Each network's own loss (conf/loss/<model>.yaml); loss=... picks another.
  - loss: ${model}
  - graph: complete
  - rotation: logq
  - diffusion_stage: stage4
  - ablation: full
  - augmentation: more
  - optimizer: adam
  - scheduler: null
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - progress_bar: rich
  - experiment: null
  # debug=test: the test suite's tiny network and data (conf/debug/test.yaml).
  - debug: null

# Prepared datasets live under $DATA_ROOT (default ./data, where the synthetic scenes go).
data_root: ${oc.env:DATA_ROOT,data}
# Where this run writes checkpoints, logs, trajectories and results.json.
run_dir: ${hydra:runtime.output_dir}
seed: 0
# Metric that selects the best checkpoint (and that the app returns to sweepers); lower is better.
monitor: val/t_median
# train: resume from this checkpoint (same step and epoch). eval: the checkpoint to test.
ckpt_path: null
# train: test the best checkpoint after fitting.
test: true
# train and eval: also test on these sets, name -> data keys to replace (the same test
# traversals perturbed: {hard: {scene: robotcar_loop_hard}}); results.json's extra_tests.
extra_tests: null
# train and eval: beside the test's TUM trajectories and results.json, draw the trajectory plot,
# the cumulative error curves and the run's report page (false: the numbers only, e.g. for large
# sweeps; robustloc-report draws the page later, without the plot and the curves).
figures: true
# train and eval: also write the test trajectories, frames and per-frame errors as a rerun
# recording to this .rrd file (rerun=out.rrd; needs pip install 'robustloc[viz]').
rerun: null

# Initial log-weights (translation, rotation, relative translation, relative rotation) of the
# learned pose-loss weighting that conf/loss/*.yaml share: MapNet's and the authors' 0 / -3.
pose_loss_init: [0.0, -3.0, 0.0, -3.0]

# RobustLoc's widths (conf/model/robustloc.yaml reads them), kept outside the model node so that
# a scale preset can shrink RobustLoc and leave the baselines' nodes alone.
robustloc_width:
  heads: 8
  vector_blocks: 3
  decoder_hidden: 128

# The datamodule's constructor arguments beyond a data config's scene and split, at their
# defaults, so that e.g. `data.n_frames=3` overrides them (tests check they match the signature).
data:
  val_fraction: 0.1
  # Validation: blocks interleaved with the training frames (each one window span away from
  # them), or the last frames of each training sequence (tail). See docs/data.md.
  val_split: interleaved
  val_block: 50
  n_frames: 5
  skip: 10
  random_skip: false
  image_size: 128
  crop_size: null
  augmentation: ${augmentation.name}
  batch_size: 16
  eval_batch_size: null
  num_workers: 2
  pin_memory: false
  persistent_workers: true
  noise_std: 0.18
  predict_sequences: null
  stats_file: null
  frame_store: true
  augment_on: loader
  # Fewer training windows than this stop training with the numbers (null: one batch, batch_size).
  min_train_windows: null
  seed: ${seed}

module:
  _target_: robustloc.training.module.RobustLocModule
  scheduler_interval: epoch
  monitor: ${monitor}
  trajectory_dir: ${run_dir}/trajectories
  figures: ${figures}
  thresholds: ${thresholds.pairs}
  # Fine-tuning a pretrained trunk: freeze stages 0..k of it (0 = the stem; -1 = none) and/or
  # every BatchNorm's running statistics (the trunk group sets both).
  frozen_stages: ${trunk.frozen_stages}
  frozen_batchnorm: ${trunk.frozen_batchnorm}
  channels_last: false

hydra:
  callbacks:
    # A multirun ends with one table of its jobs' test errors (robustloc.training.summary).
    sweep_summary:
      _target_: robustloc.training.summary.SweepSummary
