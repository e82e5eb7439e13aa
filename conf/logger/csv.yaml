# Metrics to <run_dir>/csv/metrics.csv (the default; the trajectory plot stays a file).
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${run_dir}
  name: csv
  version: ""
