"""Paired comparisons over seeds: does the paper's ordering of two rows hold at this scale?

Each comparison the paper makes is a pair of rows of one table: RobustLoc against each baseline
(Tables 1-3), or an ablation row against the row above it (Tables 4 and 5). For one cell (one
column) the difference of seed ``s`` is ``d_s = ours(row, s) - ours(reference, s)`` over the
seeds both rows finished, reported as mean ± sample standard deviation, per number of the cell
(translation, rotation). The verdict is a two-sided paired t-test at the 5 % level: the mean
difference counts when ``|mean| > t(0.975, n - 1) * std / sqrt(n)``, and then the paper's
ordering ``holds`` when the sign agrees with the paper's difference of the same two cells and is
``reversed`` when it does not; otherwise the difference is ``within noise``. A cell the paper
gives no number for has ``no paper number``; fewer than two common seeds, ``one seed``.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

#: Two-sided 95 % quantiles of Student's t distribution, t(0.975, df), df = 1..10.
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
         9: 2.262, 10: 2.228}

HOLDS, REVERSED, NOISE = "holds", "reversed", "within noise"
NO_PAPER, ONE_SEED = "no paper number", "one seed"


@dataclass(frozen=True)
class Paired:
    """The paired difference of one number of a cell over ``n`` seeds, and its verdict."""

    mean: float
    std: float
    n: int
    verdict: str

    def text(self) -> str:
        """``"-1.23 ± 0.45 (holds)"``; with one seed the difference alone."""
        spread = f" ± {self.std:.2f}" if self.n > 1 else ""
        return f"{self.mean:+.2f}{spread} ({self.verdict})"


def paper_numbers(text: str) -> tuple[float, ...] | None:
    """The numbers of a published cell (``"4.68 / 2.67"`` -> ``(4.68, 2.67)``); None for the
    paper's ``-`` (no data) or a blank cell."""
    parts = [p.strip() for p in text.split("/")]
    try:
        return tuple(float(p) for p in parts)
    except ValueError:
        return None


def verdict(diffs: Sequence[float], paper_delta: float | None) -> str:
    """The verdict of the paired differences ``diffs`` given the paper's difference."""
    if len(diffs) < 2:
        return ONE_SEED
    if paper_delta is None:
        return NO_PAPER
    mean, std, n = statistics.mean(diffs), statistics.stdev(diffs), len(diffs)
    threshold = T_975.get(n - 1, 1.96) * std / math.sqrt(n)
    if abs(mean) <= threshold:
        return NOISE
    if paper_delta == 0:
        return NOISE
    return HOLDS if (mean < 0) == (paper_delta < 0) else REVERSED


def paired(row: Mapping[str, Sequence[float]], reference: Mapping[str, Sequence[float]],
           paper_row: str, paper_reference: str) -> list[Paired]:
    """Per number of the cell: the difference ``row - reference`` over their common seeds
    (``{seed: numbers}``), with the verdict against the paper's two cells. Empty when the rows
    share no seed."""
    seeds = [s for s in row if s in reference]
    if not seeds:
        return []
    a, b = paper_numbers(paper_row), paper_numbers(paper_reference)
    out = []
    for k in range(len(row[seeds[0]])):
        diffs = [row[s][k] - reference[s][k] for s in seeds]
        delta = a[k] - b[k] if a is not None and b is not None and k < min(len(a), len(b)) \
            else None
        std = statistics.stdev(diffs) if len(diffs) > 1 else 0.0
        out.append(Paired(statistics.mean(diffs), std, len(diffs), verdict(diffs, delta)))
    return out
