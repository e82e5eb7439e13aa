"""Rotations: unit quaternions, the paper's log-quaternion, rotation matrices and so(3).

Conventions, shared by the whole project:

- Quaternions are ``(w, x, y, z)``, unit, on the hemisphere ``w >= 0``.
- ``log q = arccos(w) * v / |v|`` (half the axis-angle vector; 0 where ``v = 0``), as in the
  paper. ``quaternion_exp`` is its inverse.
- ``so3_log`` / ``so3_exp`` are the axis-angle vector (angle times unit axis) of a rotation
  matrix and back.

Every function takes tensors with any leading batch shape ``(...)``, float32 or float64, and
is differentiable where the maths is. The conversions themselves are kornia's; this module
fixes the hemisphere and the names the rest of the project uses.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from kornia.geometry import conversions as kc

__all__ = [
    "ROTATION_NAMES",
    "RotationRepresentation",
    "get_rotation_representation",
    "matrix_to_quaternion",
    "quaternion_exp",
    "quaternion_log",
    "quaternion_to_matrix",
    "rotation_angle_deg",
    "so3_exp",
    "so3_log",
]

ROTATION_NAMES = ("logq", "quat", "matrix", "lie")


def _canonical(q: torch.Tensor) -> torch.Tensor:
    """Put quaternions ``(..., 4)`` on the ``w >= 0`` hemisphere (q and -q: one rotation)."""
    sign = torch.where(q[..., :1] < 0, -1.0, 1.0).to(q.dtype)
    return q * sign


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` to unit quaternions ``(..., 4)`` (w, x, y, z), w >= 0."""
    q = kc.rotation_matrix_to_quaternion(R)
    return _canonical(kc.normalize_quaternion(q))


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Quaternions ``(..., 4)`` ``(w, x, y, z)`` to rotation matrices ``(..., 3, 3)``.

    The input is normalised first, so any non-zero 4-vector gives a rotation.
    """
    return kc.quaternion_to_rotation_matrix(kc.normalize_quaternion(q))


def quaternion_log(q: torch.Tensor) -> torch.Tensor:
    """The paper's log quaternion ``(..., 3)``: ``arccos(w) v / |v|``, 0 where ``v = 0``.

    ``q`` ``(..., 4)`` is moved to ``w >= 0`` first, so the result has norm at most pi/2
    (half the rotation angle).
    """
    return kc.quaternion_exp_to_log(_canonical(kc.normalize_quaternion(q)))


def quaternion_exp(v: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`quaternion_log`: ``(cos|v|, sin|v| v/|v|)`` ``(..., 4)``, unit.

    Returned on the ``w >= 0`` hemisphere; for ``|v| <= pi/2`` that is exactly the inverse.
    """
    return _canonical(kc.quaternion_log_to_exp(v))


def so3_log(R: torch.Tensor) -> torch.Tensor:
    """Axis-angle vector ``(..., 3)`` of rotation matrices ``(..., 3, 3)``; angle in [0, pi]."""
    return kc.quaternion_to_axis_angle(matrix_to_quaternion(R))


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` of axis-angle vectors ``(..., 3)`` (Rodrigues)."""
    return kc.axis_angle_to_rotation_matrix(w)


def rotation_angle_deg(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Geodesic angle ``2 arccos |<q1, q2>|`` in degrees between unit quaternions ``(..., 4)``.

    Computed as ``4 atan2(|a - b|, |a + b|)`` with ``b`` flipped onto ``a``'s side, which equals
    the arccos form for unit inputs but keeps full precision near 0 and 180 degrees, where
    arccos of a rounded dot product loses half the digits.
    """
    a = kc.normalize_quaternion(q1)
    b = kc.normalize_quaternion(q2)
    sign = torch.where((a * b).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(b.dtype)
    b = b * sign
    half = torch.atan2(torch.linalg.vector_norm(a - b, dim=-1),
                       torch.linalg.vector_norm(a + b, dim=-1))
    return half * (4.0 * 180.0 / math.pi)


def _project_to_so3(m: torch.Tensor) -> torch.Tensor:
    """Nearest rotation (Frobenius norm) to matrices ``(..., 3, 3)``: SVD with det fixed to +1."""
    u, _, vh = torch.linalg.svd(m)
    det = torch.linalg.det(u @ vh)
    ones = torch.ones_like(det)
    d = torch.stack([ones, ones, det], dim=-1)
    return u @ torch.diag_embed(d) @ vh


def _quat_decode(x: torch.Tensor) -> torch.Tensor:
    return _canonical(kc.normalize_quaternion(x))


def _matrix_decode(x: torch.Tensor) -> torch.Tensor:
    return matrix_to_quaternion(_project_to_so3(x.unflatten(-1, (3, 3))))


def _lie_decode(x: torch.Tensor) -> torch.Tensor:
    return _canonical(kc.axis_angle_to_quaternion(x))


@dataclass(frozen=True)
class RotationRepresentation:
    """How a rotation is regressed: ``dim`` numbers per rotation.

    ``encode(R (..., 3, 3)) -> (..., dim)`` gives the regression target; ``decode(x (..., dim))
    -> (..., 4)`` gives the unit quaternion (w >= 0) of a network output. The relative-pose
    term of the loss compares differences of encodings, as the paper does (p_i' - p_i).
    """

    name: str
    dim: int
    _encode: Callable[[torch.Tensor], torch.Tensor]
    _decode: Callable[[torch.Tensor], torch.Tensor]

    def encode(self, R: torch.Tensor) -> torch.Tensor:
        return self._encode(R)

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.dim:
            raise ValueError(
                f"rotation '{self.name}' expects a last dimension of {self.dim}, "
                f"got {tuple(x.shape)}"
            )
        return self._decode(x)


_REPRESENTATIONS = {
    "logq": RotationRepresentation(
        "logq", 3, lambda R: quaternion_log(matrix_to_quaternion(R)), quaternion_exp
    ),
    "quat": RotationRepresentation("quat", 4, matrix_to_quaternion, _quat_decode),
    "matrix": RotationRepresentation("matrix", 9, lambda R: R.flatten(-2), _matrix_decode),
    "lie": RotationRepresentation("lie", 3, so3_log, _lie_decode),
}


def get_rotation_representation(name: str) -> RotationRepresentation:
    """The representation called ``name``: one of ``logq``, ``quat``, ``matrix``, ``lie``."""
    try:
        return _REPRESENTATIONS[name]
    except KeyError:
        raise ValueError(
            f"unknown rotation representation {name!r}; expected one of {', '.join(ROTATION_NAMES)}"
        ) from None
