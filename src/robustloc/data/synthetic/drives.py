"""Traversals ("drives"): the camera poses, times and ground heights of one sequence.

A procedural drive follows the road in the right-hand lane at a varying speed, with a slowly
varying lane offset and small yaw, pitch and roll about the path; frames come at a fixed rate
(16 Hz like the RobotCar centre camera), about 0.3 m apart. A drive along a pose file uses the
file's poses as they are; its ground is ``camera_height`` below each camera ("terrain follows
the vehicle"), since such files carry the altitude drift of their INS.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

from robustloc.data.synthetic.road import Polyline
from robustloc.data.synthetic.town import LANE_OFFSET

FRAME_RATE = 16.0
CAMERA_HEIGHT = 1.8


@dataclass
class Drive:
    """``poses`` (N, 4, 4) camera-to-world (vehicle frame: x forward, y left, z up),
    ``times`` (N,) seconds from the start, ``timestamps`` (N,) int64 microseconds (unique,
    increasing), ``ground_z`` (N,) world height of the ground under each camera."""

    poses: np.ndarray
    times: np.ndarray
    timestamps: np.ndarray
    ground_z: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)


def _smooth_noise(rng: np.random.Generator, x: np.ndarray, wavelengths: tuple[float, float],
                  terms: int = 4) -> np.ndarray:  # fmt: skip
    """A smooth zero-mean function of ``x`` with unit RMS: random sinusoids."""
    lam = rng.uniform(*wavelengths, terms)
    phase = rng.uniform(0, 2 * np.pi, terms)
    amp = rng.uniform(0.5, 1.0, terms)
    y = (amp[:, None] * np.sin(2 * np.pi * x[None] / lam[:, None] + phase[:, None])).sum(0)
    return y / np.sqrt(0.5 * (amp**2).sum())


def rotation_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (radians)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    r = np.empty((len(yaw), 3, 3))
    r[:, 0, 0] = cy * cp
    r[:, 0, 1] = cy * sp * sr - sy * cr
    r[:, 0, 2] = cy * sp * cr + sy * sr
    r[:, 1, 0] = sy * cp
    r[:, 1, 1] = sy * sp * sr + cy * cr
    r[:, 1, 2] = sy * sp * cr - cy * sr
    r[:, 2, 0] = -sp
    r[:, 2, 1] = cp * sr
    r[:, 2, 2] = cp * cr
    return r


def timestamps_from(start: dt.datetime, times: np.ndarray) -> np.ndarray:
    """Microsecond UNIX timestamps (N,) of ``times`` seconds after ``start`` (UTC if naive)."""
    if start.tzinfo is None:
        start = start.replace(tzinfo=dt.timezone.utc)
    base = int(round(start.timestamp() * 1e6))
    ts = base + np.round(np.asarray(times) * 1e6).astype(np.int64)
    if np.any(np.diff(ts) <= 0):
        raise ValueError("frame times must be strictly increasing")
    return ts


def procedural_drive(
    road: Polyline,
    rng: np.random.Generator,
    start: dt.datetime,
    laps: float = 1.0,
    mean_speed: float = 4.8,
    lane_offset: float = -LANE_OFFSET,
    camera_height: float = CAMERA_HEIGHT,
    frame_rate: float = FRAME_RATE,
    origin: np.ndarray | None = None,
) -> Drive:
    """One drive along ``road`` (``laps`` times round a closed road, or its length when open).

    Speed ``mean_speed`` m/s +-20% (and at most ``sqrt(1.5 m/s^2 * radius)`` in curves);
    lateral offset ``lane_offset`` +-0.35 m per drive plus a slow +-0.25 m weave; yaw +-0.8,
    pitch +-0.6, roll +-0.5 degrees (RMS) of smooth noise; camera ``camera_height`` above a flat
    ground at z = 0 (plus ``origin``).
    """
    s0 = rng.uniform(0.0, 8.0)
    total = (road.length * laps if road.closed else road.length - s0) - 3.0
    grid = s0 + np.arange(0.0, total, 0.05)
    radius = np.interp(np.mod(grid, road.length), road.s, road.curvature_radius())
    speed = mean_speed * (1 + 0.2 * _smooth_noise(rng, grid, (80.0, 300.0)))
    speed = np.clip(np.minimum(speed, np.sqrt(1.5 * radius)), 2.0, 9.0)
    t_of_s = np.concatenate([[0.0], np.cumsum(0.05 / speed[:-1])])
    times = np.arange(0.0, t_of_s[-1], 1.0 / frame_rate)
    s = np.interp(times, t_of_s, grid)

    offset = lane_offset + rng.uniform(-0.35, 0.35) + 0.25 * _smooth_noise(rng, s, (40.0, 150.0))
    pos, tan = road.interpolate(s)
    left = np.stack([-tan[:, 1], tan[:, 0]], 1)
    xy = pos + offset[:, None] * left
    # Heading of the actual path (lane changes turn the car), from a finite difference in s.
    ahead, tan_a = road.interpolate(s + 0.5)
    off_a = np.interp(s + 0.5, s, offset)
    xy_a = ahead + off_a[:, None] * np.stack([-tan_a[:, 1], tan_a[:, 0]], 1)
    head = xy_a - xy
    yaw = np.arctan2(head[:, 1], head[:, 0]) + math.radians(0.8) * _smooth_noise(
        rng, s, (15.0, 60.0)
    )
    pitch = math.radians(0.6) * _smooth_noise(rng, s, (8.0, 40.0))
    roll = math.radians(0.5) * _smooth_noise(rng, s, (8.0, 40.0))
    z = camera_height + 0.02 * _smooth_noise(rng, s, (3.0, 10.0))

    origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
    poses = np.tile(np.eye(4), (len(s), 1, 1))
    poses[:, :3, :3] = rotation_zyx(yaw, pitch, roll)
    poses[:, 0, 3] = xy[:, 0] + origin[0]
    poses[:, 1, 3] = xy[:, 1] + origin[1]
    poses[:, 2, 3] = z + origin[2]
    return Drive(poses, times, timestamps_from(start, times), np.full(len(s), origin[2]))


def drive_from_poses(
    poses: np.ndarray,
    start: dt.datetime,
    camera_height: float = CAMERA_HEIGHT,
    frame_rate: float = FRAME_RATE,
) -> Drive:
    """A drive along given camera-to-world poses (N, 4, 4), one frame per pose at
    ``frame_rate``; the ground is ``camera_height`` below each camera."""
    poses = np.asarray(poses, dtype=np.float64)
    times = np.arange(len(poses)) / frame_rate
    return Drive(poses, times, timestamps_from(start, times), poses[:, 2, 3] - camera_height)
