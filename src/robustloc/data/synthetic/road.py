"""Road centrelines: planar polylines in local metres (x, y), the spine the town is built around.

A centreline is an ``(N, 2)`` float64 array of vertices roughly evenly spaced by arc length,
plus a ``closed`` flag (a closed polyline's last vertex connects back to its first). The driving
direction is the vertex order; "left" is the normal ``(-t_y, t_x)`` of the unit tangent ``t``
(the world is right-handed with z up), and signed lateral offsets are positive to the left.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Polyline:
    """A resampled centreline.

    ``points`` (N, 2) vertices; ``closed``; ``s`` (N,) arc length at each vertex (0 at the first);
    ``length`` total length (including the closing edge when closed); ``tangent`` (N, 2) unit
    tangents; ``normal`` (N, 2) unit left normals. The derived values are computed once, on
    first use: treat ``points`` and them as read-only.
    """

    points: np.ndarray
    closed: bool

    @cached_property
    def edges(self) -> np.ndarray:
        """(N, 2) or (N-1, 2) edge vectors, including the closing edge when closed."""
        nxt = np.roll(self.points, -1, axis=0) if self.closed else self.points[1:]
        return nxt - self.points[: len(nxt)]

    @cached_property
    def s(self) -> np.ndarray:
        seg = np.linalg.norm(self.edges, axis=1)
        return np.concatenate([[0.0], np.cumsum(seg)])[: len(self.points)]

    @cached_property
    def length(self) -> float:
        return float(np.linalg.norm(self.edges, axis=1).sum())

    @cached_property
    def tangent(self) -> np.ndarray:
        p = self.points
        if self.closed:
            d = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)
        else:
            d = np.gradient(p, axis=0)
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)

    @property
    def normal(self) -> np.ndarray:
        t = self.tangent
        return np.stack([-t[:, 1], t[:, 0]], axis=1)

    def interpolate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (M, 2) and unit tangents (M, 2) at arc lengths ``s`` (M,).

        Closed polylines wrap ``s`` modulo the length; open ones clamp it to the ends.
        """
        s = np.asarray(s, dtype=np.float64)
        pts = np.concatenate([self.points, self.points[:1]]) if self.closed else self.points
        knots = np.concatenate([self.s, [self.length]]) if self.closed else self.s
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, knots[-1])
        i = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(knots) - 2)
        seg = pts[i + 1] - pts[i]
        seg_len = np.maximum(knots[i + 1] - knots[i], 1e-12)
        frac = ((s - knots[i]) / seg_len)[:, None]
        pos = pts[i] + frac * seg
        # Blend the vertex tangents so that headings are continuous along the polyline.
        tan_v = np.concatenate([self.tangent, self.tangent[:1]]) if self.closed else self.tangent
        tan = (1.0 - frac) * tan_v[i] + frac * tan_v[i + 1]
        tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
        return pos, tan

    def curvature_radius(self) -> np.ndarray:
        """(N,) radius of curvature at each vertex (inf on straight parts)."""
        t = self.tangent
        if self.closed:
            dt = np.roll(t, -1, axis=0) - np.roll(t, 1, axis=0)
            ds = 2.0 * np.mean(np.linalg.norm(self.edges, axis=1))
        else:
            dt = np.gradient(t, axis=0)
            ds = np.mean(np.linalg.norm(self.edges, axis=1))
        k = np.linalg.norm(dt, axis=1) / ds
        with np.errstate(divide="ignore"):
            return 1.0 / k


def resample(points: np.ndarray, spacing: float, closed: bool) -> Polyline:
    """Resample a polyline (N, 2) to vertices ``spacing`` metres apart along its arc length."""
    pts = np.asarray(points, dtype=np.float64)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    pts = pts[keep]
    line = Polyline(pts, closed)
    n = max(int(round(line.length / spacing)), 4 if closed else 2)
    s = np.linspace(0.0, line.length, n, endpoint=not closed)
    return Polyline(line.interpolate(s)[0], closed)


def _smooth_periodic(points: np.ndarray, sigma: float, closed: bool) -> np.ndarray:
    """Gaussian smoothing along the vertices (sigma in vertices), wrapping when closed."""
    if sigma <= 0:
        return points
    radius = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    k /= k.sum()
    mode = "wrap" if closed else "edge"
    padded = np.pad(points, ((radius, radius), (0, 0)), mode=mode)
    return np.stack([np.convolve(padded[:, c], k, mode="valid") for c in range(2)], axis=1)


def procedural_loop(
    rng: np.random.Generator,
    length: float = 1000.0,
    corners: int = 7,
    min_radius: float = 22.0,
    spacing: float = 0.5,
) -> Polyline:
    """A closed town loop: a random star-shaped polygon with rounded corners.

    Vertices on a jittered circle give straight streets; Gaussian smoothing rounds the corners
    (the smoothing width grows until every curvature radius is at least ``min_radius``); the
    result is scaled to ``length`` metres and resampled every ``spacing`` metres. Driving
    direction is counter-clockwise.
    """
    ang = np.sort(2 * np.pi * (np.arange(corners) + rng.uniform(-0.3, 0.3, corners)) / corners)
    rad = rng.uniform(0.7, 1.3, corners)
    poly = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    dense = resample(poly, 2 * np.pi / 2000, closed=True).points
    sigma = 20.0
    for _ in range(40):
        line = resample(_smooth_periodic(dense, sigma, True), 1e-3, closed=True)
        line = Polyline(line.points * (length / line.length), True)
        if np.min(line.curvature_radius()) >= min_radius:
            break
        sigma *= 1.25
    return resample(line.points, spacing, closed=True)


def centreline_from_positions(
    xy: np.ndarray, spacing: float = 0.5, close_gap: float = 15.0, smooth_m: float = 3.0
) -> Polyline:
    """A smooth centreline through a driven path (M, 2), e.g. the positions of a pose file.

    Stationary samples are dropped; the path is resampled at 1 m, smoothed over ``smooth_m``
    metres and resampled at ``spacing``. A path that ends within ``close_gap`` metres of its
    start is closed; a tail that runs past the start is trimmed first so that the closing edge
    does not double back.
    """
    xy = np.asarray(xy, dtype=np.float64)
    line = resample(xy, 1.0, closed=False)
    pts = line.points
    closed = np.linalg.norm(pts[-1] - pts[0]) < close_gap and line.length > 4 * close_gap
    if closed:
        start_dir = pts[min(5, len(pts) - 1)] - pts[0]
        start_dir /= max(np.linalg.norm(start_dir), 1e-12)
        # A vertex lies "past the start" when it is near the start and ahead of it.
        while len(pts) > 10:
            rel = pts[-1] - pts[0]
            if np.linalg.norm(rel) < close_gap and rel @ start_dir > -0.5:
                pts = pts[:-1]
            else:
                break
    pts = _smooth_periodic(pts, smooth_m, closed)
    return resample(pts, spacing, closed)
