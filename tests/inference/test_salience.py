"""Salience: a toy network's map lies where its output looks, the class shares match a
hand-computed case, and robustloc-salience writes overlays and the class table."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from robustloc.data.synthetic.labels import CLASSES
from robustloc.inference.salience import (
    class_shares,
    input_gradient_salience,
    labels_to_input,
    overlay,
)

pytestmark = pytest.mark.usefixtures("one_thread")


class _Region(nn.Module):
    """Pose = a fixed nonlinear function of the mean colours of rows 4:10, columns 2:7 of each
    frame: nothing outside that region, and no other frame, changes a frame's output."""

    output_level = "L"

    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(3, 7)

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        region = images[..., 4:10, 2:7].mean((-1, -2))  # (B, N, 3)
        return {"L": torch.tanh(self.linear(region)) + region.pow(2).sum(-1, keepdim=True)}


def test_salience_mass_lies_in_the_region_the_output_depends_on():
    torch.manual_seed(0)
    model = _Region().eval()
    windows = torch.randn(2, 3, 3, 16, 12)
    maps = input_gradient_salience(model, windows)
    assert maps.shape == (2, 16, 12) and (maps >= 0).all()
    inside = maps[:, 4:10, 2:7].sum((-1, -2)) / maps.sum((-1, -2))
    torch.testing.assert_close(inside, torch.ones(2), rtol=0, atol=1e-6)
    assert (maps[:, 4:10, 2:7] > 0).float().mean() > 0.9
    with pytest.raises(ValueError, match="eval mode"):
        input_gradient_salience(model.train(), windows)


def test_class_shares_match_a_hand_computed_case():
    labels = np.array([[[0, 1], [1, 2]], [[0, 0], [0, 0]]])
    salience = np.array([[[1.0, 1.0], [2.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]])
    shares = class_shares(salience, labels, {"a": 0, "b": 1})
    # Frame 1 normalised: a .25, b .75, other 0; frame 2 has no salience: uniform, all a.
    assert shares["a"] == pytest.approx({"pixels": 5 / 8, "salience": (0.25 + 1) / 2})
    assert shares["b"] == pytest.approx({"pixels": 2 / 8, "salience": 0.75 / 2})
    assert shares["other"] == pytest.approx({"pixels": 1 / 8, "salience": 0.0})
    for column in ("pixels", "salience"):
        assert sum(s[column] for s in shares.values()) == pytest.approx(1.0)
    assert "other" not in class_shares(salience[1:], labels[1:], {"a": 0})


def test_labels_follow_the_evaluation_resize_and_crop():
    labels = np.arange(24, dtype=np.uint8).reshape(1, 4, 6)
    # Short side 4 -> 2 (scale 1/2): output pixel i samples input floor((i + 0.5) * 2) = 1, 3
    # (rows) and 1, 3, 5 (columns); the centre 2 x 2 crop of 2 x 3 starts at column 0.
    np.testing.assert_array_equal(labels_to_input(labels, 2), labels[:, [1, 3]][:, :, [1, 3]])


def test_overlay_puts_the_frame_beside_its_heat_map():
    image = np.full((8, 6, 3), 100, np.uint8)
    salience = np.zeros((8, 6))
    salience[2, 3] = 1.0
    out = overlay(image, salience)
    assert out.shape == (8, 12, 3)
    np.testing.assert_array_equal(out[:, :6], image)
    assert out[2, 9].sum() > out[0, 6].sum()


def test_salience_command_on_a_synthetic_scene(tiny_run, tiny_synthetic, tmp_path):
    from robustloc.inference.salience_cli import main

    assert main(["--checkpoint", str(tiny_run / "checkpoints" / "last.ckpt"),
                 "--root", str(tiny_synthetic), "--scene", "synth_loop",
                 "--sequences", "test_a", "--frames", "3", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "salience.json").read_text())
    assert record["method"].startswith("gradient x input")
    assert len(record["frames"]) == 3
    assert len(list((tmp_path / tiny_run.name).glob("test_a_*.png"))) == 3
    shares = record["class_shares"][tiny_run.name]
    assert set(shares) <= set(CLASSES)
    for column in ("pixels", "salience"):
        assert sum(s[column] for s in shares.values()) == pytest.approx(1.0)
    assert "| road |" in (tmp_path / "salience.md").read_text()
