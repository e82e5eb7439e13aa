# Settings shared by the cpu / gpu / ddp trainers (lightning.pytorch.Trainer arguments).
_target_: lightning.pytorch.Trainer
default_root_dir: ${run_dir}
max_epochs: 300
max_steps: -1
max_time: null
limit_train_batches: null
limit_val_batches: null
limit_test_batches: null
limit_predict_batches: null
check_val_every_n_epoch: 1
val_check_interval: null
num_sanity_val_steps: 2
log_every_n_steps: 10
accumulate_grad_batches: 1
gradient_clip_val: null
precision: 32-true
# Deterministic algorithms (with `seed`): reproducible runs at some speed cost.
deterministic: false
benchmark: null
fast_dev_run: false
# Checkpoints written to a temporary file beside them, then renamed onto them; a failed write
# is one line naming the file.
plugins:
  - _target_: robustloc.training.checkpoint_io.AtomicCheckpointIO
