"""Retrieval baselines: the pose of the nearest training frame (Sattler et al., CVPR 2019).

- ``retrieval``: each query frame takes the pose of the training frame whose global descriptor
  is nearest (largest cosine similarity). The descriptor is the global average of the stage-4
  map of a ResNet trunk: the ``backbone`` of the network saved in ``ckpt_path`` (rebuilt, with
  the image size it was trained at, from what the checkpoint records, command-line overrides on
  top as in ``robustloc-eval``; a training run folder stands for its best checkpoint), or,
  without ``ckpt_path``, a
  bare trunk with ``model.backbone`` and ``model.weights`` (``imagenet`` where the local
  torchvision cache has them; ``none`` gives random features).
- ``oracle_retrieval`` (``retrieval.oracle=true``): each query takes the training pose whose
  position is nearest to its true position. No retrieval with this database can place a query
  closer, so it bounds what retrieval can do with this training coverage.

The database is the training split as the networks see it (each training sequence without its
validation tail); the queries are every frame of the validation split and of the test
sequences, and those of ``extra_tests`` (as in the training app: the same database, the test
traversals perturbed). Errors use the metrics of test runs and ``<run_dir>/results.json`` has
the training app's format (``mode`` is ``retrieval`` or ``oracle_retrieval``)::

    robustloc-retrieval data=synth_loop [ckpt_path=<.ckpt>] [retrieval.oracle=true]
    python -m robustloc.training.retrieval ...       (the same)
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from robustloc.training.configs import CONFIG_DIR

__all__ = ["main"]


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="retrieval")
def main(cfg: DictConfig) -> float:
    """``robustloc-retrieval``: evaluate a retrieval baseline; returns the validation
    ``monitor`` metric."""
    # Imported here: --help and config errors answer without loading torch.
    from hydra.core.hydra_config import HydraConfig

    from robustloc.training.retrieval_baselines import run
    from robustloc.training.summary import format_run_summary

    results = run(cfg, overrides=list(HydraConfig.get().overrides.task))
    print("\n" + format_run_summary(results, results["mode"]), flush=True)
    if not cfg.get("monitor"):  # no validation split: nothing for a sweeper to compare
        return float("inf")
    return float(results["val"].get(cfg.monitor.split("/", 1)[-1], float("inf")))


if __name__ == "__main__":
    main()
