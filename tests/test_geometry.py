"""robustloc.geometry against scipy's Rotation on thousands of random rotations."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from robustloc.geometry import (
    ROTATION_NAMES,
    get_rotation_representation,
    matrix_to_quaternion,
    quaternion_exp,
    quaternion_log,
    quaternion_to_matrix,
    rotation_angle_deg,
    so3_exp,
    so3_log,
)

DTYPES = [torch.float32, torch.float64]
TOL = {torch.float32: 2e-5, torch.float64: 1e-10}


def _rotations(n: int = 3000, seed: int = 0) -> Rotation:
    """Uniform rotations plus angles near 0 and near 180 degrees, where formulas break."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(2 * n // 10, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    small = axes[: n // 10] * rng.uniform(1e-7, 1e-3, size=(n // 10, 1))
    near_pi = axes[n // 10:] * (np.pi - rng.uniform(1e-6, 1e-3, size=(n // 10, 1)))
    uniform = Rotation.random(n - 2 * (n // 10), random_state=seed)
    extremes = [Rotation.from_rotvec(small), Rotation.from_rotvec(near_pi)]
    return Rotation.concatenate([uniform, *extremes])


def _wxyz(rot: Rotation) -> np.ndarray:
    q = rot.as_quat()[:, [3, 0, 1, 2]]  # scipy is (x, y, z, w)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def _t(x: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(x, dtype=dtype)


@pytest.mark.parametrize("dtype", DTYPES)
def test_matrix_to_quaternion_matches_scipy(dtype):
    rot = _rotations()
    q = matrix_to_quaternion(_t(rot.as_matrix(), dtype))
    assert q.dtype == dtype and q.shape == (len(rot), 4)
    assert (q[:, 0] >= 0).all()
    assert torch.allclose(q.norm(dim=-1), torch.ones(len(rot), dtype=dtype), atol=TOL[dtype])
    # At w ~ 0 (180 degrees) q and -q are both on the hemisphere boundary: compare rotations.
    ref = _t(_wxyz(rot), dtype)
    dots = (q * ref).sum(-1).abs()
    assert torch.allclose(dots, torch.ones_like(dots), atol=10 * TOL[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
def test_quaternion_to_matrix_matches_scipy(dtype):
    rot = _rotations()
    R = quaternion_to_matrix(_t(_wxyz(rot), dtype))
    assert torch.allclose(R, _t(rot.as_matrix(), dtype), atol=TOL[dtype])
    # A non-unit input is normalised, not scaled into a non-rotation.
    assert torch.allclose(quaternion_to_matrix(3.0 * _t(_wxyz(rot), dtype)), R, atol=TOL[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
def test_quaternion_log_is_half_the_rotation_vector(dtype):
    rot = _rotations()
    v = quaternion_log(_t(_wxyz(rot), dtype))
    # log q = arccos(w) v/|v| = half of the axis-angle vector for w >= 0.
    assert torch.allclose(v, _t(rot.as_rotvec() / 2, dtype), atol=10 * TOL[dtype])
    assert torch.equal(quaternion_log(torch.tensor([1.0, 0, 0, 0], dtype=dtype)),
                       torch.zeros(3, dtype=dtype))


@pytest.mark.parametrize("dtype", DTYPES)
def test_quaternion_exp_inverts_log(dtype):
    q = _t(_wxyz(_rotations()), dtype)
    back = quaternion_exp(quaternion_log(q))
    assert torch.allclose(back.norm(dim=-1), torch.ones(len(q), dtype=dtype), atol=TOL[dtype])
    assert torch.allclose(rotation_angle_deg(back, q), torch.zeros(len(q), dtype=dtype),
                          atol=1e-3 if dtype == torch.float32 else 1e-8)
    assert torch.allclose(quaternion_exp(torch.zeros(3, dtype=dtype)),
                          torch.tensor([1.0, 0, 0, 0], dtype=dtype))


@pytest.mark.parametrize("dtype", DTYPES)
def test_so3_log_exp_match_scipy(dtype):
    rot = _rotations()
    R = _t(rot.as_matrix(), dtype)
    assert torch.allclose(so3_exp(_t(rot.as_rotvec(), dtype)), R, atol=TOL[dtype])
    w = so3_log(R)
    ref = rot.as_rotvec()
    # Near 180 degrees w and -w are the same rotation; compare through the matrix there.
    assert torch.allclose(so3_exp(w), R, atol=20 * TOL[dtype])
    safe = np.linalg.norm(ref, axis=1) < np.pi - 1e-2
    assert torch.allclose(w[safe], _t(ref[safe], dtype), atol=20 * TOL[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
def test_rotation_angle_matches_scipy_near_0_and_180(dtype):
    a = _rotations(seed=1)
    b = _rotations(seed=2)
    ref = np.degrees((a.inv() * b).magnitude())
    got = rotation_angle_deg(_t(_wxyz(a), dtype), _t(_wxyz(b), dtype))
    assert torch.allclose(got, _t(ref, dtype), atol=1e-3 if dtype == torch.float32 else 1e-8)
    # Tiny and near-180 relative rotations: the arccos form would lose these digits.
    base = Rotation.random(500, random_state=3)
    for angle in (1e-6, 1e-3, 179.999, 180.0 - 1e-6):
        axis = np.random.default_rng(4).normal(size=(500, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        other = base * Rotation.from_rotvec(axis * np.radians(angle))
        got = rotation_angle_deg(_t(_wxyz(base), torch.float64), _t(_wxyz(other), torch.float64))
        assert np.allclose(got.numpy(), angle, rtol=1e-6, atol=1e-9), angle


def test_rotation_angle_ignores_quaternion_sign():
    q = _t(_wxyz(_rotations(200)), torch.float64)
    assert torch.allclose(rotation_angle_deg(q, -q), torch.zeros(200, dtype=torch.float64),
                          atol=1e-9)


@pytest.mark.parametrize("name", ROTATION_NAMES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_representation_round_trip(name, dtype):
    rep = get_rotation_representation(name)
    rot = _rotations(1000)
    R = _t(rot.as_matrix(), dtype).reshape(10, 100, 3, 3)  # any leading batch shape
    x = rep.encode(R)
    assert rep.name == name and x.shape == (10, 100, rep.dim)
    q = rep.decode(x)
    assert q.shape == (10, 100, 4) and (q[..., 0] >= 0).all()
    err = rotation_angle_deg(q, _t(_wxyz(rot), dtype).reshape(10, 100, 4))
    assert err.max() < (5e-2 if dtype == torch.float32 else 1e-6)


def test_representation_dims_and_unknown_name():
    assert {n: get_rotation_representation(n).dim for n in ROTATION_NAMES} == {
        "logq": 3, "quat": 4, "matrix": 9, "lie": 3}
    with pytest.raises(ValueError, match="logq, quat, matrix, lie"):
        get_rotation_representation("euler")


def test_decode_projects_noisy_outputs_onto_rotations():
    rot = _rotations(300)
    R = _t(rot.as_matrix(), torch.float64)
    noisy = R.flatten(-2) + 1e-3 * torch.randn(300, 9, dtype=torch.float64)
    q = get_rotation_representation("matrix").decode(noisy)
    assert torch.allclose(q.norm(dim=-1), torch.ones(300, dtype=torch.float64))
    assert rotation_angle_deg(q, _t(_wxyz(rot), torch.float64)).max() < 0.5
    # A 4-vector of any scale and sign decodes to the unit quaternion on w >= 0.
    q4 = get_rotation_representation("quat").decode(-2.5 * _t(_wxyz(rot), torch.float64))
    assert torch.allclose(q4, _t(_wxyz(rot), torch.float64), atol=1e-12)
    with pytest.raises(ValueError, match="last dimension of 9"):
        get_rotation_representation("matrix").decode(torch.zeros(2, 4))


@pytest.mark.parametrize("name", ROTATION_NAMES)
def test_decode_gradients(name):
    rep = get_rotation_representation(name)
    R = _t(_rotations(6, seed=5).as_matrix(), torch.float64)
    x = (rep.encode(R) + 0.01).requires_grad_(True)
    assert torch.autograd.gradcheck(rep.decode, (x,), eps=1e-6, atol=1e-5)


def test_conversion_gradients():
    rot = _rotations(6, seed=6)
    q = _t(_wxyz(rot), torch.float64).requires_grad_(True)
    v = _t(rot.as_rotvec() / 3, torch.float64).requires_grad_(True)
    R = _t(rot.as_matrix(), torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(quaternion_log, (q,))
    assert torch.autograd.gradcheck(quaternion_exp, (v,))
    assert torch.autograd.gradcheck(quaternion_to_matrix, (q,))
    assert torch.autograd.gradcheck(so3_exp, (v,))
    assert torch.autograd.gradcheck(matrix_to_quaternion, (R,))
    q2 = _t(_wxyz(_rotations(6, seed=7)), torch.float64)
    assert torch.autograd.gradcheck(lambda a: rotation_angle_deg(a, q2), (q,))
