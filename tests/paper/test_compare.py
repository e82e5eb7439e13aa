"""Mean ± std cells, paired differences over seeds and their corrections, against hand-computed
values and an independent integration of Student's t density."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from robustloc.paper import sweeps as sweeps_module
from robustloc.paper.compare import (
    EXPLORATORY,
    HIGHER,
    HOLDS,
    NOISE,
    ONE_SEED,
    PRIMARY,
    REVERSED,
    benjamini_hochberg,
    bootstrap_ci,
    correct,
    holm,
    learnt_nothing,
    paired,
    paper_numbers,
    t_quantile,
    t_test,
)
from robustloc.paper.published import TABLES
from robustloc.paper.render import MixedRuns, fill, to_markdown, write_tables
from robustloc.paper.sweeps import SweepResults, mean_std, trunk_weights
from tests.helpers import errors, write_run

ROW = {"0": (5.0, 2.0), "1": (6.0, 2.5), "2": (7.0, 1.5)}
REFERENCE = {"0": (8.0, 2.0), "1": (9.0, 2.0), "2": (10.5, 2.0)}


def _t_mass(q: float, df: int) -> float:
    """P(|T| <= q) for Student's t with ``df`` degrees of freedom, integrating its density
    (written out with math.gamma) with the trapezoid rule: independent of scipy.stats."""
    x = np.linspace(0.0, q, 400_001)
    c = math.gamma((df + 1) / 2) / (math.sqrt(df * math.pi) * math.gamma(df / 2))
    density = c * (1 + x**2 / df) ** (-(df + 1) / 2)
    return 2 * float(np.trapezoid(density, x))


@pytest.mark.parametrize("n_seeds", range(2, 31))
def test_t_quantile_leaves_five_percent_outside_for_2_to_30_seeds(n_seeds):
    q = t_quantile(n_seeds)
    assert _t_mass(q, n_seeds - 1) == pytest.approx(0.95, abs=1e-6)
    assert q > 1.96  # the normal quantile is too small at every seed count


def test_t_quantile_matches_the_printed_table():
    # Two-sided 95 % critical values of any statistics textbook (df = 1, 2, 10, 29).
    assert [round(t_quantile(n), 3) for n in (2, 3, 11, 30)] == [12.706, 4.303, 2.228, 2.045]


def test_thirteen_seeds_use_the_t_quantile_not_the_normal_one():
    # 13 differences whose t statistic is 2.05: beyond 1.96 but short of t(0.975, 12) = 2.179,
    # so the paired test must call it within noise (p = 0.063).
    spread = np.array([-1.0, 1.0] * 6 + [0.0])
    se = spread.std(ddof=1) / math.sqrt(13)
    diffs = -2.05 * se + spread
    row = {str(i): (float(d),) for i, d in enumerate(diffs)}
    reference = {str(i): (0.0,) for i in range(13)}
    (d,) = paired(row, reference, "1.0", "2.0")
    assert d.verdict == NOISE
    assert d.p == pytest.approx(0.0625, abs=5e-4)


def test_holm_and_benjamini_hochberg_by_hand():
    p = [0.01, 0.04, 0.03, 0.005]
    # Holm: sorted 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> 0.06
    # (non-decreasing).
    assert holm(p) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    # BH: p_(k) m / k = 0.02, 0.02, 0.04, 0.04, each the minimum of those above it.
    assert benjamini_hochberg(p) == pytest.approx([0.02, 0.04, 0.04, 0.02])
    assert holm([0.02, 0.5]) == pytest.approx([0.04, 0.5])
    assert benjamini_hochberg([0.02, 0.5]) == pytest.approx([0.04, 0.5])
    assert holm([0.6, 0.7]) == pytest.approx([1.0, 1.0])  # capped at 1


def test_correct_uses_holm_for_the_primary_family_and_bh_for_the_rest():
    tests = [paired({"0": (v,), "1": (v + 0.1,), "2": (v - 0.1,)},
                    {"0": (0.0,), "1": (0.0,), "2": (0.0,)}, "1", "2")[0]
             for v in (-1.0, -0.5, -0.2)]
    p = [t.p for t in tests]
    out = correct(tests, [True, True, False])
    assert [t.family for t in out] == [PRIMARY, PRIMARY, EXPLORATORY]
    assert [out[0].holm, out[1].holm] == pytest.approx(holm(p[:2])) and out[2].holm is None
    assert [t.bh for t in out] == pytest.approx(benjamini_hochberg(p))
    assert out[0].corrected == out[0].holm and out[2].corrected == out[2].bh


def test_t_test_and_bootstrap_interval():
    # Differences -3, -3, -3.5: t = (-19/6) / (sqrt(1/12) / sqrt(3)) = -19, df 2, where
    # P(|T| > t) = 1 - t / sqrt(2 + t^2) in closed form.
    diffs = [-3.0, -3.0, -3.5]
    assert t_test(diffs) == pytest.approx(1 - 19 / math.sqrt(2 + 19**2), rel=1e-9)
    low, high = bootstrap_ci(diffs)
    # A resampled mean lies within the range of the values; the seeded interval repeats.
    assert -3.5 <= low <= high <= -3.0 and bootstrap_ci(diffs) == (low, high)
    assert bootstrap_ci([1.0, 1.0, 1.0]) == (1.0, 1.0)


def test_paper_numbers_parse_cells_and_refuse_missing_ones():
    assert paper_numbers("4.68 / 2.67") == (4.68, 2.67)
    assert paper_numbers("2.04") == (2.04,)
    assert paper_numbers("-") is None and paper_numbers("") is None


def test_paired_difference_by_hand():
    t, r = paired(ROW, REFERENCE, "4.68 / 2.67", "8.74 / 4.63")
    # t: differences -3, -3, -3.5: mean -19/6, sample std sqrt(1/12), p 0.0028 < 0.05, and the
    # paper's RobustLoc is lower too.
    assert t.n == 3 and t.mean == pytest.approx(-19 / 6)
    assert t.std == pytest.approx(math.sqrt(1 / 12))
    assert t.verdict == HOLDS and t.text().startswith("-3.17 ± 0.29 [")
    assert t.text().endswith("p 0.003 (holds)")
    # r: differences 0, +0.5, -0.5: mean 0.
    assert r.mean == pytest.approx(0.0) and r.std == pytest.approx(0.5) and r.verdict == NOISE


def test_verdicts_reversed_no_paper_number_and_one_seed():
    t, _ = paired(ROW, REFERENCE, "9.00 / 1.00", "8.00 / 2.00")  # the paper has it the other way
    assert t.verdict == REVERSED
    t, _ = paired(REFERENCE, ROW, "-", "8.00 / 2.00")  # no paper number: the row is higher
    assert t.verdict == HIGHER
    (t, _), = [paired({"0": ROW["0"], "5": (1.0, 1.0)}, REFERENCE, "1 / 1", "2 / 2")]
    assert (t.n, t.verdict, t.text()) == (1, ONE_SEED, "-3.00 (one seed)")
    assert paired({"7": (1.0, 1.0)}, REFERENCE, "1 / 1", "2 / 2") == []


def test_a_large_but_noisy_difference_is_within_noise():
    # Differences -4, 0.5, 0.5: mean -1, std 2.6, p 0.58.
    (d,) = paired({"0": (-4.0,), "1": (0.5,), "2": (0.5,)}, {s: (0.0,) for s in "012"}, "1", "2")
    assert d.verdict == NOISE


def test_learnt_nothing_is_judged_against_the_constant():
    constant = errors(60.0, 20.0, 58.0, 14.0)
    assert learnt_nothing(errors(5.0, 3.0, 4.0, 2.0), constant) is False
    assert learnt_nothing(errors(59.0, 3.0, 29.0, 2.0), constant) is True  # 29 >= 0.5 x 58
    assert learnt_nothing({"t_mean": 31.0}, {"t_mean": 60.0}) is True  # mean where no median
    assert learnt_nothing(None, constant) is None and learnt_nothing({"t_mean": 1.0}, {}) is None


def test_mean_std_is_the_sample_standard_deviation():
    assert mean_std([1.0, 2.0, 3.0]) == "2.00 ± 1.00"
    assert mean_std([4.5]) == "4.50"


#: The cpu scale's base-model cell: the run of Table 3's control, in the perturbed sweep.
CPU_BASE = {"data": "synth_loop", "ablation": "base"}


def _ablation_fixture(tmp_path):
    sweeps = tmp_path / "cpu"
    base = {"0": 10.0, "1": 12.0}
    feature = {"0": 8.0, "1": 9.0}
    for seed in "01":
        write_run(sweeps, "perturbed", {**CPU_BASE, "seed": seed}, scale="cpu",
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
    assert "| base model | 8.38 / 4.29 | 11.00 ± 1.41 / 4.00 ± 0.00 (2 of 5 seeds) |" in md
    assert "| + feature map graph | 7.01 / 3.86 | 8.50 ± 0.71 / 3.50 ± 0.71 (2 of 5 seeds) |" \
        in md
    # Paired: t -2, -3 -> -2.50 ± 0.71, t = -5, df 1: p = 1 - 2 atan(5) / pi = 0.126, within
    # noise; r -1, 0 -> -0.50 ± 0.71, t = -1: p 0.5. Exploratory tests (the declared primary
    # family is full - base, not run here): BH over the two, 0.126 x 2 / 1 and 0.5.
    p_t = 1 - 2 * math.atan(5) / math.pi
    assert ("| + feature map graph − base model | -2.50 ± 0.71 [-3.00, -2.00] "
            f"p {p_t:.3f} BH {min(2 * p_t, 0.5):.3f} (within noise) / -0.50 ± 0.71 "
            "[-1.00, +0.00] p 0.500 BH 0.500 (within noise) |") in md
    assert "CPU evidence scale, not a reproduction" in md


def test_a_missing_seed_is_said_in_the_cell(tmp_path):
    sweeps = tmp_path / "cpu"
    write_run(sweeps, "perturbed", {**CPU_BASE, "seed": "0"}, scale="cpu",
              test=errors(10.0, 4.0))
    filled = fill(TABLES["ablation"], SweepResults(sweeps, "cpu"))
    assert "| base model | 8.38 / 4.29 | 10.00 / 4.00 (1 of 5 seeds) |" in to_markdown(filled)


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


def _host(cpu: str = "Intel(R) Xeon(R) Processor", threads: int = 1) -> dict:
    return {"host": {"cpu": cpu, "cores": 2, "torch_threads": threads, "gpu": None}}


@pytest.mark.parametrize("second", [_host(threads=2), _host(cpu="AMD EPYC")],
                         ids=["thread count", "CPU model"])
def test_a_cell_from_two_hosts_is_refused_in_one_line(tmp_path, second):
    sweeps = tmp_path / "cpu"
    for seed, host in (("0", _host()), ("1", second)):
        write_run(sweeps, "perturbed", {**CPU_BASE, "seed": seed}, scale="cpu",
                  test=errors(10.0, 4.0), extra=host)
    with pytest.raises(MixedRuns) as info:
        write_tables(sweeps, tmp_path / "out", "cpu", ["ablation"])
    message = str(info.value)
    assert "\n" not in message and "'base model'" in message and "seeds 0" in message
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_a_table_from_two_hosts_is_refused_unless_allowed_and_then_says_so(tmp_path):
    sweeps = tmp_path / "cpu"
    for seed in "01":
        write_run(sweeps, "perturbed", {**CPU_BASE, "seed": seed}, scale="cpu",
                  test=errors(10.0, 4.0), extra=_host(threads=2))
        write_run(sweeps, "ablation", {"ablation": "plus_feature_graph", "seed": seed},
                  scale="cpu", test=errors(8.0, 3.0), extra=_host(threads=1))
    with pytest.raises(MixedRuns, match="table ablation: runs from different hosts"):
        fill(TABLES["ablation"], SweepResults(sweeps, "cpu"))
    md = to_markdown(fill(TABLES["ablation"], SweepResults(sweeps, "cpu"),
                          allow_mixed_hosts=True))
    assert ("Mixed hosts (written with --allow-mixed-hosts)" in md
            and "Intel(R) Xeon(R) Processor, 2 torch threads: base model" in md
            and "Intel(R) Xeon(R) Processor, 1 torch thread: + feature map graph" in md)


def test_the_trunk_is_part_of_a_cells_key(tmp_path):
    # Seed 0 of the base row twice: from the scale's pretrained trunk and with trunk=scratch (an
    # override outside the sweep's keys). Each is its own cell; neither replaces the other.
    sweeps = tmp_path / "cpu"
    for weights, extra, t in (("synthetic", {}, 3.0), ("none", {"trunk": "scratch"}, 9.0)):
        run = write_run(sweeps, "perturbed", {**CPU_BASE, "seed": "0", **extra},
                        scale="cpu", test=errors(t, 4.0), mtime=2_000.0 if extra else 1_000.0)
        (run / ".hydra" / "config.yaml").write_text(f"model:\n  weights: {weights}\n")
    cell = TABLES["ablation"].sections[0].rows[0].ours[0]
    assert SweepResults(sweeps, "cpu").numbers(cell, "0")[0] == 3.0  # the sweep's own trunk
    assert SweepResults(sweeps, "cpu", trunk_weights("scratch")).numbers(cell, "0")[0] == 9.0
    missing = SweepResults(sweeps, "cpu", "imagenet").numbers(cell, "0")
    assert "model.weights=imagenet" in missing.reason
    md = to_markdown(fill(TABLES["ablation"], SweepResults(sweeps, "cpu", "none")))
    assert "Every trunk started from random weights (trunk=scratch)." in md


def test_a_cell_from_two_trunk_weights_is_refused(tmp_path, monkeypatch):
    # Where the sweep configs cannot be composed (no experiments/ folder), runs are not told
    # apart by their trunk, and a cell mixing two is refused.
    monkeypatch.setattr(sweeps_module, "_compose_choices", lambda sweep_id: None)
    sweeps = tmp_path / "cpu"
    for seed, weights in (("0", "none"), ("1", "imagenet")):
        run = write_run(sweeps, "perturbed", {**CPU_BASE, "seed": seed}, scale="cpu",
                        test=errors(10.0, 4.0))
        (run / ".hydra" / "config.yaml").write_text(f"model:\n  weights: {weights}\n")
    with pytest.raises(MixedRuns, match="different trunk weights .imagenet, none."):
        fill(TABLES["ablation"], SweepResults(sweeps, "cpu"))


def test_the_rate_of_runs_that_learnt_nothing_and_the_cell_without_them(tmp_path):
    sweeps = tmp_path / "cpu"
    constant = {"constant": {"all": errors(62.0, 21.0, 58.9, 14.7)}}
    # base: seed 0 learnt (t_median 3 m), seed 1 stayed near the constant (57 m >= 29.45 m).
    for seed, test in (("0", errors(10.0, 4.0, 3.0, 2.0)), ("1", errors(60.0, 6.0, 57.0, 3.0))):
        write_run(sweeps, "perturbed", {**CPU_BASE, "seed": seed}, scale="cpu", test=test,
                  extra={**constant, **_host()})
    for seed in "01":
        write_run(sweeps, "ablation", {"ablation": "plus_feature_graph", "seed": seed},
                  scale="cpu", test=errors(8.0, 3.0, 2.0, 1.0), extra=_host())
    filled = fill(TABLES["ablation"], SweepResults(sweeps, "cpu"))
    learnt = {label: (rate, texts) for label, rate, texts in filled.learnt}
    assert learnt["base model"] == ("1 of 2 runs", ["10.00 / 4.00 (1 of 5 seeds)"])
    # No constant recorded: not judged.
    assert learnt["+ feature map graph"][0] == ("not judged (2 runs without a recorded own test "
                                                "or constant)")
    md = to_markdown(filled)
    assert "| base model | 1 of 2 runs | 10.00 / 4.00 (1 of 5 seeds) |" in md
    assert "Every run of this table: Intel(R) Xeon(R) Processor, 1 torch thread." in md


def test_a_comparison_is_repeated_without_the_runs_that_learnt_nothing(tmp_path):
    sweeps = tmp_path / "cpu"
    constant = {"constant": {"all": errors(62.0, 21.0, 58.9, 14.7)}}
    # Seed 1 of the base row stayed at the constant; the other rows' runs all learnt.
    base = {"0": errors(10.0, 4.0, 3.0, 2.0), "1": errors(60.0, 6.0, 57.0, 3.0),
            "2": errors(11.0, 4.0, 3.0, 2.0)}
    for seed, test in base.items():
        write_run(sweeps, "perturbed", {**CPU_BASE, "seed": seed}, scale="cpu", test=test,
                  extra={**constant, **_host()})
        write_run(sweeps, "ablation", {"ablation": "plus_feature_graph", "seed": seed},
                  scale="cpu", test=errors(8.0, 3.0, 2.0, 1.0), extra={**constant, **_host()})
    filled = fill(TABLES["ablation"], SweepResults(sweeps, "cpu"))
    lines = dict(filled.comparisons)
    label = "+ feature map graph − base model"
    # With every seed: t_mean differences -2, -52, -3; without seed 1: -2, -3 (hand computed).
    assert lines[label][0].startswith("-19.00 ± 28.58")
    assert lines[f"{label}, runs that learnt something"][0].startswith("-2.50 ± 0.71")
    assert "/ -1.00 ± 0.00" in lines[f"{label}, runs that learnt something"][0]
    # Only a comparison that lost a run gets the second line.
    assert [k for k in lines if k.endswith(", runs that learnt something")] == [
        f"{label}, runs that learnt something"]


def test_tables_from_cells_json_are_the_tables_from_the_sweeps(tmp_path):
    from robustloc.paper.cells import RecordedCells

    sweeps = _ablation_fixture(tmp_path)
    first = write_tables(sweeps, tmp_path / "a", "cpu", ["ablation"])
    again = write_tables(RecordedCells(tmp_path / "a" / "cells.json"), tmp_path / "b", "cpu",
                         ["ablation"])
    assert to_markdown(again[0]) == to_markdown(first[0])
    assert (tmp_path / "a" / "cells.json").read_text() == (
        tmp_path / "b" / "cells.json").read_text()


def test_new_seeds_in_sweeps_join_the_seeds_a_cells_json_recorded(tmp_path):
    from robustloc.paper.cells import Chained, RecordedCells

    write_tables(SweepResults(_ablation_fixture(tmp_path / "old"), "cpu"), tmp_path / "a", "cpu",
                 ["ablation"])
    new = tmp_path / "new" / "cpu"
    # Seed 2 is new; seed 1 of the base model ran again with the same numbers.
    write_run(new, "perturbed", {**CPU_BASE, "seed": "2"}, scale="cpu", test=errors(14.0, 4.0))
    write_run(new, "perturbed", {**CPU_BASE, "seed": "1"}, scale="cpu", test=errors(12.0, 4.0))
    write_run(new, "ablation", {"ablation": "plus_feature_graph", "seed": "2"}, scale="cpu",
              test=errors(10.0, 5.0))
    chained = Chained([SweepResults(new, "cpu"), RecordedCells(tmp_path / "a" / "cells.json")])
    md = to_markdown(write_tables(chained, tmp_path / "b", "cpu", ["ablation"])[0])
    # base t 10, 12, 14 -> 12.00 ± 2.00; feature t 8, 9, 10 -> 9.00 ± 1.00, r 3, 4, 5.
    assert "| base model | 8.38 / 4.29 | 12.00 ± 2.00 / 4.00 ± 0.00 (3 of 5 seeds) |" in md
    assert "| + feature map graph | 7.01 / 3.86 | 9.00 ± 1.00 / 4.00 ± 1.00 (3 of 5 seeds) |" in md
    assert chained.reproduced == 1 and not any("another source" in n for n in chained.notes)
    cells = json.loads((tmp_path / "b" / "cells.json").read_text())
    base = next(c for c in cells["tables"]["ablation"]["cells"]
                if c["select"].get("ablation") == "base" and c["metric"] == "mean")
    assert sorted(base["seeds"]) == ["0", "1", "2"]


def test_tables_command_merges_sweeps_with_a_cells_json_and_says_what_reproduced(tmp_path,
                                                                                 capsys):
    from robustloc.paper.tables import main as tables_main

    write_tables(SweepResults(_ablation_fixture(tmp_path / "old"), "cpu"), tmp_path / "a", "cpu",
                 ["ablation"])
    new = tmp_path / "new" / "cpu"
    write_run(new, "perturbed", {**CPU_BASE, "seed": "1"}, scale="cpu", test=errors(12.0, 4.0))
    write_run(new, "perturbed", {**CPU_BASE, "seed": "0"}, scale="cpu", test=errors(9.0, 4.0))
    assert tables_main(["--sweeps", str(new), "--cells", str(tmp_path / "a" / "cells.json"),
                        "--out", str(tmp_path / "b"), "--scale", "cpu",
                        "--table", "ablation"]) == 0
    out = capsys.readouterr().out
    assert "Seeds in more than one source: 1 with the same numbers, 1 differing" in out
    assert ("  differs: perturbed ablation=base,data=synth_loop (mean), seed 0: 9 / 4 used, "
            "another source recorded 10 / 4") in out
    # The sweep's seed 0 (9) is used beside seed 1 (12): 10.50 ± 2.12.
    md = (tmp_path / "b" / "ablation.md").read_text()
    assert "| base model | 8.38 / 4.29 | 10.50 ± 2.12 / 4.00 ± 0.00 (2 of 5 seeds) |" in md
    cells = json.loads((tmp_path / "b" / "cells.json").read_text())
    assert any("9 / 4 used, another source recorded 10 / 4" in n for n in cells["notes"])
