"""``robustloc-robustness`` (``python -m robustloc.inference.robustness_cli``): pose errors of
trained checkpoints per corruption and severity, and their mean corruption error.

::

    robustloc-robustness --checkpoint runs/robustloc/checkpoints/last.ckpt \\
        --checkpoint runs/single/checkpoints/last.ckpt \\
        --reference runs/single/checkpoints/last.ckpt \\
        --corruptions default --severities 1 2 3 4 5 --out robustness/

Each network is rebuilt from its checkpoint alone (or ``--config``, as ``robustloc-stream``
does); the test sequences, window and image size are the checkpoint's unless ``--root``,
``--scene``, ``--sequences`` say otherwise. Written to ``--out``: ``<name>.json``
per model (errors per corruption x severity; with ``--reference`` also its corruption errors),
``robustness.md`` (the tables) and ``robustness_<metric>.png`` (the curves). See
``docs/robustness.md``.

Seeds: run the command once per seed (each seed's checkpoints, ``--name`` the same for a
network in every run, ``--reference`` that seed's reference network), then::

    robustloc-robustness --combine robustness/seed0 robustness/seed1 robustness/seed2 \\
        --out robustness/

writes ``robustness.md`` with each cell as mean ± std over the seeds and the mCE over seeds,
``seeds.json`` (the per-seed mCE) and the curves with a band from the lowest to the highest seed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from robustloc.atomic import atomic_write
from robustloc.options import ListAction, add_checkpoint_arguments, model_name, named_checkpoints

__all__ = ["main"]

MCE_METRICS = ("t_median", "r_median")
_UNITS = {"t": "m", "r": "deg"}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="robustloc-robustness",
        description="Pose errors per corruption and severity (ImageNet-C protocol) and the mean "
                    "corruption error against a reference model.")
    add_checkpoint_arguments(p, several=True, test_data=True, required=False)
    p.add_argument("--combine", nargs="+", metavar="DIR",
                   help="instead of evaluating: the output folders of earlier runs, one per "
                        "seed, to write side by side as mean ± std with bands over the seeds")
    p.add_argument("--reference", help="the reference model's checkpoint for mCE (evaluated too "
                                       "if it is not one of --checkpoint)")
    p.add_argument("--reference-config", help="a network config of the reference instead of "
                   "the one it records")
    p.add_argument("--corruptions", action=ListAction, default=["default"],
                   help="kinds, space- or comma-separated, 'default' (the twelve in bold in "
                        "docs/robustness.md), 'all', or 'none' (clean only); "
                        "default: default")
    p.add_argument("--severities", action=ListAction, type=int, default=[1, 2, 3, 4, 5],
                   help="severities 1..5, space- or comma-separated (0, the clean set, is "
                        "always measured)")
    p.add_argument("--seed", type=int, default=0, help="corruption seed (default 0)")
    p.add_argument("--out", default="robustness", help="output folder (default: robustness/)")
    p.add_argument("--frame-batch", type=int, default=32)
    p.add_argument("--window-batch", type=int, default=32)
    p.add_argument("--num-workers", type=int, default=0,
                   help="processes decoding and corrupting frames (default 0: in this one)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _models(args) -> list[tuple[str, Path, str | None]]:
    models = named_checkpoints(args)
    if args.reference:
        ref = Path(args.reference)
        if ref.resolve() not in {c.resolve() for _, c, _ in models}:
            models.append((f"{model_name(ref)}-reference", ref, args.reference_config))
    seen: dict[str, int] = {}
    unique = []
    for name, ckpt, cfg in models:
        seen[name] = seen.get(name, 0) + 1
        unique.append((name if seen[name] == 1 else f"{name}-{seen[name]}", ckpt, cfg))
    return unique


def _format_mce(name: str, mce: dict) -> str:
    def pct(x: float) -> str:
        return "n/a" if math.isnan(x) else f"{100 * x:.1f}%"

    parts = [f"{metric}: mCE {pct(m['mce'])}, relative mCE {pct(m['relative_mce'])}"
             for metric, m in mce.items()]
    return f"{name}: " + "; ".join(parts)


def _mce_table(summary: dict[str, dict]) -> str:
    lines = ["### mean corruption error (reference = 100 %)", "",
             "| model | " + " | ".join(f"mCE {m} | relative mCE {m}" for m in MCE_METRICS) + " |",
             "| --- |" + " ---: | ---: |" * len(MCE_METRICS)]
    for name, mce in summary.items():
        cells = []
        for m in MCE_METRICS:
            for key in ("mce", "relative_mce"):
                x = mce[m][key]
                cells.append("n/a" if math.isnan(x) else f"{100 * x:.1f} %")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    notes = sorted({f"{m}: {', '.join(mce[m]['relative_undefined'])}" for mce in summary.values()
                    for m in MCE_METRICS if mce[m]["relative_undefined"]})
    if notes:
        lines += ["", "Relative mCE over the corruptions where the reference loses accuracy; "
                  "undefined for " + "; ".join(notes) + "."]
    return "\n".join(lines) + "\n"


def _read_seed_folders(folders: list[str]) -> dict[str, list[dict]]:
    """``{network name: [record per folder]}`` from the ``<name>.json`` files of each folder."""
    records: dict[str, list[dict]] = {}
    for folder in map(Path, folders):
        files = sorted(folder.glob("*.json")) if folder.is_dir() else []
        found = 0
        for file in files:
            try:
                record = json.loads(file.read_text())
            except (OSError, ValueError) as err:
                raise ValueError(f"{file}: not a readable JSON file ({err})") from None
            if not isinstance(record, dict) or "corruptions" not in record:
                continue  # another command's file
            records.setdefault(str(record.get("name") or file.stem), []).append(record)
            found += 1
        if not found:
            raise ValueError(f"--combine {folder}: no robustness result in it (the <name>.json "
                             "files that robustloc-robustness writes)")
    counts = {name: len(runs) for name, runs in records.items()}
    if len(set(counts.values())) > 1:
        raise ValueError("--combine: the folders do not hold the same networks (seeds per "
                         f"network: {', '.join(f'{n} {c}' for n, c in counts.items())})")
    return records


def _combine(args) -> int:
    from robustloc.inference.robustness import (
        combine_seeds,
        percent_over_seeds,
        plot_curves,
        seed_markdown,
    )

    try:
        records = _read_seed_folders(args.combine)
        combined = combine_seeds(records)
    except ValueError as err:
        print(f"robustloc-robustness: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "robustness.md", seed_markdown(records, combined))
    atomic_write(out / "seeds.json", json.dumps(
        {"folders": args.combine, "networks": combined}, indent=2) + "\n")
    if any(run["corruptions"] for runs in records.values() for run in runs):
        for metric in MCE_METRICS:
            plot_curves(records, metric, out / f"robustness_{metric}.png", _UNITS[metric[0]])
    for name, c in combined.items():
        line = f"{name}: {c['seeds']} seeds"
        if c["mce"]:
            line += "; " + "; ".join(f"{m}: mCE {percent_over_seeds(c['mce'][m]['mce'])}"
                                     for m in MCE_METRICS)
        print(line)
    print(f"robustloc-robustness: {len(records)} network(s) over {len(args.combine)} seed "
          f"folder(s) -> {out}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``robustloc-robustness``; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.combine or not args.checkpoint:
        if not args.combine:
            print("robustloc-robustness: give --checkpoint (repeatable), or --combine with "
                  "earlier results", file=sys.stderr)
            return 2
        if args.checkpoint:
            print("robustloc-robustness: --combine reads earlier results: give it without "
                  "--checkpoint", file=sys.stderr)
            return 2
        return _combine(args)
    # Imported after parsing: --help and argument errors answer without loading torch.
    import torch

    from robustloc.data.corruptions import parse_kinds
    from robustloc.inference.checkpoint import build_test_dataset, load_checkpoint
    from robustloc.inference.robustness import (
        corruption_errors,
        evaluate_grid,
        markdown_table,
        plot_curves,
    )
    from robustloc.inference.sequence import NonFiniteOutputError

    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    try:
        kinds = parse_kinds(",".join(args.corruptions))
        bad = [s for s in args.severities if s not in range(0, 6)]
        if bad:
            raise ValueError(f"--severities: expected integers 0..5, got {bad}")
        models = _models(args)
        sequences = args.sequences or None
        loaded = []
        for name, ckpt, cfg in models:
            model = load_checkpoint(ckpt, cfg, device)
            dataset, described = build_test_dataset(model, args.root, args.scene, sequences)
            loaded.append((name, ckpt, model, dataset, described))
    except (OSError, ValueError) as err:
        print(f"robustloc-robustness: {err}", file=sys.stderr)
        return 2
    severities = sorted({s for s in args.severities if s > 0}) if kinds else []
    total = len(loaded) * (1 + len(kinds) * len(severities))
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="robustness", unit="cell", file=sys.stderr)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, records = {}, {}
    try:
        for name, ckpt, model, dataset, described in loaded:
            def tick(kind: str, severity: int, name: str = name) -> None:
                if bar is not None:
                    bar.set_postfix_str(f"{name} {kind} {severity}")
                    bar.update(1)

            results[name] = evaluate_grid(model.model, model.stats, dataset, kinds, severities,
                                          args.seed, tick, frame_batch=args.frame_batch,
                                          window_batch=args.window_batch,
                                          num_workers=args.num_workers)
            records[name] = {"name": name, "checkpoint": str(ckpt), **described,
                             "seed": args.seed, **results[name]}
    except NonFiniteOutputError as err:
        print(f"robustloc-robustness: {ckpt}: {err}; no results written", file=sys.stderr)
        return 2
    except (OSError, ValueError) as err:
        print(f"robustloc-robustness: {err}", file=sys.stderr)
        return 2
    finally:
        if bar is not None:
            bar.close()
    summary = {}
    if args.reference:
        ref_name = next(n for n, c, *_ in loaded if c.resolve() == Path(args.reference).resolve())
        for name in results:
            summary[name] = {m: corruption_errors(results[name], results[ref_name], m)
                             for m in MCE_METRICS} if kinds else {}
            records[name]["mce"] = {"reference": ref_name, **summary[name]}
    for name, record in records.items():
        atomic_write(out / f"{name}.json", json.dumps(record, indent=2) + "\n")
    table = markdown_table(results)
    if summary and kinds:
        table += "\n" + _mce_table(summary)
    atomic_write(out / "robustness.md", table)
    if kinds:
        for metric in MCE_METRICS:
            plot_curves(results, metric, out / f"robustness_{metric}.png",
                        _UNITS[metric[0]])
    for name in results:
        clean = results[name]["clean"]
        print(f"{name}: clean t_median {clean['t_median']:.3f} m, r_median "
              f"{clean['r_median']:.3f} deg")
        if summary.get(name):
            print(_format_mce(name, summary[name]))
    print(f"robustloc-robustness: {len(results)} model(s), {len(kinds)} corruption(s) x "
          f"{len(severities)} severities -> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
