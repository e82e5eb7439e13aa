"""The paper's train/test splits (supplement, dataset configuration tables) and validation carving.

Each scene of the paper is one prepared scene; its Hydra config is ``conf/data/<config>.yaml``.
The validation split is carved from every training sequence, so model selection never sees the
test sequences: by default as blocks interleaved with the training frames (``interleaved``), each
kept apart from them by a guard gap; or as the last frames of the sequence (``tail``, the earlier
default: a stretch of road the network never saw, which measures extrapolation).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass


@dataclass(frozen=True)
class PaperSplit:
    """A scene of the paper: the prepared ``scene`` and its train/test sequence names."""

    scene: str
    train: tuple[str, ...]
    test: tuple[str, ...]


_LOOP_CROSS_DAY = PaperSplit(
    "robotcar_loop",
    ("2014-06-26-08-53-56", "2014-06-26-09-24-58"),
    ("2014-06-23-15-36-04", "2014-06-23-15-41-25"),
)

PAPER_SPLITS: dict[str, PaperSplit] = {
    "robotcar_loop_cross_day": _LOOP_CROSS_DAY,
    "robotcar_loop_within_day": PaperSplit(
        "robotcar_loop",
        ("2014-06-26-09-24-58", "2014-06-23-15-41-25"),
        ("2014-06-26-08-53-56", "2014-06-23-15-36-04"),
    ),
    "robotcar_full": PaperSplit(
        "robotcar_full",
        ("2014-11-28-12-07-13", "2014-12-02-15-30-08"),
        ("2014-12-09-13-21-02",),
    ),
    "4seasons_business_campus": PaperSplit(
        "4seasons_business_campus",
        ("2020-10-08--09-30-57", "2021-01-07--13-12-23"),
        ("2021-02-25--14-16-43",),
    ),
    "4seasons_neighborhood": PaperSplit(
        "4seasons_neighborhood",
        ("2020-03-26--13-32-55", "2020-10-07--14-47-51", "2020-10-07--14-53-52",
         "2020-12-22--11-54-24", "2021-02-25--13-25-15", "2021-05-10--18-02-12"),
        ("2021-05-10--18-32-32",),
    ),
    "4seasons_old_town": PaperSplit(
        "4seasons_old_town",
        ("2020-10-08--11-53-41", "2021-01-07--10-49-45", "2021-05-10--21-32-00"),
        ("2021-02-25--12-34-08",),
    ),
    "robotcar_perturbed_medium": PaperSplit(
        "robotcar_loop_medium", _LOOP_CROSS_DAY.train, _LOOP_CROSS_DAY.test
    ),
    "robotcar_perturbed_hard": PaperSplit(
        "robotcar_loop_hard", _LOOP_CROSS_DAY.train, _LOOP_CROSS_DAY.test
    ),
}


VAL_SPLITS = ("interleaved", "tail")


def carve_validation(
    length: int,
    val_fraction: float,
    mode: str = "interleaved",
    block: int = 50,
    guard: int = 0,
    phase: float = 0.5,
) -> tuple[list[range], list[range]]:
    """Split frames ``0..length-1`` of a training sequence into (training, validation) ranges.

    ``round(length * val_fraction)`` frames (at least one when ``val_fraction > 0``) become
    validation frames. ``tail``: the last ones, one range. ``interleaved``: ``k`` blocks of about
    ``block`` frames centred at ``(i + phase) length / k`` (``phase`` in [0, 1); give the
    traversals of one route different phases so that every stretch of road stays in some
    traversal's training frames), each with ``guard`` frames on both sides
    that belong to neither split (use one window span, so that no training frame is a near
    duplicate of a validation frame); fewer blocks when the guards would not fit. Windows never
    cross a range, so no training window holds a validation frame. Deterministic; at least one
    training frame remains, else a ValueError. A sequence too short for the guard gets the
    largest guard that fits, with a warning.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction: expected a number in [0, 1), got {val_fraction}")
    if mode not in VAL_SPLITS:
        raise ValueError(f"val_split: expected one of {VAL_SPLITS}, got {mode!r}")
    if not 0.0 <= phase < 1.0:
        raise ValueError(f"validation phase: expected a number in [0, 1), got {phase}")
    if block < 1 or guard < 0:
        raise ValueError(f"val_block >= 1 and a guard >= 0 expected, got {block}, {guard}")
    n_val = 0 if val_fraction == 0 else max(1, round(length * val_fraction))
    if n_val == 0:
        return [range(0, length)], []
    if mode == "tail":
        if length - n_val < 1:
            raise ValueError(
                f"val_fraction {val_fraction} leaves no training frame in a sequence of {length}")
        return [range(0, length - n_val)], [range(length - n_val, length)]
    k = max(1, round(n_val / block))
    while k > 1 and n_val + 2 * guard * k > length - k:
        k -= 1
    if n_val >= length:
        raise ValueError(f"val_fraction {val_fraction} leaves no training frame in a sequence of "
                         f"{length}")
    if n_val + 2 * guard > length - 1:
        fitting = (length - 1 - n_val) // 2
        warnings.warn(f"validation guard reduced from {guard} to {fitting} frames: a sequence of "
                      f"{length} frames is too short for one window span on both sides of its "
                      f"{n_val} validation frames", stacklevel=2)
        guard = fitting
    sizes = [n_val // k + (i < n_val % k) for i in range(k)]
    starts = [min(max(round((i + phase) * length / k - size / 2), guard), length - guard - size)
              for i, size in enumerate(sizes)]
    val = [range(a, a + size) for a, size in zip(starts, sizes, strict=True)]
    train, cursor = [], 0
    for r in val:
        if r.start - guard > cursor:
            train.append(range(cursor, r.start - guard))
        cursor = max(cursor, r.stop + guard)
    if cursor < length:
        train.append(range(cursor, length))
    if not train:
        raise ValueError(f"val_fraction {val_fraction} leaves no training frame in a sequence of "
                         f"{length}")
    return train, val
