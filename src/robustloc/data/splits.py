"""The paper's train/test splits (supplement, dataset configuration tables) and validation carving.

Each scene of the paper is one prepared scene; its Hydra config is ``conf/data/<config>.yaml``.
The validation split is carved from the end of every training sequence, so model selection never
sees the test sequences.
"""

from __future__ import annotations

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


def carve_validation(length: int, val_fraction: float) -> tuple[range, range]:
    """Split frames ``0..length-1`` of a training sequence into (train, validation) ranges.

    The validation frames are the last ``round(length * val_fraction)`` (at least one when
    ``val_fraction > 0``); at least one training frame must remain.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction: expected a number in [0, 1), got {val_fraction}")
    n_val = 0 if val_fraction == 0 else max(1, round(length * val_fraction))
    if length - n_val < 1:
        raise ValueError(
            f"val_fraction {val_fraction} leaves no training frame in a sequence of {length}"
        )
    return range(0, length - n_val), range(length - n_val, length)
