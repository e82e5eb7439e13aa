"""robustloc-robustness: clean = the ordinary test, corrupted frames as written offline, the
ImageNet-C mCE against hand-computed values, and the command's files and exit status."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from torch import nn

from robustloc.data.images import read_png
from robustloc.data.prepare.perturb import frame_seed, perturb_image
from robustloc.inference.checkpoint import build_test_dataset, load_checkpoint
from robustloc.inference.robustness import (
    Corruption,
    corruption_errors,
    markdown_table,
    model_outputs,
)
from robustloc.inference.robustness_cli import main
from tests.helpers import stderr_lines

pytestmark = pytest.mark.usefixtures("one_thread")


def _errors(t: float, r: float) -> dict:
    return {"t_mean": t, "t_median": t, "r_mean": r, "r_median": r}


def _result(clean: float, cells: dict[str, list[float]]) -> dict:
    return {"clean": _errors(clean, 10 * clean),
            "corruptions": {k: {str(s + 1): _errors(e, 10 * e) for s, e in enumerate(v)}
                            for k, v in cells.items()}}


def test_mce_matches_hand_computed_values():
    model = _result(1.0, {"fog": [2.0, 4.0], "noise": [1.5, 2.5]})
    reference = _result(2.0, {"fog": [4.0, 6.0], "noise": [3.0, 5.0]})
    got = corruption_errors(model, reference, "t_median")
    # CE = sum_s E / sum_s E_ref: fog 6 / 10, noise 4 / 8.
    assert got["ce"] == pytest.approx({"fog": 0.6, "noise": 0.5})
    assert got["mce"] == pytest.approx(0.55)
    # relative CE = sum_s (E - E_clean) / sum_s (E_ref - E_ref_clean): fog (1 + 3) / (2 + 4),
    # noise (0.5 + 1.5) / (1 + 3).
    assert got["relative_ce"] == pytest.approx({"fog": 4 / 6, "noise": 0.5})
    assert got["relative_mce"] == pytest.approx((4 / 6 + 0.5) / 2)
    # Rotation errors are 10x the translation ones here: the same ratios.
    assert corruption_errors(model, reference, "r_median")["mce"] == pytest.approx(0.55)
    # Against itself: 100 %; a reference that loses nothing leaves the relative CE undefined.
    assert corruption_errors(model, model)["mce"] == pytest.approx(1.0)
    flat = _result(2.0, {"fog": [2.0, 2.0], "noise": [3.0, 5.0]})
    against_flat = corruption_errors(model, flat)
    assert math.isnan(against_flat["relative_ce"]["fog"])
    assert against_flat["relative_undefined"] == ["fog"]
    assert against_flat["relative_mce"] == pytest.approx(0.5)  # noise alone: 2 / 4
    with pytest.raises(ValueError, match="no fog at severities"):
        corruption_errors(model, _result(1.0, {"fog": [1.0], "noise": [1.0, 1.0]}))


def test_markdown_table_has_a_row_per_corruption_and_a_column_per_severity():
    table = markdown_table({"m": _result(1.0, {"fog": [2.0, 4.0]})})
    lines = [line for line in table.splitlines() if line.startswith("|")]
    assert lines[0] == "| corruption | 0 | 1 | 2 |"
    assert lines[2] == "| fog | 1 / 10 | 2 / 20 | 4 / 40 |"


def test_on_the_fly_corruption_is_the_offline_perturbation(tiny_root):
    seq = tiny_root / "synth_loop" / "test_a"
    path = sorted((seq / "images").glob("*.png"))[3]
    stamp = int(path.stem)
    image = torch.from_numpy(read_png(path)).permute(2, 0, 1)
    for kind in ("fog", "rain"):
        online = Corruption(kind, 4, seed=2)("test_a", stamp, image).permute(1, 2, 0).numpy()
        offline = perturb_image(read_png(path), kind, 4, frame_seed(2, "test_a", stamp))
        np.testing.assert_array_equal(online, offline)
        assert not np.array_equal(online, read_png(path))


class _NoSplit(nn.Module):
    """A network without trunk/head: evaluated window by window."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model
        self.rotation = model.rotation

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.model(images)


def test_networks_without_the_split_are_evaluated_window_by_window(tiny_run):
    loaded = load_checkpoint(tiny_run / "checkpoints" / "last.ckpt")
    dataset, described = build_test_dataset(loaded)
    assert described["frames"] == len(dataset) == 48
    fog = Corruption("fog", 3)
    shared = model_outputs(loaded.model, dataset, fog, frame_batch=16)
    windowed = model_outputs(_NoSplit(loaded.model).eval(), dataset, fog, window_batch=16)
    torch.testing.assert_close(windowed, shared, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(model_outputs(loaded.model, dataset, None), shared)


def test_clean_severity_reproduces_the_test_metrics(tiny_run, tmp_path, capsys):
    results = json.loads((tiny_run / "results.json").read_text())
    status = main(["--checkpoint", results["best_ckpt"], "--name", "best", "--corruptions",
                   "none", "--out", str(tmp_path), "--no-progress"])
    assert status == 0, capsys.readouterr().err[-2000:]
    record = json.loads((tmp_path / "best.json").read_text())
    test = results["test"]
    assert record["sequences"] == ["test_a", "test_b"] and record["frames"] == 48
    assert record["corruptions"] == {}
    # The same frames, windows and weights through the same shared trunk: equal to float32
    # rounding of the trunk batches (identical in practice).
    # (The test also reports the other threshold families' recall; the curves report the
    # data's family.)
    assert set(record["clean"]) <= set(test)
    assert record["clean"] == pytest.approx({k: test[k] for k in record["clean"]}, rel=1e-6,
                                            abs=1e-9)


def test_grid_tables_plots_and_mce_of_two_models(tiny_run, tmp_path, capsys):
    ckpt = str(tiny_run / "checkpoints" / "last.ckpt")
    status = main(["--checkpoint", ckpt, "--checkpoint", ckpt, "--name", "a", "--name", "b",
                   "--reference", ckpt, "--corruptions", "fog,jpeg", "--severities", "1", "5",
                   "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert status == 0, err[-2000:]
    assert "robustness: 100%" in err  # the progress bar over the grid
    a = json.loads((tmp_path / "a.json").read_text())
    b = json.loads((tmp_path / "b.json").read_text())
    assert set(a["corruptions"]) == {"fog", "jpeg"}
    assert set(a["corruptions"]["fog"]) == {"1", "5"}
    assert set(a["corruptions"]["fog"]["5"]) >= {"t_mean", "t_median", "r_mean", "r_median"}
    # Deterministic: the same checkpoint twice gives the same numbers; fog changes them.
    assert a["corruptions"] == b["corruptions"]
    assert a["corruptions"]["fog"]["5"] != a["clean"]
    assert a["mce"]["reference"] == "a"
    assert a["mce"]["t_median"]["mce"] == pytest.approx(1.0)
    assert "mCE 100.0%" in out
    table = (tmp_path / "robustness.md").read_text()
    assert "| fog |" in table and "mean corruption error" in table
    for metric in ("t_median", "r_median"):
        assert (tmp_path / f"robustness_{metric}.png").stat().st_size > 1000


@pytest.mark.parametrize(("args", "message"), [
    (["--corruptions", "hail"], "corruption kind"),
    (["--severities", "7"], "--severities"),
    (["--name", "a", "--name", "b"], "--name: give one per --checkpoint"),
    (["--scene", "nowhere"], "prepared sequence folder not found"),
])
def test_bad_input_is_one_line_and_exit_status_2(tiny_run, tmp_path, capsys, args, message):
    status = main(["--checkpoint", str(tiny_run / "checkpoints" / "last.ckpt"), *args,
                   "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert status == 2
    assert message in err and len(err.strip().splitlines()) == 1


def test_missing_checkpoint_from_the_console(tmp_path, capfd, caplog):
    assert main(["--checkpoint", str(tmp_path / "none.ckpt"), "--out", str(tmp_path)]) == 2
    assert stderr_lines(capfd, caplog) == [f"robustloc-robustness: {tmp_path / 'none.ckpt'}: "
                                           "checkpoint not found"]


def _seed_record(name: str, clean: float, cells: dict, reference: dict | None) -> dict:
    record = {"name": name, **_result(clean, cells)}
    if reference is not None:
        record["mce"] = {"reference": "ref", **{m: corruption_errors(record, reference, m)
                                                for m in ("t_median", "r_median")}}
    return record


def _seed_folders(tmp_path) -> list[str]:
    """Two seeds of a network 'a' and of the reference 'ref' (hand-computed mCE below)."""
    folders = []
    for seed, (a_cells, ref_cells) in enumerate([([2.0, 4.0], [4.0, 6.0]),
                                                 ([3.0, 5.0], [4.0, 4.0])]):
        ref = _result(2.0, {"fog": ref_cells})
        folder = tmp_path / f"seed{seed}"
        folder.mkdir()
        for name, record in (("a", _seed_record("a", 1.0 + seed, {"fog": a_cells}, ref)),
                             ("ref", _seed_record("ref", 2.0, {"fog": ref_cells}, ref))):
            (folder / f"{name}.json").write_text(json.dumps(record))
        (folder / "notes.json").write_text(json.dumps({"not": "a result"}))
        folders.append(str(folder))
    return folders


def test_seeds_are_combined_into_mean_std_cells_and_mce_over_seeds(tmp_path, capsys):
    folders = _seed_folders(tmp_path)
    out = tmp_path / "combined"
    assert main(["--combine", *folders, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    table = (out / "robustness.md").read_text()
    # Clean t 1 and 2: 1.5 ± 0.71; fog severity 1: 2 and 3: 2.5 ± 0.71 (rotation 10x).
    assert "### a (2 seeds: mean ± std)" in table
    assert "| fog | 1.5 ± 0.71 / 15 ± 7.1 | 2.5 ± 0.71 / 25 ± 7.1 | 4.5 ± 0.71 / 45 ± 7.1 |" \
        in table
    # mCE per seed: 6 / 10 = 60 % and 8 / 8 = 100 %: 80.0 ± 28.3 %; relative: (1 + 3) / (2 + 4)
    # = 66.7 % and (1 + 3) / (2 + 2) = 100 %: 83.3 ± 23.6 %.
    assert "| a | 2 | 80.0 ± 28.3 % | 83.3 ± 23.6 % | 80.0 ± 28.3 % | 83.3 ± 23.6 % |" in table
    assert "| ref | 2 | 100.0 ± 0.0 % |" in table
    seeds = json.loads((out / "seeds.json").read_text())
    assert seeds["networks"]["a"]["mce"]["t_median"]["mce"] == pytest.approx([0.6, 1.0])
    assert "a: 2 seeds; t_median: mCE 80.0 ± 28.3 %" in printed
    for metric in ("t_median", "r_median"):
        assert (out / f"robustness_{metric}.png").stat().st_size > 1000


def test_combine_refuses_folders_that_do_not_match_in_one_line(tmp_path, capsys):
    folders = _seed_folders(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["--combine", folders[0], str(empty), "--out", str(tmp_path / "o")]) == 2
    other = tmp_path / "seed2"
    other.mkdir()
    (other / "a.json").write_text(json.dumps(_seed_record("a", 1.0, {"snow": [1.0, 2.0]}, None)))
    (other / "ref.json").write_text(json.dumps(_seed_record("ref", 1.0, {"fog": [1.0]}, None)))
    assert main(["--combine", folders[0], str(other), "--out", str(tmp_path / "o")]) == 2
    assert main(["--combine", folders[0], "--checkpoint", "x.ckpt"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == (f"robustloc-robustness: --combine {empty}: no robustness result in it "
                      "(the <name>.json files that robustloc-robustness writes)")
    assert err[1].startswith("robustloc-robustness: a: its corruptions and severities")
    assert err[-1].endswith("--combine reads earlier results: give it without --checkpoint")
    assert not (tmp_path / "o" / "robustness.md").exists()
