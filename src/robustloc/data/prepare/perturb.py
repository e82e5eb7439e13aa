"""Perturbed RobotCar: weather, lens and sensor corruptions of prepared images.

Kinds: ``fog``, ``snow``, ``spatter`` (water/mud on the lens) and ``gaussian_noise`` are the
ImageNet-C corruptions of ``imagecorruptions``; ``rain`` is kornia's ``RandomRain``
(:mod:`robustloc.data.corruptions`, which ``robustloc-robustness`` also corrupts frames with, on
the fly). Severity is 1..5 for every kind.

Presets (the paper's Perturbed RobotCar; each test frame independently):

- ``medium``: one of fog, snow, rain, spatter, drawn per frame.
- ``hard``: the medium corruption of the frame, then Gaussian noise added on top ("with added
  Gaussian noise"; our reading of the paper, which gives no more detail).

Deterministic: :func:`perturb_image` with the same image, kind, severity and seed always returns
the same output, whatever the process or the order of calls. The offline writer derives each
frame's seed from the run's seed, the sequence name and the frame's timestamp
(:func:`~robustloc.data.corruptions.frame_seed`), so frames differ from one another but a rerun
reproduces them exactly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch

from robustloc.data.corruptions import KINDS as _ALL_KINDS
from robustloc.data.corruptions import check_kind, corrupt_image, frame_seed, seed32
from robustloc.data.images import png_size, read_png, save_png
from robustloc.data.layout import is_complete, read_sequence
from robustloc.data.prepare.writer import RawSequence, write_sequence

KINDS = _ALL_KINDS[:5]
"""The kinds of the offline perturbed scenes (the paper's weather corruptions and noise)."""


@dataclass(frozen=True)
class PerturbationPreset:
    """``choose``: one kind drawn per frame (if any); ``always``: kinds applied after, in order."""

    choose: tuple[str, ...]
    always: tuple[str, ...] = ()


PRESETS = {
    "medium": PerturbationPreset(choose=("fog", "snow", "rain", "spatter")),
    "hard": PerturbationPreset(choose=("fog", "snow", "rain", "spatter"),
                               always=("gaussian_noise",)),
}


def _check_kind(kind: str, severity: int) -> None:
    if kind not in KINDS:
        raise ValueError(f"perturbation kind: expected one of {KINDS}, got {kind!r}")
    check_kind(kind, severity)


def perturb_image(image: np.ndarray, kind: str, severity: int = 3, seed: int = 0) -> np.ndarray:
    """Corrupt a uint8 RGB image (H, W, 3), H and W >= 32, by one of :data:`KINDS`
    (:func:`robustloc.data.corruptions.corrupt_image`); returns a new uint8 (H, W, 3)."""
    _check_kind(kind, severity)
    return corrupt_image(image, kind, severity, seed)


def frame_kinds(preset: PerturbationPreset, seed: int) -> list[str]:
    """The kinds applied to the frame whose seed is ``seed``, in order."""
    kinds = []
    if preset.choose:
        rng = np.random.default_rng(seed32(seed, 7919))
        kinds.append(preset.choose[int(rng.integers(len(preset.choose)))])
    return kinds + list(preset.always)


def perturb_frame(image: np.ndarray, preset: PerturbationPreset, severity: int, seed: int
                  ) -> tuple[np.ndarray, list[str]]:
    """Apply a preset to one frame: (corrupted image, kinds applied)."""
    kinds = frame_kinds(preset, seed)
    for i, kind in enumerate(kinds):
        image = perturb_image(image, kind, severity, seed32(seed, i))
    return image, kinds


def _init_worker() -> None:
    # One intra-op thread per worker process: the workers already use every core.
    torch.set_num_threads(1)


def _perturb_task(task: tuple[tuple[str, int], str, tuple, tuple, int]) -> list[str]:
    (src, seed), dst, choose, always, severity = task
    preset = PerturbationPreset(tuple(choose), tuple(always))
    kinds = frame_kinds(preset, seed)
    if png_size(dst) is None:
        out, kinds = perturb_frame(read_png(src), preset, severity, seed)
        save_png(dst, out)
    return kinds


def read_source_sequence(src_dir: Path, preset: PerturbationPreset, severity: int, seed: int,
                         options: dict) -> RawSequence:
    """A prepared sequence to perturb: its frames, poses and meta, each frame's source its image
    and its seed (:func:`~robustloc.data.corruptions.frame_seed`); ``describe`` counts the
    kinds applied (recorded with ``options`` in ``meta.json``)."""
    for kind in preset.choose + preset.always:
        _check_kind(kind, severity)
    seq = read_sequence(src_dir)

    def describe(_: Path, applied: list[list[str]]) -> dict:
        counts: dict[str, int] = {}
        for kinds in applied:
            for kind in kinds:
                counts[kind] = counts.get(kind, 0) + 1
        return {"perturbation": {**options, "counts": counts}}

    sources = [(str(p), frame_seed(seed, seq.name, ts))
               for ts, p in zip(seq.timestamps.tolist(), seq.image_paths, strict=True)]
    meta = {**seq.meta, "perturbed_from": seq.meta.get("source")}
    return RawSequence(seq.timestamps, seq.poses, sources, meta, describe)


def perturb_scene(
    root: str | os.PathLike,
    scene: str,
    out_scene: str,
    sequences: list[str],
    preset: str | PerturbationPreset = "medium",
    severity: int = 3,
    seed: int = 0,
    link_others: bool = True,
    workers: int = 1,
    progress: bool = True,
) -> Path:
    """Write ``root/out_scene`` with perturbed copies of ``sequences`` of ``root/scene``.

    With ``link_others`` every other complete sequence of the source scene is linked (relative
    symlink) into the new scene unchanged, so that training sequences and the perturbed test
    sequences form one scene, as a data config expects.
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"perturbation preset: expected one of {sorted(PRESETS)}, "
                             f"got {preset!r}")
        preset = PRESETS[preset]
    if not sequences:
        raise ValueError("perturb: no sequence given (expected the test sequences to corrupt)")
    src_scene, dst_scene = Path(root) / scene, Path(root) / out_scene
    if src_scene.resolve() == dst_scene.resolve():
        raise ValueError(f"{dst_scene}: the perturbed scene must differ from its source scene")
    for name in sequences:
        options = {"source": "perturb", "choose": list(preset.choose),
                   "always": list(preset.always), "severity": severity, "seed": seed,
                   "from": str((src_scene / name).resolve())}
        write_sequence(dst_scene / name,
                       partial(read_source_sequence, src_scene / name, preset, severity, seed,
                               options),
                       options, (preset.choose, preset.always, severity), workers, progress,
                       convert=_perturb_task, initializer=_init_worker if workers > 1 else None)
    if link_others:
        for other in sorted(p for p in src_scene.iterdir() if p.is_dir() and is_complete(p)):
            link = dst_scene / other.name
            if other.name in sequences or link.exists() or link.is_symlink():
                continue
            link.symlink_to(os.path.relpath(other, dst_scene), target_is_directory=True)
    return dst_scene
