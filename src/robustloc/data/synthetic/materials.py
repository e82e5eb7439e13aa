"""Surface appearance: per-object styles (numpy, drawn once per town) and their shading (torch).

Shading functions take flat tensors of N surface samples and return albedo (N, 3) in [0, 1].
Regular patterns (windows, signs, lane markings, paving joints) are box-filtered analytically over
each sample's footprint on the surface (``du``, ``dv`` in metres), which is exact
prefiltering: they fade to their mean colour instead of aliasing at distance or grazing angles.
Irregular detail comes from a baked tileable noise texture (:class:`NoiseTexture`) read with
``grid_sample``; its amplitude fades once the footprint exceeds the noise scale.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

BUILDING_COLUMNS = {
    name: i
    for i, name in enumerate(
        [
            "wall_r", "wall_g", "wall_b",
            "glass_r", "glass_g", "glass_b",
            "trim_r", "trim_g", "trim_b",
            "sign_r", "sign_g", "sign_b",
            "letter_r", "letter_g", "letter_b",
            "win_pu", "win_wu", "win_ou",
            "floor_h", "win_h", "sill", "gf_h", "parapet", "floors",
            "shop", "shop_pu", "sign_u0", "sign_len", "has_sign", "blank_sides",
            "noise_u", "noise_v",
        ]
    )
}  # fmt: skip
"""Columns of a town's ``building_style`` matrix."""

ROUND_COLUMNS = {
    name: i
    for i, name in enumerate(
        ["kind", "trunk_r", "trunk_g", "trunk_b", "leaf_r", "leaf_g", "leaf_b", "noise"]
    )
}
"""Columns of a town's ``round_style`` matrix (kind 0 = tree, 1 = pole)."""

_FACADE_PALETTE = np.array(
    [
        [0.62, 0.30, 0.22],  # red brick
        [0.55, 0.38, 0.28],  # brown brick
        [0.80, 0.72, 0.56],  # sandstone
        [0.88, 0.85, 0.78],  # cream render
        [0.62, 0.63, 0.64],  # concrete
        [0.45, 0.47, 0.52],  # slate grey
        [0.85, 0.86, 0.88],  # white
        [0.58, 0.68, 0.78],  # pale blue
        [0.78, 0.62, 0.32],  # ochre
        [0.52, 0.60, 0.46],  # sage
        [0.70, 0.48, 0.50],  # dusty pink
        [0.30, 0.28, 0.30],  # dark cladding
    ]
)
_SIGN_PALETTE = np.array(
    [
        [0.85, 0.10, 0.10],
        [0.10, 0.35, 0.80],
        [0.10, 0.60, 0.25],
        [0.95, 0.75, 0.05],
        [0.55, 0.10, 0.60],
        [0.05, 0.05, 0.05],
        [0.95, 0.45, 0.05],
        [0.05, 0.60, 0.65],
    ]
)


def draw_building_styles(
    rng: np.random.Generator, floors: np.ndarray, front_length: np.ndarray
) -> np.ndarray:
    """(Nb, len(BUILDING_COLUMNS)) float64 styles for buildings with the given floor counts and
    front face lengths (metres)."""
    n = len(floors)
    out = np.zeros((n, len(BUILDING_COLUMNS)))
    c = BUILDING_COLUMNS

    def put(name: str, value: np.ndarray) -> None:
        out[:, c[name]] = value

    def put3(prefix: str, value: np.ndarray) -> None:
        out[:, [c[prefix + "_r"], c[prefix + "_g"], c[prefix + "_b"]]] = value

    wall = _FACADE_PALETTE[rng.integers(0, len(_FACADE_PALETTE), n)]
    wall = np.clip(wall * rng.uniform(0.85, 1.12, (n, 1)) + rng.normal(0, 0.03, (n, 3)), 0, 1)
    put3("wall", wall)
    glass = [0.16, 0.20, 0.26] + rng.normal(0, 0.04, (n, 3)) + rng.uniform(0, 0.12, (n, 1))
    put3("glass", np.clip(glass, 0.03, 0.6))
    trim = np.where(rng.random((n, 1)) < 0.5, wall * 0.7, np.clip(wall * 0.4 + 0.55, 0, 1))
    put3("trim", trim)
    put3("sign", _SIGN_PALETTE[rng.integers(0, len(_SIGN_PALETTE), n)])
    put3("letter", np.where(rng.random((n, 1)) < 0.7, 0.95, 0.08) * np.ones((n, 3)))
    pu = rng.uniform(2.2, 4.2, n)
    put("win_pu", pu)
    put("win_wu", pu * rng.uniform(0.35, 0.7, n))
    put("win_ou", rng.uniform(0.0, pu))
    fh = rng.uniform(2.9, 3.7, n)
    put("floor_h", fh)
    put("win_h", fh * rng.uniform(0.4, 0.6, n))
    put("sill", fh * rng.uniform(0.2, 0.3, n))
    put("gf_h", rng.uniform(3.6, 4.6, n))
    put("parapet", rng.uniform(0.4, 1.4, n))
    put("floors", floors)
    put("shop", (rng.random(n) < 0.55).astype(float))
    put("shop_pu", rng.uniform(3.5, 6.0, n))
    frac0 = rng.uniform(0.05, 0.45, n)
    put("sign_u0", frac0 * front_length)
    put("sign_len", rng.uniform(0.25, 0.5, n) * front_length)
    put("has_sign", (rng.random(n) < 0.65).astype(float))
    put("blank_sides", (rng.random(n) < 0.4).astype(float))
    put("noise_u", rng.uniform(0, 256, n))
    put("noise_v", rng.uniform(0, 256, n))
    return out


def building_height(style: np.ndarray) -> np.ndarray:
    """(Nb,) roof height: ground floor + upper floors + parapet."""
    c = BUILDING_COLUMNS
    return (
        style[:, c["gf_h"]]
        + (style[:, c["floors"]] - 1) * style[:, c["floor_h"]]
        + style[:, c["parapet"]]
    )


def draw_round_styles(rng: np.random.Generator, kinds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shapes (Nr, 5) = (trunk radius, trunk height, crown radius, crown centre height, crown
    half height) and styles (Nr, len(ROUND_COLUMNS)) for trees (kind 0) and poles (kind 1)."""
    n = len(kinds)
    tree = kinds == 0
    crown_r = np.where(tree, rng.uniform(1.6, 3.0, n), 0.0)
    crown_hh = np.where(tree, rng.uniform(1.8, 3.4, n), 0.0)
    crown_zc = np.where(tree, 2.8 + crown_hh + rng.uniform(0, 1.5, n), 0.0)
    trunk_r = np.where(tree, rng.uniform(0.14, 0.24, n), 0.1)
    trunk_h = np.where(tree, crown_zc, rng.uniform(6.5, 8.5, n))
    shape = np.stack([trunk_r, trunk_h, crown_r, crown_zc, crown_hh], axis=1)
    style = np.zeros((n, len(ROUND_COLUMNS)))
    style[:, 0] = kinds
    trunk = np.where(tree[:, None], [0.33, 0.27, 0.21], [0.42, 0.44, 0.46])
    style[:, 1:4] = np.clip(trunk * rng.uniform(0.85, 1.15, (n, 1)), 0, 1)
    style[:, 4:7] = np.clip([0.20, 0.36, 0.12] * rng.uniform(0.8, 1.25, (n, 1))
                            + rng.normal(0, 0.025, (n, 3)), 0, 1)  # fmt: skip
    style[:, 7] = rng.uniform(0, 256, n)
    return shape, style


def box_coverage(x: torch.Tensor, lo: torch.Tensor | float, hi: torch.Tensor | float,
                 width: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """Fraction of the footprint ``[x - width/2, x + width/2]`` inside ``[lo, hi]``."""
    a = x - width / 2
    b = x + width / 2
    inside = torch.minimum(b, torch.as_tensor(hi, dtype=x.dtype)) - torch.maximum(
        a, torch.as_tensor(lo, dtype=x.dtype)
    )
    return (inside / width).clamp(0.0, 1.0)


def periodic_coverage(x: torch.Tensor, period: torch.Tensor | float, on: torch.Tensor | float,
                      width: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """Box-filtered coverage of a square wave that is "on" on ``[k P, k P + on)``.

    Uses the closed-form integral ``I(x) = floor(x/P) on + min(x mod P, on)``, so the result is
    exact for any footprint ``width`` and tends to ``on / P`` as the footprint grows.
    """
    period = torch.as_tensor(period, dtype=x.dtype)
    on = torch.as_tensor(on, dtype=x.dtype)

    def integral(t: torch.Tensor) -> torch.Tensor:
        k = torch.floor(t / period)
        return k * on + torch.minimum(t - k * period, on)

    return ((integral(x + width / 2) - integral(x - width / 2)) / width).clamp(0.0, 1.0)


def _lerp(a: torch.Tensor, b: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    return a + (b - a) * w.unsqueeze(-1)


class NoiseTexture:
    """A tileable noise texture (C, T, T), unit variance per channel, read with ``grid_sample``.

    Channel 0: broad (1-8 cycles per tile); 1: medium (8-32); 2: fine (32-96); 3: 1/f.
    Coordinates are in texels and wrap.
    """

    def __init__(self, seed: int, size: int = 256, device: torch.device | str = "cpu") -> None:
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x0715E]))
        fy = np.fft.fftfreq(size)[:, None] * size
        fx = np.fft.rfftfreq(size)[None, :] * size
        f = np.hypot(fx, fy)
        bands = [(f >= 1) & (f <= 8), (f >= 8) & (f <= 32), (f >= 32) & (f <= 96),
                 (f >= 1) / np.maximum(f, 1.0)]  # fmt: skip
        chans = []
        for band in bands:
            spec = (rng.normal(size=f.shape) + 1j * rng.normal(size=f.shape)) * band
            img = np.fft.irfft2(spec, s=(size, size))
            chans.append((img - img.mean()) / max(img.std(), 1e-12))
        tex = torch.tensor(np.stack(chans), dtype=torch.float32)
        self.size = size
        # One wrapped texel on each side makes bilinear reads across the seam correct.
        self.padded = F.pad(tex[None], (1, 1, 1, 1), mode="circular").to(device)
        self._subsets: dict[tuple[int, ...], torch.Tensor] = {}

    def sample(self, x: torch.Tensor, y: torch.Tensor,
               channels: tuple[int, ...] = (0, 1, 2, 3)) -> torch.Tensor:  # fmt: skip
        """(N, len(channels)) noise at texel coordinates ``x``, ``y`` (N,)."""
        if channels not in self._subsets:
            self._subsets[channels] = self.padded[:, list(channels)].contiguous()
        tex = self._subsets[channels]
        n = self.size
        gx = (torch.remainder(x, n) + 1.0) / (n + 1) * 2 - 1
        gy = (torch.remainder(y, n) + 1.0) / (n + 1) * 2 - 1
        grid = torch.stack([gx, gy], dim=-1).view(1, -1, 1, 2).to(tex.dtype)
        out = F.grid_sample(tex, grid, mode="bilinear", align_corners=True)
        return out[0, :, :, 0].T


def _fade(footprint: torch.Tensor, scale: float) -> torch.Tensor:
    """Amplitude of noise of feature size ``scale`` m seen through a footprint (clamped 0..1)."""
    return (1.0 - footprint / scale).clamp(0.0, 1.0)


def _hash01(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """A deterministic pseudo-random value in [0, 1) per integer triple (float tensors)."""
    h = torch.sin(a * 12.9898 + b * 78.233 + c * 37.719) * 43758.5453
    return h - torch.floor(h)


def shade_facade(style: torch.Tensor, u: torch.Tensor, v: torch.Tensor, du: torch.Tensor,
                 dv: torch.Tensor, front: torch.Tensor,
                 noise: NoiseTexture) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """Albedo (N, 3) and glass coverage (N,) of building walls.

    ``style`` (N, P) rows of the building style; ``u`` metres along the perimeter from the
    front-left corner, ``v`` metres above the ground; ``du``, ``dv`` footprints (m);
    ``front`` (N,) bool, True on the face that looks at the road. Glass is returned at 70% of
    its colour: the renderer adds ``0.3 * coverage * sky`` (the reflected sky of a condition).
    """
    c = BUILDING_COLUMNS

    def col(name: str) -> torch.Tensor:
        return style[:, c[name]]

    def rgb(prefix: str) -> torch.Tensor:
        return style[:, c[prefix + "_r"] : c[prefix + "_b"] + 1]

    gf_h = col("gf_h")
    height = gf_h + (col("floors") - 1) * col("floor_h") + col("parapet")
    nz = noise.sample(u * 6.0 + col("noise_u"), v * 6.0 + col("noise_v"))
    grime = 1.0 + 0.07 * nz[:, 0] * _fade(du, 6.0) + 0.05 * nz[:, 2] * _fade(du, 0.6)
    wall = rgb("wall") * grime.unsqueeze(-1)

    win_u = periodic_coverage(u - col("win_ou"), col("win_pu"), col("win_wu"), du)
    upper = box_coverage(v, gf_h, height - col("parapet"), dv)
    win_v = periodic_coverage(v - gf_h - col("sill"), col("floor_h"), col("win_h"), dv)
    blank = (~front) & (col("blank_sides") > 0.5)
    win = upper * win_u * win_v * (~blank).to(u.dtype)

    shop = front & (col("shop") > 0.5)
    shop_u = periodic_coverage(u - col("win_ou"), col("shop_pu"), col("shop_pu") - 0.7, du)
    shop_win = shop_u * box_coverage(v, 0.45, gf_h - 1.15, dv)
    small_win = win_u * box_coverage(v, 1.0, 2.4, dv) * (~blank).to(u.dtype)
    win = (win + torch.where(shop, shop_win, small_win)).clamp(max=1.0)

    cell_u = torch.floor((u - col("win_ou")) / col("win_pu"))
    cell_v = torch.floor((v - gf_h) / col("floor_h"))
    var = (_hash01(cell_u, cell_v, col("noise_u")) - 0.5) * _fade(du, 1.5)
    glass = rgb("glass") * 0.7 * (1.0 + 0.6 * var).unsqueeze(-1)

    trim = box_coverage(v, height - 0.35, height, dv) + box_coverage(v, gf_h - 0.2, gf_h, dv)
    sign_u = box_coverage(u, col("sign_u0"), col("sign_u0") + col("sign_len"), du)
    sign = sign_u * box_coverage(v, gf_h - 1.05, gf_h - 0.25, dv)
    sign = sign * (front & (col("has_sign") > 0.5)).to(u.dtype)
    letters = periodic_coverage(u - col("sign_u0") - 0.2, 0.42, 0.26, du)
    letters = letters * box_coverage(v, gf_h - 0.85, gf_h - 0.45, dv) * sign_u * sign

    out = _lerp(wall, rgb("trim"), trim.clamp(max=1.0))
    out = _lerp(out, glass, win)
    out = _lerp(out, rgb("sign"), sign)
    out = _lerp(out, rgb("letter"), letters)
    return out.clamp(0.0, 1.0), win * (1.0 - sign)


class FacadeAtlas:
    """Building facades baked once into a texture atlas, read with one ``grid_sample``.

    Each building's unrolled walls (perimeter ``u`` x height ``v``) become one tile with a
    one-texel border, packed on shelves into a (4, HA, WA) texture: albedo and glass coverage,
    box-filtered over the texel (``texel`` metres). Two levels are baked, ``texel`` and
    ``3 * texel``; :meth:`sample` blends them by the sample's footprint (a two-level mip map).
    """

    def __init__(self, style: np.ndarray, perimeter: np.ndarray, front_length: np.ndarray,
                 height: np.ndarray, noise: NoiseTexture, texel: float = 0.2,
                 device: torch.device | str = "cpu") -> None:  # fmt: skip
        self.texel = texel
        self.levels = []
        for size in (texel, 3 * texel):
            self.levels.append(self._bake(style, perimeter, front_length, height, noise, size,
                                          device))  # fmt: skip

    @staticmethod
    def _bake(style, perimeter, front_length, height, noise, texel, device, width=2048):
        n = len(style)
        tw = np.ceil(perimeter / texel).astype(int) + 2
        th = np.ceil(height / texel).astype(int) + 2
        width = max(width, int(tw.max(initial=1)))
        order = np.argsort(-th, kind="stable")
        x0 = np.zeros(n, dtype=int)
        y0 = np.zeros(n, dtype=int)
        x = y = shelf = 0
        for b in order:
            if x + tw[b] > width:
                x, y = 0, y + shelf
                shelf = 0
            x0[b], y0[b] = x, y
            x += tw[b]
            shelf = max(shelf, th[b])
        atlas_h = max(y + shelf, 1)
        atlas = torch.zeros((4, atlas_h, width), dtype=torch.float32)
        f32 = torch.float32
        for b in range(n):
            cols = (torch.arange(tw[b], dtype=f32) - 0.5) * texel
            rows = (torch.arange(th[b], dtype=f32) - 0.5) * texel
            vv, uu = torch.meshgrid(rows, cols, indexing="ij")
            u, v = uu.reshape(-1), vv.reshape(-1)
            st = torch.tensor(style[b], dtype=f32).expand(len(u), -1)
            foot = torch.full_like(u, texel)
            albedo, glass = shade_facade(st, u, v, foot, foot, u < float(front_length[b]), noise)
            tile = torch.cat([albedo, glass[:, None]], 1).T.reshape(4, th[b], tw[b])
            atlas[:, y0[b] : y0[b] + th[b], x0[b] : x0[b] + tw[b]] = tile
        return {
            "atlas": atlas[None].to(device),
            "x0": torch.tensor(x0, dtype=f32, device=device),
            "y0": torch.tensor(y0, dtype=f32, device=device),
            "umax": torch.tensor(perimeter, dtype=f32, device=device),
            "vmax": torch.tensor(height, dtype=f32, device=device),
            "texel": texel,
        }

    def sample(self, owner: torch.Tensor, u: torch.Tensor, v: torch.Tensor,
               footprint: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        """Albedo (N, 3) and glass coverage (N,) of building ``owner`` (N,) at (u, v) (m)."""
        out = []
        for lv in self.levels:
            atlas = lv["atlas"]
            uu = torch.minimum(u.clamp(min=0), lv["umax"][owner])
            vv = torch.minimum(v.clamp(min=0), lv["vmax"][owner])
            x = lv["x0"][owner] + uu / lv["texel"] + 0.5
            y = lv["y0"][owner] + vv / lv["texel"] + 0.5
            gx = x / (atlas.shape[3] - 1) * 2 - 1
            gy = y / (atlas.shape[2] - 1) * 2 - 1
            grid = torch.stack([gx, gy], -1).view(1, -1, 1, 2)
            out.append(F.grid_sample(atlas, grid, mode="bilinear", align_corners=True)[0, :, :, 0])
        w = ((footprint - self.texel) / (2 * self.texel)).clamp(0, 1)
        res = (out[0] + (out[1] - out[0]) * w[None]).T
        return res[:, :3], res[:, 3]


def shade_car(colour: torch.Tensor, v: torch.Tensor, dv: torch.Tensor, roof: torch.Tensor,
              sky_rgb: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """Albedo (N, 3) of car bodies: ``colour`` (N, 3), ``v`` height (m), ``roof`` (N,) bool for
    samples seen over the top edge (rendered on the far inner wall)."""
    glass = box_coverage(v, 0.95, 1.35, dv)
    tyre = box_coverage(v, 0.0, 0.32, dv)
    out = _lerp(colour, 0.6 * torch.tensor([0.12, 0.14, 0.17], dtype=v.dtype, device=v.device)
                + 0.4 * sky_rgb, glass)  # fmt: skip
    out = _lerp(out, torch.full_like(colour, 0.05), tyre)
    return torch.where(roof.unsqueeze(-1), colour * 1.1, out).clamp(0.0, 1.0)


FOLIAGE = torch.tensor(
    [[1.0, 1.0, 1.0], [2.6, 1.1, 0.55], [1.6, 1.05, 1.6]], dtype=torch.float32
)
"""Per-channel multipliers of the summer leaf colour at season 0 (summer), 1 (autumn),
2 (winter: bare, grey-brown)."""


def season_tint(season: float) -> torch.Tensor:
    """(3,) foliage colour multiplier, piecewise linear in ``season`` (0 summer .. 2 winter)."""
    s = float(np.clip(season, 0.0, 2.0))
    i = min(int(s), 1)
    w = s - i
    return FOLIAGE[i] * (1 - w) + FOLIAGE[i + 1] * w


def shade_round(style: torch.Tensor, z: torch.Tensor, crown: torch.Tensor, angle: torch.Tensor,
                noise: NoiseTexture, season: float) -> torch.Tensor:  # fmt: skip
    """Albedo (N, 3) of trees and poles: ``crown`` (N,) True for foliage samples; ``angle``
    (N,) a position around the object (radians) for the foliage texture."""
    c = ROUND_COLUMNS
    trunk = style[:, c["trunk_r"] : c["trunk_b"] + 1]
    leaf = style[:, c["leaf_r"] : c["leaf_b"] + 1] * season_tint(season).to(z.device, z.dtype)
    nz = noise.sample(angle * 12.0 + style[:, c["noise"]], z * 8.0, (1,))
    leaf = leaf * (1.0 + 0.25 * nz)
    return torch.where(crown.unsqueeze(-1), leaf, trunk).clamp(0.0, 1.0)


GRASS = torch.tensor([[0.24, 0.36, 0.14], [0.40, 0.34, 0.17], [0.62, 0.63, 0.62]])
"""Verge colour at season 0 (summer), 1 (autumn), 2 (winter frost)."""


def shade_ground(d: torch.Tensor, phase: torch.Tensor, crossing: torch.Tensor,
                 noise_lo: torch.Tensor, noise_mid: torch.Tensor, fd: torch.Tensor,
                 fs: torch.Tensor, period: float, fine: torch.Tensor,
                 season: float) -> torch.Tensor:  # fmt: skip
    """Albedo (N, 3) of the ground from road coordinates.

    ``d`` signed lateral offset from the nearest road centreline (m); ``phase`` position along the
    road within a marking period, in [0, 1); ``crossing`` 0..1 zebra crossing weight;
    ``noise_lo``/``noise_mid`` smooth unit-variance fields; ``fd``, ``fs`` the footprint across and
    along the road (m); ``period`` length of one centre-line dash period (m); ``fine`` (N,)
    fine-grain noise at the sample; ``season`` 0..2.
    """
    dt, dev = d.dtype, d.device
    ad = d.abs()
    s_along = phase * period
    s_i = min(int(np.clip(season, 0, 2)), 1)
    w = float(np.clip(season, 0, 2)) - s_i
    grass_rgb = (GRASS[s_i] * (1 - w) + GRASS[s_i + 1] * w).to(dev, dt)
    grass = grass_rgb * (1.0 + 0.25 * noise_lo + 0.15 * noise_mid * _fade(fd, 2.0)).unsqueeze(-1)
    grain = 0.06 * fine * _fade(torch.maximum(fd, fs), 0.3)
    asphalt = torch.tensor([0.29, 0.29, 0.30], dtype=dt, device=dev) * (
        1.0 + 0.10 * noise_lo + 0.08 * noise_mid + grain
    ).unsqueeze(-1)
    paving = torch.tensor([0.56, 0.54, 0.51], dtype=dt, device=dev) * (
        1.0 + 0.06 * noise_mid + grain
    ).unsqueeze(-1)
    joints = torch.maximum(periodic_coverage(ad - 5.7, 0.75, 0.05, fd),
                           periodic_coverage(s_along, period / 8, 0.05, fs))
    paving = _lerp(paving, torch.full_like(paving, 0.36), joints)
    kerb = torch.tensor([0.66, 0.66, 0.64], dtype=dt, device=dev).expand_as(paving)
    white = torch.tensor([0.86, 0.86, 0.84], dtype=dt, device=dev).expand_as(paving)

    out = _lerp(grass, paving, box_coverage(ad, 5.7, 8.5, fd))
    out = _lerp(out, kerb, box_coverage(ad, 5.5, 5.7, fd))
    out = _lerp(out, asphalt, box_coverage(ad, -1.0, 5.5, fd))
    centre = box_coverage(d, -0.07, 0.07, fd) * periodic_coverage(s_along, period, period / 2, fs)
    edge = box_coverage(ad, 3.45, 3.58, fd)
    zebra = crossing * periodic_coverage(d + 0.25, 1.0, 0.5, fd) * box_coverage(ad, -1.0, 3.4, fd)
    paint = (centre * (1 - crossing) + edge + zebra).clamp(max=1.0)
    return _lerp(out, white, paint * 0.9).clamp(0.0, 1.0)
