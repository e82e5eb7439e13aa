"""Does the validation split rank checkpoints the way the test does?

For each ``data.val_split`` (``tail``: the last 10% of each training traversal; ``interleaved``:
blocks spread over it with half-span guards, docs/data.md), train the
demo's model (``experiment=demo``: synth_loop at 64 px, ResNet18 from scratch, fixed steps),
keep a checkpoint at every validation, test every checkpoint, and print the Spearman rank
correlation between the validation and the test median translation error over the checkpoints.

    python benchmarks/validation_selection.py --output /tmp/valsel          # 300 steps, 6 ckpts
    python benchmarks/validation_selection.py --steps 400 --every 50        # 8 checkpoints

Writes ``<output>/validation_selection.json``. Seeded: the figures do not depend on the load.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import pandas as pd
import torch
from hydra import compose, initialize_config_dir
from scipy.stats import spearmanr

from robustloc.atomic import atomic_write
from robustloc.data.synthetic import generate_scene
from robustloc.training.configs import CONFIG_DIR
from robustloc.training.run import build


def _one_split(split: str, args: argparse.Namespace) -> dict:
    run_dir = args.output / split
    overrides = ["experiment=demo", f"data.val_split={split}", f"trainer.max_steps={args.steps}",
                 f"trainer.val_check_interval={args.every}", "progress_bar=none",
                 "callbacks.model_checkpoint.save_top_k=-1",
                 "callbacks.model_checkpoint.filename='step{step:07d}'", f"run_dir={run_dir}"]
    if args.data_root:
        overrides.append(f"data_root={args.data_root}")
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    data = cfg.data
    for sequences, frames in ((data.train_sequences, cfg.demo.train_frames),
                              (data.test_sequences, cfg.demo.test_frames)):
        generate_scene(data.root, data.scene, image_size=data.image_size,
                       sequences=list(sequences), max_frames=frames, progress=False)
    built = build(cfg)
    built.trainer.fit(built.module, datamodule=built.datamodule)
    [csv] = run_dir.rglob("metrics.csv")
    logged = pd.read_csv(csv)
    val = logged.dropna(subset=["val/t_median"]).set_index("step")["val/t_median"]
    rows = []
    for ckpt in sorted((run_dir / "checkpoints").glob("step*.ckpt")):
        step = int(ckpt.stem.removeprefix("step"))
        tested = built.trainer.test(built.module, datamodule=built.datamodule,
                                    ckpt_path=str(ckpt), verbose=False)[0]
        # The validation logged at this checkpoint's step (Lightning may label it one before).
        rows.append({"step": step, "val_t_median": float(val[val.index <= step].iloc[-1]),
                     "test_t_median": float(tested["test/t_median"])})
        print(f"[{split}] step {step}: val {rows[-1]['val_t_median']:.2f} m, test "
              f"{rows[-1]['test_t_median']:.2f} m", flush=True)
    rho = spearmanr([r["val_t_median"] for r in rows], [r["test_t_median"] for r in rows])
    best_val = min(rows, key=lambda r: r["val_t_median"])
    best_test = min(rows, key=lambda r: r["test_t_median"])
    return {"checkpoints": rows, "spearman": float(rho.statistic),
            "selected_step": best_val["step"], "selected_test_t_median": best_val["test_t_median"],
            "best_test_step": best_test["step"], "best_test_t_median": best_test["test_t_median"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", type=Path, default=Path("outputs/validation_selection"))
    parser.add_argument("--data-root", default=None, help="default: the demo's data/demo")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--every", type=int, default=50, help="steps between validations")
    parser.add_argument("--splits", nargs="+", default=["tail", "interleaved"])
    args = parser.parse_args()
    torch.set_num_threads(max(1, (os.cpu_count() or 1) - 1))
    started = time.perf_counter()
    print(f"load average at start: {os.getloadavg()}", flush=True)
    out = {"command": "python benchmarks/validation_selection.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v is not None
        and k != "splits") + " --splits " + " ".join(args.splits), "splits": {}}
    for split in args.splits:
        out["splits"][split] = _one_split(split, args)
        atomic_write(args.output / "validation_selection.json", json.dumps(out, indent=2) + "\n")
    for split, r in out["splits"].items():
        print(f"{split:>12}: Spearman(val, test t_median) = {r['spearman']:.3f} over "
              f"{len(r['checkpoints'])} checkpoints; selects step {r['selected_step']} "
              f"(test {r['selected_test_t_median']:.2f} m; best test {r['best_test_t_median']:.2f} "
              f"m at step {r['best_test_step']})")
    print(f"load average at end: {os.getloadavg()}, {time.perf_counter() - started:.0f} s in all")


if __name__ == "__main__":
    main()
