"""Validation carving: interleaved blocks with guard gaps (the default) and the tail."""

from __future__ import annotations

import numpy as np
import pytest

from robustloc.data.datamodule import PoseDataModule
from robustloc.data.splits import carve_validation

pytestmark = pytest.mark.usefixtures("one_thread")


def _frames(ranges) -> set[int]:
    return {f for r in ranges for f in r}


@pytest.mark.parametrize(("length", "fraction", "block", "guard"),
                         [(300, 0.1, 10, 21), (1000, 0.1, 50, 41), (24, 0.1, 50, 3),
                          (160, 0.2, 8, 5), (97, 0.3, 7, 0)])
def test_interleaved_blocks_are_apart_from_training_by_the_guard(length, fraction, block, guard):
    train, val = carve_validation(length, fraction, "interleaved", block, guard)
    fit, held = _frames(train), _frames(val)
    assert len(held) == max(1, round(length * fraction))
    assert not fit & held and fit | held <= set(range(length))
    # Every training frame is more than `guard` frames from every validation frame.
    gaps = np.abs(np.subtract.outer(sorted(fit), sorted(held)))
    assert gaps.min() > guard
    # The blocks are spread over the sequence, not at its end.
    if len(val) > 1:
        centres = [(r.start + r.stop) / 2 for r in val]
        assert min(centres) < length / 2 < max(centres)
    assert carve_validation(length, fraction, "interleaved", block, guard) == (train, val)


def test_tail_is_the_last_frames():
    assert carve_validation(100, 0.1, "tail") == ([range(0, 90)], [range(90, 100)])
    assert carve_validation(100, 0.0) == ([range(0, 100)], [])


def test_carving_that_leaves_no_training_frame_is_an_error_and_a_long_guard_shrinks():
    with pytest.raises(ValueError, match="no training frame"):
        carve_validation(10, 0.95, "tail")
    with pytest.warns(UserWarning, match="guard reduced from 4 to 2 frames"):
        train, val = carve_validation(10, 0.5, "interleaved", 5, guard=4)
    assert val == [range(4, 9)] or len(_frames(val)) == 5
    gaps = np.abs(np.subtract.outer(sorted(_frames(train)), sorted(_frames(val))))
    assert gaps.min() > 2
    with pytest.raises(ValueError, match="val_split"):
        carve_validation(10, 0.1, "middle")


def test_no_training_window_holds_a_validation_frame_and_each_is_one_windows_centre(tiny_root):
    dm = PoseDataModule(str(tiny_root), "synth_loop", ["train_a", "train_b"], ["test_a"],
                        n_frames=3, skip=2, image_size=32, batch_size=4, num_workers=0,
                        val_fraction=0.2, val_block=2, frame_store=False)
    dm.setup()
    val = {(dm.val_dataset.sequence_names[s], int(f))
           for i in range(len(dm.val_dataset))
           for s, frames in [dm.val_dataset.window(i)] for f in frames}
    centres = [(dm.val_dataset.sequence_names[s], int(frames[len(frames) // 2]))
               for s, frames in (dm.val_dataset.window(i) for i in range(len(dm.val_dataset)))]
    assert len(centres) == len(set(centres)) == 2 * round(24 * 0.2)
    assert set(centres) == val  # validation windows see validation frames only
    train = {(dm.train_dataset.sequence_names[s], int(f))
             for i in range(len(dm.train_dataset))
             for s, frames in [dm.train_dataset.window(i)] for f in frames}
    assert not train & val
    # ... and no training frame lies within one window span (5 frames) of a validation frame.
    for name, frame in val:
        assert not any((name, frame + d) in train for d in range(-dm.guard, dm.guard + 1))
    assert dm.guard == 5


def test_traversals_of_one_route_hold_out_different_stretches(tiny_root):
    """Two traversals of about the same length: with their blocks at the same fractions (the
    former default) the same stretch of road is missing from both; staggered phases keep every
    frame index in some traversal's training frames."""
    def training(phase: float) -> set[int]:
        fit, _ = carve_validation(24, 0.25, "interleaved", 3, 1, phase=phase)
        return {f for r in fit for f in r}

    aligned = training(0.5) | training(0.5)
    assert aligned != set(range(24))
    assert training(0.25) | training(0.75) == set(range(24))
    dm = PoseDataModule(str(tiny_root), "synth_loop", ["train_a", "train_b"], ["test_a"],
                        n_frames=3, skip=1, image_size=32, batch_size=4, num_workers=0,
                        val_fraction=0.25, val_block=3, frame_store=False)
    dm.setup()
    held = {}
    for i in range(len(dm.val_dataset)):
        s, frames = dm.val_dataset.window(i)
        held.setdefault(dm.val_dataset.sequence_names[s], set()).add(int(frames[1]))
    assert held["train_a"] and held["train_b"] and not held["train_a"] & held["train_b"]
    with pytest.raises(ValueError, match="validation phase"):
        carve_validation(24, 0.25, phase=1.0)
