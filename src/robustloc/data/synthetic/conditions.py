"""Per-traversal conditions: time of day (sun direction, light colour, sky), fog, season, clouds
and traffic density.

Directions are in the world frame (x, y horizontal, z up): the sun azimuth is measured from
+x towards +y. For the RobotCar trajectories (x = northing, y = easting) that is the compass
azimuth, so :func:`solar_position` can be used as is.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Condition:
    """Everything about a traversal's appearance that is not the static town.

    ``fog_distance``: metres over which fog transmittance falls by 1/e (``inf``: none).
    ``season``: 0 summer, 1 autumn, 2 winter (foliage and verge colour).
    ``cloud_cover`` 0..1. ``parked_per_100m``: parked cars per 100 m of kerb;
    ``moving_per_km``: oncoming cars per km of road. ``seed`` places clouds and cars.
    """

    sun_azimuth_deg: float = 135.0
    sun_elevation_deg: float = 40.0
    sun_rgb: RGB = (1.0, 0.95, 0.86)
    sun_intensity: float = 0.8
    ambient_rgb: RGB = (0.62, 0.68, 0.78)
    ambient_intensity: float = 0.5
    sky_zenith_rgb: RGB = (0.30, 0.50, 0.85)
    sky_horizon_rgb: RGB = (0.75, 0.82, 0.90)
    exposure: float = 1.0
    fog_distance: float = math.inf
    fog_rgb: RGB | None = None
    season: float = 0.0
    cloud_cover: float = 0.3
    parked_per_100m: float = 4.0
    moving_per_km: float = 6.0
    seed: int = 0
    extra: dict = field(default_factory=dict, compare=False)

    @property
    def sun_direction(self) -> np.ndarray:
        """(3,) unit vector towards the sun."""
        az = math.radians(self.sun_azimuth_deg)
        el = math.radians(self.sun_elevation_deg)
        return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    @property
    def fog_colour(self) -> RGB:
        return self.fog_rgb if self.fog_rgb is not None else self.sky_horizon_rgb

    def to_dict(self) -> dict:
        d = asdict(self)
        d["fog_distance"] = None if math.isinf(self.fog_distance) else self.fog_distance
        return d


def solar_position(
    day_of_year: int, solar_hour: float, latitude_deg: float = 51.75
) -> tuple[float, float]:
    """(azimuth, elevation) of the sun in degrees, azimuth clockwise from north.

    A standard low-precision model (declination from the day of the year, no equation of
    time): good to about a degree, which is all the lighting needs.
    """
    lat = math.radians(latitude_deg)
    decl = math.radians(23.44) * math.sin(2 * math.pi * (284 + day_of_year) / 365.0)
    hour_angle = math.radians(15.0 * (solar_hour - 12.0))
    sin_el = math.sin(lat) * math.sin(decl) + math.cos(lat) * math.cos(decl) * math.cos(hour_angle)
    el = math.asin(max(-1.0, min(1.0, sin_el)))
    az = math.atan2(
        math.sin(hour_angle),
        math.cos(hour_angle) * math.sin(lat) - math.tan(decl) * math.cos(lat),
    )
    return (math.degrees(az) + 180.0) % 360.0, math.degrees(el)


def _mix(a: RGB, b: RGB, w: float) -> RGB:
    return tuple(float(x + (y - x) * w) for x, y in zip(a, b, strict=True))  # type: ignore[return-value]


def daylight(
    solar_hour: float,
    day_of_year: int = 172,
    latitude_deg: float = 51.75,
    cloud_cover: float = 0.3,
    fog_distance: float = math.inf,
    season: float = 0.0,
    seed: int = 0,
    azimuth_offset_deg: float = 0.0,
    **overrides: float,
) -> Condition:
    """A plausible condition for a time of day: the sun from :func:`solar_position`, light that
    warms and dims as the sun gets low, and clouds that trade direct light for ambient light
    and grey the sky. ``azimuth_offset_deg`` rotates the sun (a world whose "north" is not +x).
    """
    az, el = solar_position(day_of_year, solar_hour, latitude_deg)
    el_c = max(el, 2.0)
    low = float(np.clip(1.0 - (el_c - 2.0) / 25.0, 0.0, 1.0))
    cloud = float(np.clip(cloud_cover, 0.0, 1.0))
    sun_rgb = _mix((1.0, 0.95, 0.86), (1.0, 0.62, 0.34), low)
    zenith = _mix((0.28, 0.48, 0.85), (0.30, 0.36, 0.62), low)
    horizon = _mix((0.74, 0.82, 0.92), (0.96, 0.68, 0.46), low)
    grey = (0.70, 0.72, 0.75)
    zenith = _mix(zenith, grey, cloud * 0.85)
    horizon = _mix(horizon, grey, cloud * 0.8)
    sun_intensity = 0.85 * (1.0 - 0.8 * cloud) * (0.55 + 0.45 * (1 - low))
    ambient = 0.42 + 0.25 * cloud - 0.12 * low
    params = dict(
        sun_azimuth_deg=(az + azimuth_offset_deg) % 360.0,
        sun_elevation_deg=el_c,
        sun_rgb=sun_rgb,
        sun_intensity=sun_intensity,
        ambient_rgb=_mix(zenith, (0.8, 0.8, 0.8), 0.4),
        ambient_intensity=ambient,
        sky_zenith_rgb=zenith,
        sky_horizon_rgb=horizon,
        exposure=1.0,
        fog_distance=fog_distance,
        season=season,
        cloud_cover=cloud,
        seed=seed,
    )
    params.update(overrides)
    return Condition(**params, extra={"solar_hour": solar_hour, "day_of_year": day_of_year})
