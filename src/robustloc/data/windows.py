"""Covisible N-frame windows over one sequence.

A window is a list of ``n_frames`` frame indices centred on one frame (the scored frame sits at
position ``n_frames // 2``), spaced ``skip`` frames apart in both directions, and clamped inside
``[0, sequence_length)`` so that a window never leaves its sequence: near the ends the outer
indices repeat the first/last frame, as in the reference implementation. On RobotCar the frames
are about 0.3 m apart, so the reference ``skip = 10`` spaces a window's frames about 3 m apart.
"""

from __future__ import annotations

import numpy as np
import torch


def _check(center: int, sequence_length: int, n_frames: int) -> None:
    if sequence_length < 1:
        raise ValueError(f"window: sequence_length must be >= 1, got {sequence_length}")
    if not 0 <= center < sequence_length:
        raise ValueError(f"window: center {center} outside the sequence [0, {sequence_length})")
    if n_frames < 1 or n_frames % 2 == 0:
        raise ValueError(f"window: n_frames must be a positive odd number, got {n_frames}")


def window_indices(center: int, sequence_length: int, n_frames: int, skip: int) -> np.ndarray:
    """Frame indices (n_frames,) int64 of the window centred on ``center``.

    Offsets are ``skip * (-(n_frames // 2), ..., 0, ..., n_frames // 2)``, clamped to the sequence.
    """
    _check(center, sequence_length, n_frames)
    if skip < 1:
        raise ValueError(f"window: skip must be >= 1, got {skip}")
    half = n_frames // 2
    offsets = np.arange(-half, half + 1, dtype=np.int64) * skip
    return np.clip(center + offsets, 0, sequence_length - 1)


def random_window_indices(
    center: int,
    sequence_length: int,
    n_frames: int,
    skip: int,
    generator: torch.Generator | None = None,
) -> np.ndarray:
    """A training window whose gaps are drawn independently and uniformly from ``[1, 2 skip - 1]``.

    The mean gap stays ``skip`` (the spacing of :func:`window_indices`), while the network sees
    the varied frame spacing of a car that changes speed. Uses ``torch``'s generator (the global
    one by default), which DataLoader seeds per worker. Returns (n_frames,) int64, clamped.
    """
    _check(center, sequence_length, n_frames)
    if skip < 1:
        raise ValueError(f"window: skip must be >= 1, got {skip}")
    half = n_frames // 2
    gaps = torch.randint(1, 2 * skip, (2, half), generator=generator).numpy().astype(np.int64)
    before = center - np.cumsum(gaps[0])[::-1]
    after = center + np.cumsum(gaps[1])
    indices = np.concatenate([before, [center], after]).astype(np.int64)
    return np.clip(indices, 0, sequence_length - 1)
