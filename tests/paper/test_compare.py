"""Mean ± std cells and paired differences over seeds, against hand-computed values."""

from __future__ import annotations

import json
import math

import pytest

from robustloc.paper.compare import (
    HOLDS,
    NO_PAPER,
    NOISE,
    ONE_SEED,
    REVERSED,
    paired,
    paper_numbers,
    verdict,
)
from robustloc.paper.published import TABLES
from robustloc.paper.render import fill, to_markdown, write_tables
from robustloc.paper.sweeps import SweepResults, mean_std
from tests.helpers import errors, write_run

ROW = {"0": (5.0, 2.0), "1": (6.0, 2.5), "2": (7.0, 1.5)}
REFERENCE = {"0": (8.0, 2.0), "1": (9.0, 2.0), "2": (10.5, 2.0)}


def test_paper_numbers_parse_cells_and_refuse_missing_ones():
    assert paper_numbers("4.68 / 2.67") == (4.68, 2.67)
    assert paper_numbers("2.04") == (2.04,)
    assert paper_numbers("-") is None and paper_numbers("") is None


def test_paired_difference_by_hand():
    t, r = paired(ROW, REFERENCE, "4.68 / 2.67", "8.74 / 4.63")
    # t: differences -3, -3, -3.5: mean -19/6, sample std sqrt(1/12).
    assert t.n == 3 and t.mean == pytest.approx(-19 / 6)
    assert t.std == pytest.approx(math.sqrt(1 / 12))
    # |mean| = 3.17 > t(0.975, 2) * std / sqrt(3) = 4.303 * 0.1667 = 0.72, and the paper's
    # RobustLoc is lower too.
    assert t.verdict == HOLDS and t.text() == "-3.17 ± 0.29 (holds)"
    # r: differences 0, +0.5, -0.5: mean 0.
    assert r.mean == pytest.approx(0.0) and r.std == pytest.approx(0.5) and r.verdict == NOISE


def test_verdicts_reversed_no_paper_number_and_one_seed():
    t, _ = paired(ROW, REFERENCE, "9.00 / 1.00", "8.00 / 2.00")  # the paper has it the other way
    assert t.verdict == REVERSED
    t, _ = paired(ROW, REFERENCE, "-", "8.00 / 2.00")
    assert t.verdict == NO_PAPER
    (t, _), = [paired({"0": ROW["0"], "5": (1.0, 1.0)}, REFERENCE, "1 / 1", "2 / 2")]
    assert (t.n, t.verdict, t.text()) == (1, ONE_SEED, "-3.00 (one seed)")
    assert paired({"7": (1.0, 1.0)}, REFERENCE, "1 / 1", "2 / 2") == []


def test_a_large_but_noisy_difference_is_within_noise():
    # Differences -4, 0.5, 0.5: mean -1, std 2.6; threshold 4.303 * 2.6 / sqrt(3) = 6.45.
    assert verdict([-4.0, 0.5, 0.5], -1.0) == NOISE
    assert verdict([-1.0, -1.1, -0.9], -1.0) == HOLDS
    assert verdict([-1.0, -1.1, -0.9], 0.0) == NOISE


def test_mean_std_is_the_sample_standard_deviation():
    assert mean_std([1.0, 2.0, 3.0]) == "2.00 ± 1.00"
    assert mean_std([4.5]) == "4.50"


def _ablation_fixture(tmp_path):
    sweeps = tmp_path / "cpu"
    base = {"0": 10.0, "1": 12.0}
    feature = {"0": 8.0, "1": 9.0}
    for seed in "01":
        write_run(sweeps, "ablation", {"ablation": "base", "seed": seed}, scale="cpu",
                  test=errors(base[seed], 4.0))
        write_run(sweeps, "ablation", {"ablation": "plus_feature_graph", "seed": seed},
                  scale="cpu", test=errors(feature[seed], 3.0 + int(seed)))
    return sweeps


def test_cpu_tables_show_mean_std_and_the_paired_difference_of_each_row_to_the_one_above(
        tmp_path):
    sweeps = _ablation_fixture(tmp_path)
    filled = fill(TABLES["ablation"], SweepResults(sweeps, "cpu"))
    md = to_markdown(filled)
    # base: t 10, 12 -> 11.00 ± 1.41; r 4, 4 -> 4.00 ± 0.00.
    assert "| base model | 8.38 / 4.29 | 11.00 ± 1.41 / 4.00 ± 0.00 |" in md
    assert "| + feature map graph | 7.01 / 3.86 | 8.50 ± 0.71 / 3.50 ± 0.71 |" in md
    # Paired: t -2, -3 -> -2.50 ± 0.71, threshold 12.706 * 0.71 / sqrt 2 = 6.35: within noise.
    # r -1, 0 -> -0.50 ± 0.71: within noise.
    assert ("| + feature map graph − base model | -2.50 ± 0.71 (within noise) / "
            "-0.50 ± 0.71 (within noise) |") in md
    assert "CPU evidence scale, not a reproduction" in md


def test_a_missing_seed_is_said_in_the_cell(tmp_path):
    sweeps = tmp_path / "cpu"
    write_run(sweeps, "ablation", {"ablation": "base", "seed": "0"}, scale="cpu",
              test=errors(10.0, 4.0))
    filled = fill(TABLES["ablation"], SweepResults(sweeps, "cpu"))
    assert "| base model | 8.38 / 4.29 | 10.00 / 4.00 (1 of 2 seeds) |" in to_markdown(filled)


def test_cells_json_holds_every_seed_value(tmp_path):
    sweeps = _ablation_fixture(tmp_path)
    write_tables(sweeps, tmp_path / "out", "cpu", ["ablation"])
    data = json.loads((tmp_path / "out" / "cells.json").read_text())
    cells = {c["row"]: c for c in data["tables"]["ablation"]["cells"]}
    assert cells["base model"]["seeds"] == {"0": [10.0, 4.0], "1": [12.0, 4.0]}
    assert cells["base model"]["paper"] == "8.38 / 4.29" and cells["base model"]["missing"] is None
    assert cells["+ branched decoder"]["seeds"] is None
    assert "not run" in cells["+ branched decoder"]["missing"]
    assert data["tables"]["ablation"]["comparisons"][0]["comparison"] == (
        "+ feature map graph − base model")
