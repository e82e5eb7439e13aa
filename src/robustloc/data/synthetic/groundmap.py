"""The baked ground map: road coordinates of every ground point, read with ``grid_sample``.

The map covers the town on a regular grid (0.5 m by default) with channels

    0 d_signed   lateral offset from the nearest road centreline (m, + left)
    1 d_abs      distance to it (continuous everywhere, unlike d_signed at the medial axis)
    2,3 tangent  unit direction of that road
    4,5 phase    cos, sin of 2 pi s / period (s: arc length, period: centre-line dash period)
    6 crossing   zebra-crossing weight 0..1
    7,8 noise    smooth unit-variance fields (about 6 m and 1.5 m features)

The main road wins wherever a point is on it (within the kerb); elsewhere the nearest of the
main road and the side streets does. All channels are smooth near the roads, so bilinear reads
are accurate where the markings are; ``d_signed`` is trusted only close to a road (see
:func:`road_offset`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import cKDTree

from robustloc.data.synthetic.road import Polyline, resample
from robustloc.data.synthetic.town import ROAD_HALF_WIDTH, Town

REACH = 40.0
"""Cells farther than this from every road read as plain verge (``d = REACH``)."""


@dataclass
class GroundMap:
    """``data`` (C, H, W) float32 on a grid with cell (0, 0) centred at ``xy0`` (local m) and
    ``resolution`` metres per cell; ``period`` the dash period (m)."""

    data: np.ndarray
    xy0: np.ndarray
    resolution: float
    period: float


def dash_period(road: Polyline, nominal: float = 6.0) -> float:
    """The dash period: ``nominal`` metres, adjusted so that a closed loop holds a whole number."""
    if road.closed:
        return road.length / max(round(road.length / nominal), 1)
    return nominal


def _nearest_on(lines: list[Polyline], cells: np.ndarray, reach: float) -> dict[str, np.ndarray]:
    """Nearest point on any of ``lines`` for cells (M, 2): nearest vertex (KD-tree), refined over
    its two adjacent segments. Cells farther than ``reach`` get ``d = ds = reach``."""
    pts = np.concatenate([ln.points for ln in lines])
    sizes = np.array([len(ln.points) for ln in lines])
    first_v = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    line_of = np.repeat(np.arange(len(lines)), sizes)
    closed = np.array([ln.closed for ln in lines])
    s_all = np.concatenate([ln.s for ln in lines])
    d0, i0 = cKDTree(pts).query(cells, distance_upper_bound=reach, workers=-1)
    near = np.isfinite(d0)
    c = cells[near]
    i0 = i0[near]
    lid = line_of[i0]
    base, size, cl = first_v[lid], sizes[lid], closed[lid]
    local = i0 - base
    best = {k: np.zeros(len(c)) for k in ("d", "ds", "s", "tx", "ty")}
    best["d"][:] = np.inf
    for first in (local - 1, local):
        i = np.where(cl, np.mod(first, size), np.clip(first, 0, size - 2))
        j = np.where(cl, np.mod(i + 1, size), i + 1)
        a, e = pts[base + i], pts[base + j] - pts[base + i]
        el = np.maximum(np.linalg.norm(e, axis=1), 1e-12)
        t = np.clip(((c - a) * e).sum(1) / el**2, 0.0, 1.0)
        rel = c - (a + t[:, None] * e)
        d = np.linalg.norm(rel, axis=1)
        better = d < best["d"]
        cross = (e[:, 0] * rel[:, 1] - e[:, 1] * rel[:, 0]) / el
        values = {"d": d, "ds": np.where(cross >= 0, d, -d), "s": s_all[base + i] + t * el,
                  "tx": e[:, 0] / el, "ty": e[:, 1] / el}  # fmt: skip
        for k, v in values.items():
            best[k] = np.where(better, v, best[k])
    out = {k: np.zeros(len(cells)) for k in best}
    out["d"][:] = reach
    out["ds"][:] = reach
    out["tx"][:] = 1.0
    for k, v in best.items():
        out[k][near] = v
    return out


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], cells: float) -> np.ndarray:
    """Unit-variance smooth noise on a grid: coarse random values every ``cells``, bicubic."""
    ch, cw = int(np.ceil(shape[0] / cells)) + 3, int(np.ceil(shape[1] / cells)) + 3
    coarse = torch.tensor(rng.normal(size=(1, 1, ch, cw)), dtype=torch.float32)
    up = F.interpolate(coarse, scale_factor=cells, mode="bicubic", align_corners=False)
    field = up[0, 0, : shape[0], : shape[1]].numpy()
    return (field - field.mean()) / max(float(field.std()), 1e-6)


def bake_ground_map(town: Town, resolution: float = 0.5, margin: float = 70.0) -> GroundMap:
    """Rasterise the road coordinates of ``town`` (see the module docstring)."""
    road = town.road
    pts = [road.points] + [s.points for s in town.stubs]
    allp = np.concatenate(pts)
    lo = allp.min(0) - margin
    hi = allp.max(0) + margin
    w = int(np.ceil((hi[0] - lo[0]) / resolution)) + 1
    h = int(np.ceil((hi[1] - lo[1]) / resolution)) + 1
    if w * h > 16_000_000:
        raise ValueError(
            f"the town spans {hi - lo} m, too large for a ground map at {resolution} m/cell"
        )
    gx = lo[0] + resolution * np.arange(w)
    gy = lo[1] + resolution * np.arange(h)
    cells = np.stack(np.meshgrid(gx, gy, indexing="xy"), -1).reshape(-1, 2)
    period = dash_period(road)
    fine_road = resample(road.points, 0.5, road.closed)
    main = _nearest_on([fine_road], cells, REACH)
    chosen = dict(main)
    on_stub = np.zeros(len(cells), dtype=bool)
    if town.stubs:
        near = _nearest_on(town.stubs, cells, REACH)
        on_stub = (near["d"] < main["d"]) & (main["d"] > ROAD_HALF_WIDTH)
        chosen = {k: np.where(on_stub, near[k], main[k]) for k in main}

    ang = 2 * np.pi * chosen["s"] / period
    crossing = np.zeros(len(cells))
    for sc in town.crossings:
        gap = np.abs(main["s"] - sc)
        if road.closed:
            gap = np.minimum(gap, road.length - gap)
        crossing = np.maximum(crossing, np.clip(2.0 - gap, 0, 1))
    crossing = np.where(on_stub | (main["d"] >= REACH), 0.0, crossing)
    rng = np.random.default_rng(np.random.SeedSequence([town.seed, 0x6A0]))
    chans = [
        chosen["ds"],
        chosen["d"],
        chosen["tx"],
        chosen["ty"],
        np.cos(ang),
        np.sin(ang),
        crossing,
    ]
    data = np.stack([c.reshape(h, w) for c in chans]).astype(np.float32)
    noise = np.stack([_smooth_field(rng, (h, w), 6.0 / resolution),
                      _smooth_field(rng, (h, w), 1.5 / resolution)]).astype(np.float32)  # fmt: skip
    return GroundMap(np.concatenate([data, noise]), lo.astype(np.float64), resolution, period)


def road_offset(d_signed: torch.Tensor, d_abs: torch.Tensor) -> torch.Tensor:
    """Signed offset from bilinear reads: ``d_signed`` near a road (exact across the
    centreline), ``d_abs`` with that sign farther out, where ``d_signed`` may be interpolated
    across a sign flip at the medial axis between two roads."""
    near = d_abs < 2.0 * ROAD_HALF_WIDTH
    return torch.where(near, d_signed, torch.copysign(d_abs, d_signed))
