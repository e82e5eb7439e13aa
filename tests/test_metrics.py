"""PoseErrors against evo's APE on a real RobotCar trajectory and a perturbed copy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from evo.core import metrics
from evo.core.trajectory import PoseTrajectory3D
from scipy.spatial.transform import Rotation

from robustloc.data.poses import read_pose_file
from robustloc.geometry import matrix_to_quaternion
from robustloc.metrics import PoseErrors


def _perturbed(poses: np.ndarray, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = poses.copy()
    out[:, :3, 3] += rng.normal(scale=2.0, size=(len(poses), 3))
    noise = Rotation.from_rotvec(rng.normal(scale=0.05, size=(len(poses), 3))).as_matrix()
    out[:, :3, :3] = poses[:, :3, :3] @ noise
    return out


def _evo(poses_ref: np.ndarray, poses_est: np.ndarray, relation) -> dict:
    stamps = np.arange(len(poses_ref), dtype=float)
    ref = PoseTrajectory3D(poses_se3=list(poses_ref), timestamps=stamps)
    est = PoseTrajectory3D(poses_se3=list(poses_est), timestamps=stamps)
    ape = metrics.APE(relation)
    ape.process_data((ref, est))
    return ape.get_all_statistics()


def test_pose_errors_match_evo(robotcar_poses_dir):
    gt = read_pose_file(robotcar_poses_dir / "2014-06-23-15-36-04_tR.txt")[::5]
    est = _perturbed(gt)
    metric = PoseErrors()
    gt_t, est_t = torch.from_numpy(gt), torch.from_numpy(est)
    # Two updates with different batch shapes: the states concatenate.
    half = len(gt) // 2
    for sl in (slice(0, half), slice(half, None)):
        metric.update(est_t[sl, :3, 3], matrix_to_quaternion(est_t[sl, :3, :3]),
                      gt_t[sl, :3, 3], matrix_to_quaternion(gt_t[sl, :3, :3]))
    got = {k: v.item() for k, v in metric.compute().items()}
    trans = _evo(gt, est, metrics.PoseRelation.translation_part)
    rot = _evo(gt, est, metrics.PoseRelation.rotation_angle_deg)
    assert got["t_mean"] == pytest.approx(trans["mean"], abs=1e-6)
    assert got["t_median"] == pytest.approx(trans["median"], abs=1e-6)
    assert got["r_mean"] == pytest.approx(rot["mean"], abs=1e-6)
    assert got["r_median"] == pytest.approx(rot["median"], abs=1e-6)


def test_pose_errors_hand_case_and_reset():
    metric = PoseErrors()
    ident = torch.tensor([[1.0, 0, 0, 0]] * 3)
    half_turn_z = torch.tensor([[0.0, 0, 0, 1]])
    pred_q = torch.cat([ident[:2], half_turn_z])
    pred_t = torch.tensor([[3.0, 4, 0], [0, 0, 1], [0, 0, 0]])
    metric.update(pred_t, pred_q, torch.zeros(3, 3), ident)
    out = metric.compute()
    assert out["t_mean"].item() == pytest.approx(2.0)
    assert out["t_median"].item() == pytest.approx(1.0)
    assert out["r_mean"].item() == pytest.approx(60.0)
    assert out["r_median"].item() == pytest.approx(0.0, abs=1e-9)
    metric.reset()
    with pytest.raises(RuntimeError):
        metric.compute()
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        metric.update(torch.zeros(2, 2), ident[:2], torch.zeros(2, 2), ident[:2])
