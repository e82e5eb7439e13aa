"""Robustness as a measurement: pose errors per corruption and severity, and the mean corruption
error (mCE) of ImageNet-C (Hendrycks & Dietterich, ICLR 2019).

The test frames are corrupted on the fly, at their stored resolution, before the evaluation
transform (:class:`Corruption`, deterministic in the image, kind, severity, seed, sequence and
timestamp: :mod:`robustloc.data.corruptions`); every window is evaluated through the shared-trunk
path (:func:`~robustloc.inference.sequence.predict_sequences`) and the centre frame of each
window is scored by :class:`~robustloc.metrics.PoseErrors`, as the test loop of training does.
Severity 0 is the clean test set.

A result (:func:`evaluate_grid`) is ``{"clean": errors, "corruptions": {kind: {"1": errors, ...}}}``
where ``errors`` holds every key of :meth:`PoseErrors.compute` as floats.

mCE (:func:`corruption_errors`), for a model f, a reference model ref, and an error E (e.g. the
median translation error), summed over the severities s of corruption c:

- ``CE_c = sum_s E(f, c, s) / sum_s E(ref, c, s)``, ``mCE = mean_c CE_c``;
- ``relative CE_c = sum_s (E(f, c, s) - E(f, clean)) / sum_s (E(ref, c, s) - E(ref, clean))``,
  ``relative mCE = mean_c relative CE_c``: how much of its clean accuracy a model loses,
  relative to how much the reference loses.

Below 1 (100 %) a model is more robust than the reference. A relative CE is undefined (NaN)
where the reference loses nothing under a corruption (its summed excess error is <= 0); the
relative mCE then averages the kinds where it is defined, and names the others.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset

from robustloc.data.corruptions import check_kind, corrupt_image, frame_seed
from robustloc.data.dataset import WindowDataset
from robustloc.data.images import read_frame
from robustloc.data.poses import PoseStats
from robustloc.geometry import matrix_to_quaternion
from robustloc.inference.sequence import FrameFilter, decode_poses, model_device, predict_sequences
from robustloc.metrics import PoseErrors
from robustloc.models.trunk_head import has_split

__all__ = [
    "Corruption",
    "centre_errors",
    "combine_seeds",
    "corruption_errors",
    "evaluate_grid",
    "markdown_table",
    "model_outputs",
    "percent_over_seeds",
    "plot_curves",
    "seed_markdown",
]

Errors = dict[str, float]
Result = dict  # {"clean": Errors, "corruptions": {kind: {"<severity>": Errors}}}


@dataclass(frozen=True)
class Corruption:
    """A :data:`~robustloc.inference.sequence.FrameFilter`: ``kind`` at ``severity`` (1..5),
    each frame seeded by ``frame_seed(seed, sequence, timestamp)``, so a frame is corrupted the
    same way in every window, process and run."""

    kind: str
    severity: int
    seed: int = 0

    def __post_init__(self) -> None:
        check_kind(self.kind, self.severity)

    def __call__(self, sequence: str, timestamp: int, image: torch.Tensor) -> torch.Tensor:
        """uint8 (3, H, W) -> corrupted uint8 (3, H, W)."""
        rgb = image.permute(1, 2, 0).numpy()
        out = corrupt_image(rgb, self.kind, self.severity, frame_seed(self.seed, sequence,
                                                                      timestamp))
        return torch.from_numpy(np.array(out)).permute(2, 0, 1)


class _Windows(Dataset):
    """Windows of ``dataset`` as transformed ``(N, 3, H, W)``, frames through ``frame_filter``:
    for networks without the trunk/head split, evaluated window by window."""

    def __init__(self, dataset: WindowDataset, frame_filter: FrameFilter | None) -> None:
        self.dataset = dataset
        self.frame_filter = frame_filter

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> torch.Tensor:
        seq_id, frames = self.dataset.window(index)
        seq = self.dataset.sequences[seq_id]
        decoded = {}
        for f in frames.tolist():
            if f not in decoded:
                image = read_frame(seq.image_paths[f])
                if self.frame_filter is not None:
                    image = self.frame_filter(seq.name, int(seq.timestamps[f]), image)
                decoded[f] = image
        return self.dataset.transform(torch.stack([decoded[f] for f in frames.tolist()]))


def model_outputs(model: nn.Module, dataset: WindowDataset, frame_filter: FrameFilter | None = None,
                  frame_batch: int = 32, window_batch: int = 32, num_workers: int = 0
                  ) -> torch.Tensor:
    """Outputs ``(len(dataset), N, 3 + d)`` of ``model`` (eval mode) at its ``output_level`` on
    every window of an evaluation ``dataset``, frames through ``frame_filter``: shared-trunk for
    networks with the trunk/head split, window by window otherwise."""
    level = getattr(model, "output_level", "L")
    if has_split(model):
        return predict_sequences(model, dataset, frame_batch, window_batch, num_workers,
                                 frame_filter)[level]
    device = model_device(model)
    loader = DataLoader(_Windows(dataset, frame_filter), batch_size=window_batch,
                        num_workers=num_workers)
    with torch.no_grad():
        return torch.cat([model(images.to(device))[level].cpu() for images in loader])


def centre_errors(outputs: torch.Tensor, dataset: WindowDataset, rotation, stats: PoseStats
                  ) -> Errors:
    """:class:`PoseErrors` of the centre frames of ``outputs`` ``(len(dataset), N, 3 + d)``
    against the dataset's poses: every key of ``compute()``, as floats (lists for non-scalar
    values)."""
    c = outputs.shape[1] // 2
    targets = []
    for i in range(len(dataset)):
        seq_id, frames = dataset.window(i)
        targets.append(dataset.sequences[seq_id].poses[frames[c]])
    target = torch.from_numpy(np.stack(targets)).double()
    pred_t, pred_q = decode_poses(outputs[:, c], rotation, stats)
    metric = PoseErrors(sync_on_compute=False)
    metric.update(pred_t, pred_q, target[:, :3, 3], matrix_to_quaternion(target[:, :3, :3]))
    return {k: (float(v) if torch.as_tensor(v).numel() == 1 else torch.as_tensor(v).tolist())
            for k, v in metric.compute().items()}


def evaluate_grid(model: nn.Module, stats: PoseStats, dataset: WindowDataset,
                  kinds: Iterable[str], severities: Iterable[int], seed: int = 0,
                  on_cell: Callable[[str, int], None] | None = None, **loader) -> Result:
    """Errors of ``model`` on the clean ``dataset`` and under every ``kind`` x ``severity``
    (severity 0 is the clean set). ``on_cell(kind, severity)`` is called after each cell
    (``("clean", 0)`` first); ``loader``: ``frame_batch``, ``window_batch``, ``num_workers``
    of :func:`model_outputs`."""
    kinds, severities = list(kinds), sorted({int(s) for s in severities} - {0})
    for kind in kinds:
        for s in severities:
            check_kind(kind, s)

    def errors(frame_filter: FrameFilter | None) -> Errors:
        outputs = model_outputs(model, dataset, frame_filter, **loader)
        return centre_errors(outputs, dataset, model.rotation, stats)

    result: Result = {"clean": errors(None), "corruptions": {}}
    if on_cell is not None:
        on_cell("clean", 0)
    for kind in kinds:
        cells = result["corruptions"].setdefault(kind, {})
        for s in severities:
            cells[str(s)] = errors(Corruption(kind, s, seed))
            if on_cell is not None:
                on_cell(kind, s)
    return result


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0 and math.isfinite(num) else math.nan


def corruption_errors(result: Result, reference: Result, metric: str = "t_median") -> dict:
    """ImageNet-C's corruption errors of ``result`` relative to ``reference`` on ``metric``
    (see the module docstring): ``{"ce": {kind: x}, "mce": x, "relative_ce": {kind: x},
    "relative_mce": x}`` as fractions (1.0 = the reference). Every kind and severity of
    ``result`` must be in ``reference``. The relative mCE averages the kinds whose relative CE
    is defined; ``"relative_undefined"`` lists the others (where the reference's summed error
    does not exceed its clean error)."""
    ce, rel = {}, {}
    clean, ref_clean = result["clean"][metric], reference["clean"][metric]
    for kind, cells in result["corruptions"].items():
        ref_cells = reference["corruptions"].get(kind, {})
        missing = sorted(set(cells) - set(ref_cells))
        if missing:
            raise ValueError(f"reference: no {kind} at severities {missing}")
        ours = [cells[s][metric] for s in cells]
        theirs = [ref_cells[s][metric] for s in cells]
        ce[kind] = _ratio(sum(ours), sum(theirs))
        rel[kind] = _ratio(sum(e - clean for e in ours), sum(e - ref_clean for e in theirs))
    defined = [x for x in rel.values() if not math.isnan(x)]
    return {"ce": ce, "mce": float(np.mean(list(ce.values()))) if ce else math.nan,
            "relative_ce": rel,
            "relative_mce": float(np.mean(defined)) if defined else math.nan,
            "relative_undefined": sorted(k for k, x in rel.items() if math.isnan(x))}


def _cell(errors: Errors, metrics: tuple[str, ...]) -> str:
    return " / ".join(f"{errors[m]:.3g}" for m in metrics)


def markdown_table(results: Mapping[str, Result], metrics: tuple[str, ...] = ("t_median",
                                                                             "r_median")) -> str:
    """One Markdown table per model: a row per corruption, a column per severity (0: clean),
    each cell ``metrics`` joined by " / " (default: median metres / median degrees)."""
    out = []
    for name, result in results.items():
        severities = sorted({int(s) for cells in result["corruptions"].values() for s in cells})
        out.append(f"### {name}\n\n{' / '.join(metrics)}\n")
        out.append("| corruption | " + " | ".join(str(s) for s in [0, *severities]) + " |")
        out.append("| --- |" + " ---: |" * (len(severities) + 1))
        for kind, cells in result["corruptions"].items():
            row = [_cell(result["clean"], metrics)]
            row += [_cell(cells[str(s)], metrics) if str(s) in cells else "" for s in severities]
            out.append(f"| {kind} | " + " | ".join(row) + " |")
        out.append("")
    return "\n".join(out)


def plot_curves(results: Mapping[str, Result | Sequence[Result]], metric: str,
                path: str | Path, unit: str = "") -> Path:
    """One panel per corruption, ``metric`` against severity (0 = clean), one line per model.
    A model given as several results (its seeds) is drawn as their mean with a band from the
    lowest to the highest seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = {name: [given] if isinstance(given, Mapping) else list(given)
              for name, given in results.items()}
    kinds = list(dict.fromkeys(k for runs in series.values() for r in runs
                               for k in r["corruptions"]))
    cols = min(4, max(1, len(kinds)))
    rows = max(1, math.ceil(len(kinds) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False,
                             sharex=True)
    for ax, kind in zip(axes.flat, kinds, strict=False):
        for name, runs in series.items():
            cells = runs[0]["corruptions"].get(kind, {})
            xs = [0, *sorted(int(s) for s in cells)]
            ys = np.array([[run["clean"][metric],
                            *(run["corruptions"][kind][str(s)][metric] for s in xs[1:])]
                           for run in runs])
            label = name if len(runs) == 1 else f"{name} ({len(runs)} seeds)"
            line, = ax.plot(xs, ys.mean(axis=0), marker="o", label=label)
            if len(runs) > 1:
                ax.fill_between(xs, ys.min(axis=0), ys.max(axis=0), color=line.get_color(),
                                alpha=0.2, linewidth=0)
        ax.set_title(kind)
        ax.set_xticks(range(0, 6))
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(kinds):]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{metric} ({unit})" if unit else metric)
    for ax in axes[-1]:
        ax.set_xlabel("severity")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)),
               bbox_to_anchor=(0.5, 0.0))
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _mean_std(values: Sequence[float]) -> str:
    if len(values) == 1:
        return f"{values[0]:.3g}"
    return f"{np.mean(values):.3g} ± {np.std(values, ddof=1):.2g}"


def combine_seeds(records: Mapping[str, Sequence[dict]]) -> dict[str, dict]:
    """The seeds of each network side by side: ``records[name]`` are the records that
    ``robustloc-robustness`` wrote for one network, one per seed (each a :data:`Result`, with
    its ``"mce"`` against the reference of its own seed where one was given). Returns, per
    network, ``{"seeds": n, "mce": {metric: {"mce": [per seed], "relative_mce": [...]}}}``.

    Every seed of every network must hold the same corruptions and severities, and the mCE of
    either all seeds or none, against one reference name; a ValueError says which differs."""
    out = {}
    grid = None
    for name, runs in records.items():
        if not runs:
            raise ValueError(f"{name}: no seed")
        for run in runs:
            this = {k: sorted(v) for k, v in run["corruptions"].items()}
            if grid is None:
                grid, first = this, name
            elif this != grid:
                raise ValueError(f"{name}: its corruptions and severities {this} are not those "
                                 f"of {first} {grid}")
        with_mce = [run for run in runs if run.get("mce")]
        if with_mce and len(with_mce) != len(runs):
            raise ValueError(f"{name}: {len(with_mce)} of its {len(runs)} seeds have an mCE")
        references = {run["mce"]["reference"] for run in with_mce}
        if len(references) > 1:
            raise ValueError(f"{name}: its seeds' mCE are against different references "
                             f"({', '.join(sorted(references))})")
        mce = {}
        for metric in ("t_median", "r_median"):
            if with_mce:
                mce[metric] = {key: [run["mce"][metric][key] for run in with_mce]
                               for key in ("mce", "relative_mce")}
        out[name] = {"seeds": len(runs), "mce": mce}
    return out


def seed_markdown(records: Mapping[str, Sequence[dict]], combined: Mapping[str, dict],
                  metrics: tuple[str, ...] = ("t_median", "r_median")) -> str:
    """As :func:`markdown_table`, each cell the mean ± standard deviation over a network's seeds
    (``records[name]``: one :data:`Result` per seed), then the mean corruption errors over seeds
    where the records have them (each seed against the reference's run of the same seed);
    ``combined`` is :func:`combine_seeds` of ``records``."""
    out = []
    for name, runs in records.items():
        first = runs[0]
        severities = sorted({int(s) for cells in first["corruptions"].values() for s in cells})
        out.append(f"### {name} ({len(runs)} seeds: mean ± std)\n\n{' / '.join(metrics)}\n")
        out.append("| corruption | " + " | ".join(str(s) for s in [0, *severities]) + " |")
        out.append("| --- |" + " ---: |" * (len(severities) + 1))

        for kind in first["corruptions"]:
            per_seed = [[run["clean"], *(run["corruptions"][kind][str(s)] for s in severities)]
                        for run in runs]
            row = [" / ".join(_mean_std([seed[k][m] for seed in per_seed]) for m in metrics)
                   for k in range(len(severities) + 1)]
            out.append(f"| {kind} | " + " | ".join(row) + " |")
        out.append("")
    if any(c["mce"] for c in combined.values()):
        out += ["### mean corruption error over seeds (reference = 100 %)", "",
                "| model | seeds | " + " | ".join(f"mCE {m} | relative mCE {m}"
                                                  for m in ("t_median", "r_median")) + " |",
                "| --- | ---: |" + " ---: | ---: |" * 2]
        for name, c in combined.items():
            if not c["mce"]:
                continue
            cells = [percent_over_seeds(c["mce"][m][key]) for m in ("t_median", "r_median")
                     for key in ("mce", "relative_mce")]
            out.append(f"| {name} | {c['seeds']} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def percent_over_seeds(values: Sequence[float]) -> str:
    """``"mean ± std %"`` of fractions over seeds (NaN seeds left out, and counted)."""
    finite = [100 * v for v in values if math.isfinite(v)]
    if not finite:
        return "n/a"
    text = f"{np.mean(finite):.1f}" if len(finite) == 1 else (
        f"{np.mean(finite):.1f} ± {np.std(finite, ddof=1):.1f}")
    return text + " %" + ("" if len(finite) == len(values) else
                          f" ({len(finite)} of {len(values)} seeds defined)")
