"""The pinhole camera and the pose convention of the synthetic world.

Poses are camera-to-world 4x4 matrices in the *vehicle frame*, like the RobotCar pose files:
column 0 of R is the viewing direction (forward), column 1 points left, column 2 up. The world
is right-handed with z up. A point ``X`` (world) is seen at

    p = R^T (X - t),   u = cx - fx * p_y / p_x,   v = cy - fy * p_z / p_x   (p_x > 0),

with pixel centres at integer (u, v) (u to the right, v down; OpenCV's convention, so
``cx = (W - 1) / 2`` is the image centre). The equivalent OpenCV camera-to-world rotation is
``R @ VEHICLE_TO_OPENCV``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

VEHICLE_TO_OPENCV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Columns: the OpenCV camera axes (right, down, forward) expressed in the vehicle frame."""

ROBOTCAR_HFOV_DEG = 2 * math.degrees(math.atan(640.0 / 983.044))
"""Horizontal field of view of the RobotCar centre camera (Bumblebee XB3, 1280 x 960,
fx = 983.044 px): about 66.1 degrees."""


@dataclass(frozen=True)
class PinholeCamera:
    """Image size and intrinsics in pixels (see the module docstring for the convention)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def robotcar_like(
        cls, image_size: int = 128, aspect: float = 4.0 / 3.0, hfov_deg: float = ROBOTCAR_HFOV_DEG
    ) -> PinholeCamera:
        """A camera with the RobotCar centre camera's field of view; ``image_size`` is the short
        side (the height for ``aspect >= 1``); square pixels."""
        if image_size < 8:
            raise ValueError(f"image_size must be at least 8 pixels, got {image_size}")
        h = image_size if aspect >= 1 else int(round(image_size / aspect))
        w = int(round(h * aspect))
        f = (w / 2) / math.tan(math.radians(hfov_deg) / 2)
        return cls(width=w, height=h, fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2)

    def intrinsics(self) -> dict[str, float]:
        """``{fx, fy, cx, cy}`` as written to ``meta.json``."""
        return {k: float(v) for k, v in asdict(self).items() if k in ("fx", "fy", "cx", "cy")}

    def project(self, points: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (M, 2) as (u, v) and forward depth (M,) of world points (M, 3)
        seen from camera-to-world ``pose`` (4, 4)."""
        p = (np.asarray(points, dtype=np.float64) - pose[:3, 3]) @ pose[:3, :3]
        depth = p[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.cx - self.fx * p[:, 1] / depth
            v = self.cy - self.fy * p[:, 2] / depth
        return np.stack([u, v], axis=1), depth
