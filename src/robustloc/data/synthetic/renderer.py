"""Vectorised ray casting of the town (torch; CPU or GPU), a batch of frames at a time.

Geometry is vertical: building walls, car boxes and surfaces of revolution (tree trunks and
crowns, poles) standing on a ground plane, under a sky. Because every solid is vertical, a ray's
hit depends on its horizontal direction and its slope separately. Each frame is therefore first
rendered by a *level* camera at the same position and heading (no pitch or roll), where one
image column is one horizontal direction: rays are intersected with the objects once per column
(B x W x N tests, not B x H x W x N). Each column keeps its nearest candidates of each group
(``budget`` = building walls, cars, round objects), and each pixel takes the nearest
candidate whose vertical extent its slope falls in, else the ground, else the sky. The real
(pitched, rolled) camera shares the level camera's centre, so its image is exactly a homography
of the level image; it is resampled from it with ``grid_sample`` at ``supersample`` x
``supersample`` points per pixel, averaged (anti-aliasing of edges). Surface patterns are
prefiltered: facades are baked into a two-level mip atlas, the ground markings are box-filtered
analytically over each sample's footprint (:mod:`robustloc.data.synthetic.materials`).

The level lattice is fixed by the camera and ``max_tilt_deg`` and culling is conservative (an
object is dropped only where no ray of the frame can reach it), so a frame renders the same
whatever batch it is in.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from robustloc.data.synthetic import materials
from robustloc.data.synthetic.camera import PinholeCamera
from robustloc.data.synthetic.conditions import Condition
from robustloc.data.synthetic.groundmap import GroundMap, bake_ground_map, road_offset
from robustloc.data.synthetic.town import ROAD_HALF_WIDTH, Town
from robustloc.data.synthetic.traffic import CAR_HEIGHT, CAR_LENGTH, CAR_WIDTH, Traffic

_BUILDING, _CAR, _ROUND = 0.0, 1.0, 2.0
LABELS = {"building": 0, "car": 1, "round": 2, "ground": 3, "sky": 4, "road": 5}
"""Per-pixel labels of :meth:`Renderer.render_float` with ``with_labels`` (255: not rendered):
``round`` is a tree or a pole; ``road`` is the asphalt (within ``ROAD_HALF_WIDTH`` of a road
centreline), ``ground`` the rest of the ground plane (kerbs, pavements, grass)."""
_CLOUD_HEIGHT = 1200.0
_FAR = 1e7
# Per-candidate values the shaders read (one packed row per frame, column and candidate).
CAND = ("kind", "owner", "key", "d1", "d2", "lo1", "hi1", "lo2", "hi2", "t", "len", "u0", "nx",
        "ny", "px", "py", "b", "trunk_r", "crown_r", "zc", "hh")  # fmt: skip
_C = {name: i for i, name in enumerate(CAND)}


def _guard(x: torch.Tensor) -> torch.Tensor:
    """``x`` with magnitudes below 1e-9 replaced by 1e-9 (safe divisor)."""
    return torch.where(x.abs() < 1e-9, torch.full_like(x, 1e-9), x)


class _Light:
    """A condition's light as tensors: the sun's direction (3,) and colour (3,), the sun and
    the ambient light at their intensities, the sky at the horizon and the zenith, and their
    mean (what glass and car roofs reflect)."""

    def __init__(self, cond: Condition, f32: dict) -> None:
        self.sun_dir = torch.tensor(cond.sun_direction, **f32)
        self.sun_rgb = torch.tensor(cond.sun_rgb, **f32)
        self.sun = self.sun_rgb * cond.sun_intensity
        self.amb = torch.tensor(cond.ambient_rgb, **f32) * cond.ambient_intensity
        self.horizon = torch.tensor(cond.sky_horizon_rgb, **f32)
        self.zenith = torch.tensor(cond.sky_zenith_rgb, **f32)
        self.sky_mean = 0.5 * (self.horizon + self.zenith)


class _Canvas:
    """The level images of a batch being filled (and their labels), written a set of pixels at a
    time: a pixel (b, i, j) is row ``i`` and column ``j`` of frame ``b``'s ``window``; each is
    fogged by its 3D distance and exposed as it is written."""

    def __init__(self, nb: int, level_h: int, level_w: int, window: tuple[int, int, int, int],
                 cond: Condition, max_distance: float, with_labels: bool, f32: dict) -> None:
        r0, r1, c0, c1 = window
        self.nb, self.level_h, self.level_w = nb, level_h, level_w
        self.r0, self.c0, self.ww = r0, c0, c1 - c0 + 1
        self.plane = (r1 - r0 + 1) * self.ww
        self.cond, self.max_distance = cond, max_distance
        self.light = _Light(cond, f32)
        self.fog = torch.tensor(cond.fog_colour, **f32)
        self.out = torch.zeros((nb * level_h * level_w, 3), **f32)
        self.labels = None
        if with_labels:
            self.labels = torch.full((nb * level_h * level_w,), 255, dtype=torch.uint8,
                                     device=f32["device"])  # fmt: skip

    def unflat(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(b, i, j) of flat indices into a (B, Hc, Wc) window mask."""
        b = torch.div(idx, self.plane, rounding_mode="floor")
        rem = idx - b * self.plane
        i = torch.div(rem, self.ww, rounding_mode="floor")
        return b, i, rem - i * self.ww

    def write(self, b, i, j, colour, dist, label) -> None:
        """Fog (by 3D distance; inf for the sky) and exposure, then write the pixels."""
        cond = self.cond
        if math.isfinite(cond.fog_distance):
            trans = torch.exp(-dist.clamp(max=self.max_distance) / cond.fog_distance)[:, None]
            colour = colour * trans + self.fog * (1 - trans)
        dest = (b * self.level_h + i + self.r0) * self.level_w + j + self.c0
        self.out[dest] = colour * cond.exposure
        if self.labels is not None:
            self.labels[dest] = label

    def images(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The level images (B, 3, HL, WL) and labels (B, HL, WL) or None."""
        level = self.out.view(self.nb, self.level_h, self.level_w, 3).permute(0, 3, 1, 2)
        if self.labels is None:
            return level, None
        return level, self.labels.view(self.nb, self.level_h, self.level_w)


class Renderer:
    """Renders frames of ``town`` seen by ``camera`` (see the module docstring).

    ``render(poses, condition, ...)`` returns uint8 images (B, H, W, 3). ``poses`` are
    camera-to-world (B, 4, 4) in the world frame (the town's local frame plus
    ``town.origin``), vehicle-frame convention of :mod:`robustloc.data.synthetic.camera`.
    ``budget``: candidates kept per column for (building walls, cars, round objects).
    """

    def __init__(
        self,
        town: Town,
        camera: PinholeCamera,
        supersample: int = 1,
        budget: tuple[int, int, int] = (2, 2, 2),
        max_distance: float = 250.0,
        max_tilt_deg: float = 6.0,
        device: str | torch.device | None = None,
        ground_map: GroundMap | None = None,
    ) -> None:
        self.town = town
        self.camera = camera
        self.ss = int(supersample)
        self.budget = tuple(int(k) for k in budget)
        self.max_distance = float(max_distance)
        self.max_tilt_deg = float(max_tilt_deg)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        f32 = dict(dtype=torch.float32, device=self.device)
        self._f32 = f32
        gmap = ground_map if ground_map is not None else bake_ground_map(town)
        self.ground_map = gmap
        self._map = torch.tensor(gmap.data, **f32)[None]
        self._map_xy0 = torch.tensor(gmap.xy0, **f32)
        self._map_size = torch.tensor([gmap.data.shape[2] - 1, gmap.data.shape[1] - 1], **f32)
        self.noise = materials.NoiseTexture(town.seed, device=self.device)
        walls = town.walls()
        perimeter = np.zeros(len(town.building_corners))
        np.add.at(perimeter, walls["owner"], np.linalg.norm(walls["b"] - walls["a"], axis=1))
        front = np.linalg.norm(town.building_corners[:, 1] - town.building_corners[:, 0], axis=1)
        self.facades = materials.FacadeAtlas(
            town.building_style, perimeter, front, town.building_height, self.noise,
            device=self.device,
        )  # fmt: skip
        self._round_style = torch.tensor(town.round_style, **f32)
        # Walls: a (2), b (2), height, u0, owner, normal (2).
        self._walls = torch.tensor(
            np.concatenate([walls["a"], walls["b"], walls["z1"][:, None], walls["u0"][:, None],
                            walls["owner"][:, None], walls["normal"]], 1), **f32)  # fmt: skip
        # Their bounding circles (centre (S, 2), radius (S,)) for culling.
        self._wall_circles = (
            0.5 * (self._walls[:, 0:2] + self._walls[:, 2:4]),
            0.5 * torch.linalg.norm(self._walls[:, 2:4] - self._walls[:, 0:2], dim=1) + 0.5,
        )
        # Round objects: centre (2), trunk_r, trunk_h, crown_r, crown_zc, crown_hh, owner.
        self._rounds = torch.tensor(
            np.concatenate([town.round_centre, town.round_shape,
                            np.arange(len(town.round_centre))[:, None]], 1), **f32)  # fmt: skip
        self._setup_lattice()

    # ------------------------------------------------------------------ the level lattice
    def _setup_lattice(self) -> None:
        """The level image grid: slopes beta (columns) and gamma (rows) covering every ray of the
        real camera for pitch and roll up to ``max_tilt_deg``."""
        cam = self.camera
        u = np.array([0, cam.width - 1, 0, cam.width - 1, (cam.width - 1) / 2, 0, cam.width - 1])
        v = np.array([0, 0, cam.height - 1, cam.height - 1, 0, (cam.height - 1) / 2, 0])
        u = np.concatenate([u - 1.0, u + 1.0])
        v = np.concatenate([v - 1.0, v + 1.0])
        rays = np.stack([np.ones_like(u), (cam.cx - u) / cam.fx, (cam.cy - v) / cam.fy], 1)
        b_max = g_max = 0.0
        a = math.radians(self.max_tilt_deg)
        for pitch in (-a, 0.0, a):
            for roll in (-a, 0.0, a):
                lv = rays @ (_rot_y(pitch) @ _rot_x(roll)).T
                b_max = max(b_max, float(np.abs(lv[:, 1] / lv[:, 0]).max()))
                g_max = max(g_max, float(np.abs(lv[:, 2] / lv[:, 0]).max()))
        fx, fy = self.ss * cam.fx, self.ss * cam.fy
        self.level_w = int(math.ceil(2 * b_max * fx)) + 3
        self.level_h = int(math.ceil(2 * g_max * fy)) + 3
        self._b0 = (self.level_w - 1) / (2 * fx)
        self._g0 = (self.level_h - 1) / (2 * fy)
        self._half_fov = math.atan(self._b0)
        self._fx, self._fy = fx, fy
        self._beta = self._b0 - torch.arange(self.level_w, **self._f32) / fx
        self._gamma = self._g0 - torch.arange(self.level_h, **self._f32) / fy
        self._rho = torch.sqrt(1 + self._beta**2)
        # Sample points of the real camera, ``ss`` x ``ss`` per pixel, as rays in its own frame.
        k = (torch.arange(self.ss, **self._f32) + 0.5) / self.ss - 0.5
        us = (torch.arange(cam.width, **self._f32)[:, None] + k[None]).reshape(-1)
        vs = (torch.arange(cam.height, **self._f32)[:, None] + k[None]).reshape(-1)
        vv, uu = torch.meshgrid(vs, us, indexing="ij")
        self._cam_rays = torch.stack(
            [torch.ones_like(uu), (cam.cx - uu) / cam.fx, (cam.cy - vv) / cam.fy], -1
        )

    def _seen(self, centre: torch.Tensor, radius: torch.Tensor, frame: torch.Tensor):
        """(B, N) whether a bounding circle (N, 2), (N,) can be hit by a ray of each frame:
        within ``max_distance`` and inside the level image's horizontal field of view."""
        rel = centre[None] - frame[:, None, 1:3]
        dist = torch.linalg.norm(rel, dim=-1).clamp(min=1e-6)
        cos_a = (rel * frame[:, None, 3:5]).sum(-1) / dist
        spread = torch.asin((radius[None] / dist).clamp(max=1.0))
        inside = torch.acos(cos_a.clamp(-1, 1)) <= self._half_fov + spread
        return (dist - radius[None] <= self.max_distance) & (inside | (dist <= radius[None]))

    # ------------------------------------------------------------------ rendering
    @torch.no_grad()
    def render(
        self,
        poses: np.ndarray,
        condition: Condition,
        traffic: Traffic | None = None,
        times: np.ndarray | None = None,
        ground_z: np.ndarray | float = 0.0,
    ) -> torch.Tensor:
        """uint8 images (B, H, W, 3) of camera-to-world ``poses`` (B, 4, 4) under ``condition``.

        ``traffic``: the traversal's cars, oncoming ones placed at ``times`` (B,) seconds;
        ``ground_z``: world height of the ground under each camera (scalar or (B,)).
        """
        img = self.render_float(poses, condition, traffic, times, ground_z)
        return (img * 255.0 + 0.5).to(torch.uint8)

    @torch.no_grad()
    def render_float(
        self,
        poses: np.ndarray,
        condition: Condition,
        traffic: Traffic | None = None,
        times: np.ndarray | None = None,
        ground_z: np.ndarray | float = 0.0,
        with_labels: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Like :meth:`render`, float32 in [0, 1], (B, H, W, 3); with ``with_labels`` also the
        uint8 (B, H, W) :data:`LABELS` of what each pixel centre sees."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"poses must have shape (B, 4, 4), got {poses.shape}")
        nb = len(poses)
        local_t = poses[:, :3, 3] - self.town.origin
        gz = np.broadcast_to(np.asarray(ground_z, dtype=np.float64), (nb,)) - self.town.origin[2]
        hc = local_t[:, 2] - gz
        if np.any(hc <= 0.05):
            raise ValueError("a camera is at or below the ground (pose z <= ground_z)")
        rot = poses[:, :3, :3]
        fwd = rot[:, :2, 0]
        fnorm = np.linalg.norm(fwd, axis=1, keepdims=True)
        if np.any(fnorm < 0.5):
            raise ValueError("a camera looks steeply up or down; only near-level views render")
        fh = fwd / fnorm
        lh = np.stack([-fh[:, 1], fh[:, 0]], 1)
        frame = torch.tensor(np.concatenate([hc[:, None], local_t[:, :2], fh, lh], 1), **self._f32)

        grid, window, needed = self._warp(rot, fh, lh)
        cars, car_rgb = self._cars(traffic, times, nb)
        level, labels = self._render_level(frame, condition, cars, car_rgb, window, needed,
                                           with_labels)
        img = F.grid_sample(level, grid, mode="bilinear", align_corners=True)
        if self.ss > 1:
            img = F.avg_pool2d(img, self.ss)
        img = img.permute(0, 2, 3, 1).clamp(0.0, 1.0)
        if not with_labels:
            return img
        centre = self._pixel_centres(grid)
        lab = F.grid_sample(labels[:, None].float(), centre, mode="nearest", align_corners=True)
        return img, lab[:, 0].to(torch.uint8)

    def _pixel_centres(self, grid: torch.Tensor) -> torch.Tensor:
        """The level-image positions (B, H, W, 2) of the real cameras' pixel centres."""
        if self.ss == 1:
            return grid
        nb, hs, ws, _ = grid.shape
        return grid.view(nb, hs // self.ss, self.ss, ws // self.ss, self.ss, 2).mean((2, 4))

    def _cars(self, traffic: Traffic | None, times: np.ndarray | None, nb: int):
        """Per-frame car boxes (B, Nc, 5) = centre (2), heading (2), owner; and colours (Nc, 3)."""
        if traffic is None:
            return torch.zeros((nb, 0, 5), **self._f32), torch.zeros((0, 3), **self._f32)
        pc, ph = traffic.parked_boxes()
        parked = np.concatenate([pc, ph, np.arange(len(pc))[:, None]], 1)
        parked = np.broadcast_to(parked, (nb, *parked.shape))
        mc, mh, vis = traffic.moving_boxes(np.zeros(nb) if times is None else np.asarray(times))
        mc = np.where(vis[..., None], mc, _FAR)
        owner = np.broadcast_to(len(pc) + np.arange(mc.shape[1]), vis.shape)[..., None]
        boxes = np.concatenate([parked, np.concatenate([mc, mh, owner], 2)], 1)
        rgb = np.concatenate([traffic.parked_rgb, traffic.moving_rgb]).reshape(-1, 3)
        return torch.tensor(boxes, **self._f32), torch.tensor(rgb, **self._f32)

    def _warp(self, rot: np.ndarray, fh: np.ndarray, lh: np.ndarray):
        """Where the real cameras' samples fall in the level images: a ``grid_sample`` grid
        (B, H*ss, W*ss, 2) over the full level lattice, the window (r0, r1, c0, c1) of lattice
        rows/columns the batch reads, and a mask (B, r1-r0+1, c1-c0+1) of each frame's own
        bounding box of read pixels within it."""
        nb = len(rot)
        basis = np.zeros((nb, 3, 3))
        basis[:, 0, :2] = fh
        basis[:, 1, :2] = lh
        basis[:, 2, 2] = 1.0
        rel = torch.tensor(basis @ rot, **self._f32)  # camera frame -> level frame
        rays = torch.einsum("bij,hwj->bhwi", rel, self._cam_rays)
        col = (self._b0 - rays[..., 1] / rays[..., 0]) * self._fx
        row = (self._g0 - rays[..., 2] / rays[..., 0]) * self._fy
        c_lo = col.flatten(1).min(1).values.floor().long()
        c_hi = col.flatten(1).max(1).values.floor().long() + 1
        r_lo = row.flatten(1).min(1).values.floor().long()
        r_hi = row.flatten(1).max(1).values.floor().long() + 1
        if bool((c_lo < 0).any() | (r_lo < 0).any() | (c_hi > self.level_w - 1).any()
                | (r_hi > self.level_h - 1).any()):  # fmt: skip
            raise ValueError(f"camera pitch/roll exceeds max_tilt_deg={self.max_tilt_deg}")
        grid = torch.stack(
            [col / (self.level_w - 1) * 2 - 1, row / (self.level_h - 1) * 2 - 1], dim=-1
        )
        r0, r1 = int(r_lo.min()), int(r_hi.max())
        c0, c1 = int(c_lo.min()), int(c_hi.max())
        rows = torch.arange(r0, r1 + 1, device=self.device)
        cols = torch.arange(c0, c1 + 1, device=self.device)
        in_r = (rows[None] >= r_lo[:, None]) & (rows[None] <= r_hi[:, None])
        in_c = (cols[None] >= c_lo[:, None]) & (cols[None] <= c_hi[:, None])
        return grid, (r0, r1, c0, c1), in_r[:, :, None] & in_c[:, None, :]

    # ------------------------------------------------------------------ candidates per column
    def _wall_candidates(self, frame, hx, hy, hc, rho):
        """Nearest building walls per column: dict of (B, Wc, K) tensors (see ``CAND``)."""
        nb, ww = hx.shape[:2]
        w = self._walls[self._seen(*self._wall_circles, frame).any(0)]
        if len(w) == 0:
            return None

        def hit(w):
            ax = w[..., 0] - frame[:, 1, None, None]
            ay = w[..., 1] - frame[:, 2, None, None]
            ex, ey = w[..., 2] - w[..., 0], w[..., 3] - w[..., 1]
            den = _guard(hx * ey - hy * ex)
            d = (ax * ey - ay * ex) / den
            t = (ax * hy - ay * hx) / den
            return d, t, ex, ey

        d, t, _, _ = hit(w[None, None])
        facing = (hx * w[:, 7] + hy * w[:, 8]) < 0
        ok = (d > 0.05) & (t >= 0) & (t <= 1) & facing & (d < self.max_distance)
        key = torch.where(ok, d, torch.full_like(d, math.inf))
        sel, key = self._nearest(key, self.budget[0])
        ws = w[sel]  # (B, Wc, K, 9)
        d, t, ex, ey = hit(ws)
        valid = torch.isfinite(key)
        scale = rho[None, :, None] / d.clamp(min=0.05)
        hc3 = hc[:, None, None]
        inf = torch.full_like(d, math.inf)
        return {
            "kind": torch.full_like(d, _BUILDING), "owner": ws[..., 6], "key": key,
            "d1": d.clamp(min=0.05), "lo1": torch.where(valid, -hc3 * scale, inf),
            "hi1": torch.where(valid, (ws[..., 4] - hc3) * scale, -inf),
            "t": t.clamp(0, 1), "len": torch.sqrt(ex * ex + ey * ey), "u0": ws[..., 5],
            "nx": ws[..., 7], "ny": ws[..., 8],
        }  # fmt: skip

    def _car_candidates(self, frame, cars, hx, hy, hc, rho):
        """Nearest car boxes per column (ray-box slab test), one candidate per car: its front
        face up to the roof edge, and the roof when the camera is above it."""
        hl, hw = CAR_LENGTH / 2, CAR_WIDTH / 2

        def slab(c):
            ox = frame[:, 1, None, None] - c[..., 0]
            oy = frame[:, 2, None, None] - c[..., 1]
            cx, cy = c[..., 2], c[..., 3]
            o_l, o_w = ox * cx + oy * cy, -ox * cy + oy * cx
            d_l, d_w = _guard(hx * cx + hy * cy), _guard(-hx * cy + hy * cx)
            t1, t2 = (-hl - o_l) / d_l, (hl - o_l) / d_l
            t3, t4 = (-hw - o_w) / d_w, (hw - o_w) / d_w
            lo_l, lo_w = torch.minimum(t1, t2), torch.minimum(t3, t4)
            t_in = torch.maximum(lo_l, lo_w)
            t_out = torch.minimum(torch.maximum(t1, t2), torch.maximum(t3, t4))
            along = lo_l > lo_w  # entered through a front or back face
            nx = torch.where(along, -torch.sign(d_l) * cx, torch.sign(d_w) * cy)
            ny = torch.where(along, -torch.sign(d_l) * cy, -torch.sign(d_w) * cx)
            return t_in, t_out, nx, ny

        t_in, t_out, _, _ = slab(cars[:, None])
        ok = (t_in < t_out) & (t_in > 0.05) & (t_in < self.max_distance)
        key = torch.where(ok, t_in, torch.full_like(t_in, math.inf))
        sel, key = self._nearest(key, self.budget[1])
        cs = torch.gather(cars[:, None].expand(-1, key.shape[1], -1, -1), 2,
                          sel[..., None].expand(-1, -1, -1, cars.shape[-1]))  # fmt: skip
        t_in, t_out, nx, ny = slab(cs)
        valid = torch.isfinite(key)
        d_in, d_out = t_in.clamp(min=0.05), t_out.clamp(min=0.05)
        rc = rho[None, :, None]
        hc3 = hc[:, None, None]
        inf = torch.full_like(d_in, math.inf)
        top_front = (CAR_HEIGHT - hc3) * rc / d_in
        return {
            "kind": torch.full_like(d_in, _CAR), "owner": cs[..., 4], "key": key, "d1": d_in,
            "d2": d_out, "lo1": torch.where(valid, -hc3 * rc / d_in, inf),
            "hi1": torch.where(valid, torch.maximum(top_front, (CAR_HEIGHT - hc3) * rc / d_out),
                               -inf),
            "lo2": top_front, "nx": nx, "ny": ny,
        }  # fmt: skip

    def _round_candidates(self, frame, hx, hy, hc, rho):
        """Nearest trees/poles per column; the trunk and the crown are separate slope ranges."""
        r = self._rounds
        r_max = torch.maximum(r[:, 2], r[:, 4])
        r = r[self._seen(r[:, 0:2], r_max + 0.5, frame).any(0)]
        if len(r) == 0:
            return None
        r_max = torch.maximum(r[:, 2], r[:, 4])

        def rel(r):
            ax = r[..., 0] - frame[:, 1, None, None]
            ay = r[..., 1] - frame[:, 2, None, None]
            s = hx * ax + hy * ay
            return ax, ay, s

        ax, ay, s = rel(r[None, None])
        b2 = ax * ax + ay * ay - s * s
        # Keep an object while the ray's exit from its bounding circle is still ahead.
        exit_ahead = s + torch.sqrt((r_max * r_max - b2).clamp(min=0))
        ok = (exit_ahead > 0.3) & (b2 < r_max * r_max) & (s < self.max_distance)
        key = torch.where(ok, (s - r_max).clamp(min=0.05), torch.full_like(s, math.inf))
        sel, key = self._nearest(key, self.budget[2])
        rs = r[sel]
        ax, ay, s = rel(rs)
        px, py = ax - s * hx, ay - s * hy
        b = torch.sqrt(px * px + py * py)
        valid = torch.isfinite(key)
        trunk_r, trunk_h, crown_r, zc, hh = (rs[..., i] for i in range(2, 7))
        d1 = s.clamp(min=0.3)
        # Crowns are wide: their slope range is taken halfway into them, not at the centre.
        d2 = (s - 0.5 * torch.sqrt((crown_r * crown_r - b * b).clamp(min=0))).clamp(min=0.3)
        half = hh * torch.sqrt((1 - (b / crown_r.clamp(min=1e-6)) ** 2).clamp(min=0))
        rc = rho[None, :, None]
        hc3 = hc[:, None, None]
        inf = torch.full_like(s, math.inf)
        trunk = valid & (b < trunk_r)
        crown = valid & (b < crown_r)
        return {
            "kind": torch.full_like(s, _ROUND), "owner": rs[..., 7], "key": key, "d1": d1,
            "d2": d2, "lo1": torch.where(trunk, -hc3 * rc / d1, inf),
            "hi1": torch.where(trunk, (trunk_h - hc3) * rc / d1, -inf),
            "lo2": torch.where(crown, (zc - half - hc3) * rc / d2, inf),
            "hi2": torch.where(crown, (zc + half - hc3) * rc / d2, -inf),
            "px": px, "py": py, "b": b, "trunk_r": trunk_r, "crown_r": crown_r, "zc": zc,
            "hh": hh,
        }  # fmt: skip

    @staticmethod
    def _nearest(key: torch.Tensor, k: int):
        """Indices (B, Wc, k) of the ``k`` smallest keys along the last axis of ``key``
        (B, Wc, N >= 1), padded with inf keys, and those keys. Indices index the object axis."""
        n = key.shape[-1]
        if n < k:
            key = F.pad(key, (0, k - n), value=math.inf)
        val, idx = torch.topk(key, k, dim=-1, largest=False)
        return idx.clamp(max=n - 1), val

    # ------------------------------------------------------------------ shading
    def _render_level(self, frame, cond: Condition, cars, car_rgb, window, needed,
                      with_labels: bool = False):  # fmt: skip
        """Level images (B, 3, HL, WL), filled inside ``window`` where ``needed``, and their
        labels (B, HL, WL) when ``with_labels`` (else None).

        ``frame`` (B, 7) = camera height above the ground, position (x, y), horizontal forward
        (x, y), horizontal left (x, y). In stages: the candidates each column's ray meets, the
        visible one per pixel, then the solids, the ground and the sky shaded."""
        r0, r1, c0, c1 = window
        beta, gamma, rho = self._beta[c0 : c1 + 1], self._gamma[r0 : r1 + 1], self._rho[c0 : c1 + 1]
        hdir = frame[:, None, 3:5] + beta[None, :, None] * frame[:, None, 5:7]
        hdir = hdir / rho[None, :, None]  # (B, Wc, 2) horizontal ray directions
        cand = self._column_candidates(frame, cars, hdir, rho)
        layer = self._visible_layer(cand, gamma)
        canvas = _Canvas(len(frame), self.level_h, self.level_w, window, cond,
                         self.max_distance, with_labels, self._f32)
        solid = layer >= 0
        self._shade_solids(canvas, frame, cond, car_rgb, cand, layer, solid & needed, hdir,
                           gamma, rho)
        open_px = (~solid) & needed
        g = gamma[None, :, None]
        far = self._shade_ground(canvas, frame, cond, open_px & (g < 0), beta, gamma, rho)
        self._shade_sky(canvas, frame, cond, open_px & (g >= 0), far, beta, gamma, rho)
        return canvas.images()

    def _column_candidates(self, frame, cars, hdir, rho) -> torch.Tensor:
        """The objects each column's ray meets, nearest first: (B, Wc, K, len(CAND)), every
        group's (building walls, cars, round objects) nearest ``budget`` together."""
        nb, ww = hdir.shape[:2]
        hx, hy = hdir[..., 0:1], hdir[..., 1:2]  # (B, Wc, 1)
        hc = frame[:, 0]
        groups = []
        if len(self._walls) and self.budget[0]:
            groups.append(self._wall_candidates(frame, hx, hy, hc, rho))
        if cars.shape[1] and self.budget[1]:
            groups.append(self._car_candidates(frame, cars, hx, hy, hc, rho))
        if len(self._rounds) and self.budget[2]:
            groups.append(self._round_candidates(frame, hx, hy, hc, rho))
        groups = [g for g in groups if g is not None]  # None: nothing of that group in view
        if not groups:
            return torch.zeros((nb, ww, 0, len(CAND)), **self._f32)
        inf_default = {"lo1": math.inf, "lo2": math.inf, "hi1": -math.inf, "hi2": -math.inf,
                       "key": math.inf}  # fmt: skip
        cand = torch.cat([
            torch.stack([g[n] if n in g else torch.full_like(g["key"], inf_default.get(n, 0.0))
                         for n in CAND], -1) for g in groups], dim=2)  # fmt: skip
        order = torch.argsort(cand[..., _C["key"]], dim=-1)
        return torch.gather(cand, 2, order[..., None].expand_as(cand))

    def _visible_layer(self, cand: torch.Tensor, gamma: torch.Tensor) -> torch.Tensor:
        """(B, Hc, Wc) int8: the nearest candidate whose vertical extent each pixel's slope
        falls in (candidates painted far to near), -1 where none is."""
        nb, ww, k_layers = cand.shape[:3]
        g = gamma[None, :, None]  # (1, Hc, 1)
        layer = torch.full((nb, len(gamma), ww), -1, dtype=torch.int8, device=self.device)
        lo1, hi1 = cand[..., _C["lo1"]], cand[..., _C["hi1"]]
        lo2, hi2 = cand[..., _C["lo2"]], cand[..., _C["hi2"]]
        kinds = cand[..., _C["kind"]]
        for k in range(k_layers - 1, -1, -1):
            hit = (g >= lo1[:, None, :, k]) & (g <= hi1[:, None, :, k])
            if bool((kinds[..., k] == _ROUND).any()):
                hit |= (g >= lo2[:, None, :, k]) & (g <= hi2[:, None, :, k])
            layer.masked_fill_(hit, k)
        return layer

    def _shade_solids(self, canvas: _Canvas, frame, cond: Condition, car_rgb, cand, layer,
                      shown, hdir, gamma, rho) -> None:
        """Shade the ``shown`` (B, Hc, Wc) pixels of a solid, by kind: facades, cars, trees
        and poles, each its albedo under the sun and the ambient light."""
        nb, ww, k_layers = cand.shape[:3]
        if not k_layers:
            return
        light = canvas.light
        cand = cand.reshape(nb * ww * k_layers, len(CAND))
        idx = torch.nonzero(shown.view(-1), as_tuple=True)[0]
        b_all, i_all, j_all = canvas.unflat(idx)
        row_all = (b_all * ww + j_all) * k_layers + layer.view(-1)[idx].long()
        kind_all = cand[:, _C["kind"]][row_all]
        needs = {_BUILDING: ("owner", "d1", "t", "len", "u0", "nx", "ny"),
                 _CAR: ("owner", "d1", "lo2", "nx", "ny"),
                 _ROUND: ("owner", "d1", "d2", "lo2", "hi2", "nx", "ny", "px", "py", "b",
                          "trunk_r", "crown_r", "zc", "hh")}  # fmt: skip
        sun_dir = light.sun_dir
        for kind_value in (_BUILDING, _CAR, _ROUND):
            sel = torch.nonzero(kind_all == kind_value, as_tuple=True)[0]
            if len(sel) == 0:
                continue
            b, i, j = b_all[sel], i_all[sel], j_all[sel]
            names = needs[kind_value]
            c = cand[:, [_C[n] for n in names]][row_all[sel]]

            def col(name, c=c, names=names):
                return c[:, names.index(name)]

            hd = hdir.reshape(-1, 2)[b * ww + j]
            g_p, rho_p = gamma[i], rho[j]
            owner = col("owner").long()
            lam_face = col("nx") * sun_dir[0] + col("ny") * sun_dir[1]
            d_p = col("d1")
            if kind_value == _ROUND:
                crown = (g_p >= col("lo2")) & (g_p <= col("hi2"))
                d_p = torch.where(crown, col("d2"), d_p)
            z = frame[b, 0] + g_p * d_p / rho_p
            step = d_p / (rho_p * self._fy)
            if kind_value == _BUILDING:
                u = col("u0") + col("t") * col("len")
                facing = (hd[:, 0] * col("nx") + hd[:, 1] * col("ny")).abs().clamp(min=0.15)
                du = d_p / (rho_p**2 * self._fx * facing)
                albedo, glass = self.facades.sample(owner, u, z, torch.maximum(du, step))
                albedo = albedo + 0.3 * glass[:, None] * light.sky_mean
                lam = lam_face.clamp(min=0)
            elif kind_value == _CAR:
                roof = g_p > col("lo2")
                albedo = materials.shade_car(car_rgb[owner], z, step, roof, light.sky_mean)
                lam = torch.where(roof, sun_dir[2], lam_face).clamp(min=0)
            else:
                rad = torch.where(crown, col("crown_r"), col("trunk_r")).clamp(min=1e-3)
                depth_in = torch.sqrt((rad**2 - col("b") ** 2).clamp(min=0))
                nx = (-col("px") - depth_in * hd[:, 0]) / rad
                ny = (-col("py") - depth_in * hd[:, 1]) / rad
                nz = torch.where(crown, (z - col("zc")) / col("hh").clamp(min=1e-3),
                                 torch.zeros_like(nx))  # fmt: skip
                n3 = torch.stack([nx, ny, nz], 1)
                n3 = n3 / torch.linalg.norm(n3, dim=1, keepdim=True).clamp(min=1e-6)
                albedo = materials.shade_round(self._round_style[owner], z, crown,
                                               torch.atan2(ny, nx), self.noise, cond.season)
                lam = 0.25 + 0.75 * (n3 @ sun_dir).clamp(min=0)
            dist = d_p * torch.sqrt(rho_p**2 + g_p**2) / rho_p
            canvas.write(b, i, j, albedo * (light.amb + light.sun * lam[:, None]), dist,
                         int(kind_value))

    def _shade_ground(self, canvas: _Canvas, frame, cond: Condition, below, beta, gamma,
                      rho) -> list[torch.Tensor]:
        """Shade the ``below`` (B, Hc, Wc) open pixels (no solid, below the horizon) whose
        ground point lies within ``max_distance``: the baked ground map, box-filtered over each
        pixel's footprint. The others (b, i, j), for the sky."""
        light = canvas.light
        hc = frame[:, 0]
        idx = torch.nonzero(below.view(-1), as_tuple=True)[0]
        b, i, j = canvas.unflat(idx)
        lam_g = hc[b] / (-gamma[i])
        on_ground = lam_g * rho[j] < self.max_distance
        far = [x[~on_ground] for x in (b, i, j)]
        sel = torch.nonzero(on_ground, as_tuple=True)[0]
        if len(sel):
            b, i, j, lam_g = b[sel], i[sel], j[sel], lam_g[sel]
            g_p, b_p, rho_p = gamma[i], beta[j], rho[j]
            fr = frame[b]
            dirx = fr[:, 3] + b_p * fr[:, 5]
            diry = fr[:, 4] + b_p * fr[:, 6]
            gx = fr[:, 1] + lam_g * dirx
            gy = fr[:, 2] + lam_g * diry
            mp = self._sample_map(gx, gy)
            tx, ty = mp[:, 2], mp[:, 3]
            # Footprint of one level pixel on the ground, projected on the road's axes.
            a1 = lam_g / self._fx
            a2 = fr[:, 0] * rho_p / (g_p * g_p * self._fy)
            fd = (a2 * (diry * tx - dirx * ty) / rho_p).abs() + (
                a1 * (fr[:, 6] * tx - fr[:, 5] * ty)).abs()  # fmt: skip
            fs = (a2 * (dirx * tx + diry * ty) / rho_p).abs() + (
                a1 * (fr[:, 5] * tx + fr[:, 6] * ty)).abs()  # fmt: skip
            offset = road_offset(mp[:, 0], mp[:, 1])
            albedo = materials.shade_ground(
                offset,
                torch.remainder(torch.atan2(mp[:, 5], mp[:, 4]) * (0.5 / math.pi), 1.0),
                mp[:, 6], mp[:, 7], mp[:, 8], fd.clamp(min=1e-3), fs.clamp(min=1e-3),
                self.ground_map.period, self.noise.sample(gx * 4.0, gy * 4.0, (2,))[:, 0],
                cond.season,
            )  # fmt: skip
            lit = light.amb + light.sun * max(float(light.sun_dir[2]), 0.0)
            label = None
            if canvas.labels is not None:
                label = torch.where(offset.abs() < ROAD_HALF_WIDTH, LABELS["road"],
                                    LABELS["ground"]).to(torch.uint8)
            canvas.write(b, i, j, albedo * lit, lam_g * torch.sqrt(rho_p**2 + g_p**2), label)
        return far

    def _shade_sky(self, canvas: _Canvas, frame, cond: Condition, above, far, beta, gamma,
                   rho) -> None:
        """Shade the sky at the ``above`` (B, Hc, Wc) open pixels (no solid, at or above the
        horizon) and at the ``far`` ground pixels beyond ``max_distance``: the gradient from
        horizon to zenith, the sun's glow, the clouds."""
        light = canvas.light
        idx = torch.nonzero(above.view(-1), as_tuple=True)[0]
        b, i, j = (torch.cat([x, y]) for x, y in zip(canvas.unflat(idx), far, strict=True))
        if not len(b):
            return
        g_p, b_p, rho_p = gamma[i], beta[j], rho[j]
        fr = frame[b]
        norm = torch.sqrt(rho_p**2 + g_p**2)
        dx = (fr[:, 3] + b_p * fr[:, 5]) / norm
        dy = (fr[:, 4] + b_p * fr[:, 6]) / norm
        dz = g_p / norm
        sun_dir, horizon = light.sun_dir, light.horizon
        colour = horizon + (light.zenith - horizon) * torch.sqrt(dz.clamp(min=0))[:, None]
        cos_sun = dx * sun_dir[0] + dy * sun_dir[1] + dz * sun_dir[2]
        glow = torch.exp(60.0 * (cos_sun - 1)) * 0.6 + torch.exp(6.0 * (cos_sun - 1)) * 0.15
        colour = colour + glow[:, None] * light.sun_rgb * (1 - cond.cloud_cover)
        colour = self._clouds(colour, fr, dx, dy, dz, cond, light.sun, light.amb)
        canvas.write(b, i, j, colour, torch.full_like(dz, math.inf), LABELS["sky"])

    def _clouds(self, colour, fr, dx, dy, dz, cond: Condition, sun, amb):
        """Blend a cloud layer at ``_CLOUD_HEIGHT`` (a function of world position, moved by the
        condition's seed) into sky colours (N, 3)."""
        if cond.cloud_cover <= 0:
            return colour
        lam = _CLOUD_HEIGHT / dz.clamp(min=0.02)
        rng = np.random.default_rng(np.random.SeedSequence([cond.seed, 0xC10D]))
        off = rng.uniform(0, 256, 2)
        cx = (fr[:, 1] + lam * dx) / 90.0 + float(off[0])
        cy = (fr[:, 2] + lam * dy) / 90.0 + float(off[1])
        n = self.noise.sample(cx, cy, (0, 1))
        density = n[:, 0] * 0.6 + n[:, 1] * 0.4
        threshold = 1.2 - 2.4 * cond.cloud_cover
        cover = ((density - threshold) * 1.5).clamp(0, 1) * (dz / 0.12).clamp(0, 1)
        cloud_rgb = (amb + sun * 0.6).clamp(max=1.2) * 0.95
        return colour + (cloud_rgb - colour) * cover[:, None]

    def _sample_map(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """(N, C) ground-map channels at local positions (N,), bilinear, clamped at the edges."""
        gx = (x - self._map_xy0[0]) / self.ground_map.resolution / self._map_size[0] * 2 - 1
        gy = (y - self._map_xy0[1]) / self.ground_map.resolution / self._map_size[1] * 2 - 1
        grid = torch.stack([gx, gy], -1).view(1, -1, 1, 2)
        out = F.grid_sample(self._map, grid, mode="bilinear", padding_mode="border",
                            align_corners=True)  # fmt: skip
        return out[0, :, :, 0].T


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
