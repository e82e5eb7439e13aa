# @package _global_
# Smoke scale of the paper-table sweeps: the same sweeps as experiments/sweep/paper, on synthetic
# stand-in scenes, with a tiny network trained for a few steps on the CPU, so that all tables run
# end to end in minutes on 2 cores. The numbers are NOT a reproduction of the paper.
# Included by every experiments/sweep/smoke/<table>.yaml; see docs/tables.md.
defaults:
  - override /trainer: cpu
  - override /progress_bar: none
  - override /logger: csv

# The synthetic scenes of the tables, kept apart from the demo's data/ so image sizes never mix.
data_root: ${oc.env:SMOKE_DATA_ROOT,data/smoke}

# Every network's trunk (model=robustloc or a baseline); RobustLoc's own widths apart.
model:
  backbone: resnet18
  weights: none

robustloc_width:
  heads: 2
  vector_blocks: 1
  decoder_hidden: 32

data:
  # A third of the paper's 9 (robustloc.paper.tables.TABLE_FRAMES); the frames table sweeps 5..11.
  n_frames: 3
  # 48 px is the smallest shorter side whose stage-4 map is 2 x 2 (32 px gives 1 x 1, where the
  # grid and self-cross graphs of Table 5 would degenerate).
  image_size: 48
  batch_size: 2
  eval_batch_size: 16
  num_workers: 0
  persistent_workers: false

trainer:
  max_epochs: 1
  limit_train_batches: 5
  # Every validation and test window is scored (the smoke scenes are 160 frames a traversal).
  limit_val_batches: null
  limit_test_batches: null
  num_sanity_val_steps: 0
  log_every_n_steps: 4

callbacks:
  # Smoke runs are only read for their results.json: keep one weights-only checkpoint (51 MB,
  # not 2 x 154 MB with the optimiser state) for the test of the best model.
  model_checkpoint:
    save_weights_only: true
  last_checkpoint: null

hydra:
  sweep:
    # <SWEEPS_DIR>/<scale>/<sweep>/<overrides>: one deterministic folder per table cell.
    dir: ${oc.env:SWEEPS_DIR,sweeps}/${hydra.runtime.choices.sweep}
    subdir: ${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [sweep]
