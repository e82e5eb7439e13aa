"""The built-in scenes: which town, which traversals, under which conditions.

``synth_loop``       procedural ~1 km loop; train ``train_a`` (09:00), ``train_b`` (15:30);
                     test ``test_a`` (11:00), ``test_b`` (13:30): sun directions, fog and season
                     inside the range the training days span.
``synth_loop_hard``  the same town and training days; test ``test_relit`` (19:20, a low
                     evening sun from outside the training directions, warm light) and
                     ``test_fog`` (noon in thick fog, 60 m, overcast).
``synth_robotcar``   the four RobotCar Loop traversals of the paper's split (train the
                     2014-06-26 mornings, test the 2014-06-23 afternoons), the sun placed for
                     each recording's date and time in Oxford. Along the real trajectories when
                     they are given (``$ROBUSTLOC_ROBOTCAR_POSES`` or ``trajectory_dir``: a
                     folder of ``<name>_tR.txt`` / ``_tq.txt`` from the RobotCar download), else
                     along a procedural RobotCar-like loop at Oxford's UTM coordinates.

Everything is a deterministic function of the world seed, the scene and the sequence name (a
sequence of the same name is the same traversal in every scene of the same town).
"""

from __future__ import annotations

import datetime as dt
import math
import os
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from robustloc.data.poses import read_pose_file
from robustloc.data.synthetic.conditions import Condition, daylight
from robustloc.data.synthetic.drives import Drive, drive_from_poses, procedural_drive
from robustloc.data.synthetic.road import Polyline, centreline_from_positions, procedural_loop
from robustloc.data.synthetic.town import LANE_OFFSET, KeepOut, Town, build_town
from robustloc.data.synthetic.traffic import Traffic, draw_traffic

SPLITS: dict[str, tuple[list[str], list[str]]] = {
    "synth_loop": (["train_a", "train_b"], ["test_a", "test_b"]),
    "synth_loop_hard": (["train_a", "train_b"], ["test_relit", "test_fog"]),
    "synth_robotcar": (
        ["2014-06-26-08-53-56", "2014-06-26-09-24-58"],
        ["2014-06-23-15-36-04", "2014-06-23-15-41-25"],
    ),
}
"""Train and test sequences of each built-in scene (the Hydra data configs use the same)."""

OXFORD = (51.75, -1.26)
"""Latitude, longitude (degrees) used to place the sun for the RobotCar recordings."""

# Loop conditions: (solar hour, cloud cover, fog distance m, season); day 172 (21 June).
_LOOP_DAYS = {
    "train_a": (9.0, 0.25, 600.0, 0.0),
    "train_b": (15.5, 0.55, 300.0, 0.6),
    "test_a": (11.0, 0.35, 450.0, 0.2),
    "test_b": (13.5, 0.45, 380.0, 0.4),
    "test_relit": (19.33, 0.2, 500.0, 0.3),
    "test_fog": (12.0, 0.9, 60.0, 0.3),
}
_LOOP_ORDER = list(_LOOP_DAYS)


@dataclass
class SequencePlan:
    """One traversal to render."""

    name: str
    condition: Condition
    drive: Drive
    traffic: Traffic


@dataclass
class ScenePlan:
    """A scene: the town and its traversals, plus a description for ``meta.json``."""

    scene: str
    seed: int
    town: Town
    sequences: list[SequencePlan]
    source: dict = field(default_factory=dict)

    def sequence(self, name: str) -> SequencePlan:
        for s in self.sequences:
            if s.name == name:
                return s
        raise KeyError(f"scene {self.scene} has no sequence {name!r}")


def sequence_rng(seed: int, name: str, purpose: int) -> np.random.Generator:
    """The random stream of one purpose (drive, traffic, ...) of a named sequence."""
    return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(name.encode()), purpose]))


#: Where a procedural ``synth_robotcar`` lies: Oxford's UTM northing / easting, like the real Loop.
OXFORD_UTM = np.array([5735900.0, 620150.0, 0.0])


def default_trajectory_dir() -> Path | None:
    """The real RobotCar Loop trajectories named by ``$ROBUSTLOC_ROBOTCAR_POSES``, or None."""
    value = os.environ.get("ROBUSTLOC_ROBOTCAR_POSES")
    return Path(value) if value else None


def _find_pose_file(folder: Path, name: str) -> Path:
    for suffix in ("_tR.txt", "_tq.txt"):
        path = folder / f"{name}{suffix}"
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"{folder}: no trajectory {name}_tR.txt or {name}_tq.txt (set ROBUSTLOC_ROBOTCAR_POSES "
        "or pass --trajectory-dir)"
    )


def _recording_time(name: str) -> dt.datetime | None:
    """The local start time encoded in a RobotCar-style name ``YYYY-MM-DD-HH-MM-SS``."""
    try:
        return dt.datetime.strptime(name[:19], "%Y-%m-%d-%H-%M-%S")
    except ValueError:
        return None


def _loop_plan(seed: int, names: list[str], scene: str) -> ScenePlan:
    road = procedural_loop(np.random.default_rng(np.random.SeedSequence([seed, 0x100B])))
    drives = {}
    for name in _LOOP_ORDER:
        hour = _LOOP_DAYS[name][0]
        start = dt.datetime(2024, 6, 21, tzinfo=dt.timezone.utc) + dt.timedelta(
            days=_LOOP_ORDER.index(name), hours=hour)  # fmt: skip
        drives[name] = procedural_drive(road, sequence_rng(seed, name, 1), start)
    # The town and the parked cars keep clear of every loop traversal, so that the loop scenes
    # share one town and their common sequences are identical.
    paths = [d.poses[::3, :2, 3] for d in drives.values()]
    town = build_town(road, seed, [KeepOut(np.concatenate(paths), 6.5)])
    car_keep = [KeepOut(np.concatenate([d.poses[:, :2, 3] for d in drives.values()]), 1.4)]
    plans = []
    for name in names:
        hour, cloud, fog, season = _LOOP_DAYS[name]
        cond = daylight(hour, 172, OXFORD[0], cloud_cover=cloud, fog_distance=fog,
                        season=season, seed=zlib.crc32(f"{seed}:{name}".encode()))  # fmt: skip
        if name == "test_fog":
            cond = _fogged(cond)
        traffic = draw_traffic(town, sequence_rng(seed, name, 2), 4.0, 6.0, car_keep)
        d = drives[name]
        plans.append(SequencePlan(name, cond, d, traffic.drop_close_to(d.poses[:, :2, 3], d.times)))
    return ScenePlan(scene, seed, town, plans, {"road": "procedural loop",
                                                "length_m": round(road.length, 1)})  # fmt: skip


def _fogged(cond: Condition) -> Condition:
    """Thick fog: grey, flat light."""
    grey = (0.72, 0.73, 0.74)
    return replace(cond, fog_rgb=grey, sky_horizon_rgb=grey, sky_zenith_rgb=(0.66, 0.67, 0.69))


def _recording_condition(seed: int, name: str, k: int) -> tuple[Condition, dt.datetime]:
    """The light of the ``k``-th recording ``name`` and its UTC start: the sun for the date and
    time in a RobotCar-style name (British Summer Time), else a random summer day."""
    when = _recording_time(name)
    rng = sequence_rng(seed, name, 3)
    if when is not None:
        utc = when - dt.timedelta(hours=1)
        start = utc.replace(tzinfo=dt.timezone.utc)
        doy = when.timetuple().tm_yday
        hour = utc.hour + utc.minute / 60 + OXFORD[1] / 15.0
    else:
        doy, hour = 172, float(rng.uniform(8.5, 17.0))
        start = dt.datetime(2024, 6, 21, tzinfo=dt.timezone.utc) + dt.timedelta(days=k)
    cond = daylight(hour, doy, OXFORD[0], cloud_cover=float(rng.uniform(0.15, 0.6)),
                    fog_distance=float(rng.uniform(450.0, 800.0)), season=0.1,
                    seed=zlib.crc32(f"{seed}:{name}".encode()))  # fmt: skip
    return cond, start


def _procedural_recordings_plan(seed: int, scene: str, names: list[str]) -> ScenePlan:
    """A procedural loop at Oxford's UTM coordinates driven once per recording ``names``, under
    each recording's light: a stand-in for the real trajectories that needs no download."""
    road = procedural_loop(np.random.default_rng(np.random.SeedSequence([seed, 0x20BC])))
    starts = {name: _recording_condition(seed, name, k) for k, name in enumerate(names)}
    drives = {name: procedural_drive(road, sequence_rng(seed, name, 1), start, origin=OXFORD_UTM)
              for name, (_, start) in starts.items()}
    local = {name: d.poses[:, :2, 3] - OXFORD_UTM[:2] for name, d in drives.items()}
    town = build_town(road, seed, [KeepOut(np.concatenate([p[::3] for p in local.values()]), 6.5)],
                      origin=OXFORD_UTM)
    car_keep = [KeepOut(np.concatenate(list(local.values())), 1.4)]
    plans = []
    for name, d in drives.items():
        traffic = draw_traffic(town, sequence_rng(seed, name, 2), 4.0, 6.0, car_keep)
        plans.append(SequencePlan(name, starts[name][0], d,
                                  traffic.drop_close_to(local[name], d.times)))
    return ScenePlan(scene, seed, town, plans, {"road": "procedural RobotCar-like loop",
                                                "length_m": round(road.length, 1),
                                                "origin": OXFORD_UTM.tolist()})  # fmt: skip


def _trajectory_plan(
    seed: int, scene: str, files: dict[str, Path], reference: str | None = None
) -> ScenePlan:
    """A town built around pose-file trajectories, rendered along each of them."""
    poses = {name: read_pose_file(path) for name, path in files.items()}
    ref = reference or next(iter(poses))
    ref_xy = poses[ref][:, :2, 3]
    origin = np.array([round(float(ref_xy[:, 0].mean())), round(float(ref_xy[:, 1].mean())), 0.0])
    # The driven path is in the right-hand lane: the centreline lies LANE_OFFSET to its left.
    path = centreline_from_positions(ref_xy - origin[:2], spacing=1.0)
    road = Polyline(path.points + LANE_OFFSET * path.normal, path.closed)
    road = centreline_from_positions(road.points, spacing=0.5, smooth_m=0.0)
    paths = np.concatenate([p[::3, :2, 3] - origin[:2] for p in poses.values()])
    town = build_town(road, seed, [KeepOut(paths, 6.5)], origin=origin)
    car_keep = [KeepOut(paths, 1.4)]
    plans = []
    for k, (name, pose) in enumerate(poses.items()):
        cond, start = _recording_condition(seed, name, k)
        drive = drive_from_poses(pose, start)
        traffic = draw_traffic(town, sequence_rng(seed, name, 2), 4.0, 6.0, car_keep)
        local_xy = pose[:, :2, 3] - origin[:2]
        plans.append(SequencePlan(name, cond, drive, traffic.drop_close_to(local_xy, drive.times)))
    source = {"road": "trajectory files", "reference": ref, "origin": origin.tolist(),
              "files": {n: str(p) for n, p in files.items()}}
    return ScenePlan(scene, seed, town, plans, source)


def plan_scene(
    scene: str,
    seed: int = 0,
    trajectory_dir: str | os.PathLike | None = None,
    trajectories: list[str | os.PathLike] | None = None,
    procedural: bool = False,
) -> ScenePlan:
    """The plan of a built-in scene, or of a custom scene along ``trajectories`` (pose files
    in the ``_tR``/``_tq`` formats; one sequence per file, named by its stem). ``procedural``:
    ``synth_robotcar`` drives procedural Loop recordings even where ``trajectory_dir`` or
    ``$ROBUSTLOC_ROBOTCAR_POSES`` names real ones (results that need no file from elsewhere)."""
    if trajectories:
        files = {}
        for t in trajectories:
            path = Path(t)
            if not path.is_file():
                raise FileNotFoundError(f"{path}: trajectory file not found")
            stem = path.name
            for suffix in ("_tR.txt", "_tq.txt", ".txt"):
                if stem.endswith(suffix):
                    stem = stem[: -len(suffix)]
                    break
            files[stem] = path
        return _trajectory_plan(seed, scene, files)
    if scene not in SPLITS:
        raise ValueError(
            f"unknown synthetic scene {scene!r}: expected one of {sorted(SPLITS)} "
            "(or give trajectory files for a custom scene)"
        )
    train, test = SPLITS[scene]
    if scene == "synth_robotcar":
        folder = Path(trajectory_dir) if trajectory_dir else default_trajectory_dir()
        if folder is None or procedural:
            return _procedural_recordings_plan(seed, scene, train + test)
        if not folder.is_dir():
            raise FileNotFoundError(
                f"{folder}: RobotCar trajectory folder not found (set ROBUSTLOC_ROBOTCAR_POSES "
                "or pass --trajectory-dir)"
            )
        files = {name: _find_pose_file(folder, name) for name in train + test}
        return _trajectory_plan(seed, scene, files, reference=train[0])
    return _loop_plan(seed, train + test, scene)


def describe(plan: ScenePlan) -> str:
    """A short human-readable summary of a plan."""
    lines = [f"{plan.scene}: {len(plan.town.building_corners)} buildings, "
             f"{len(plan.town.round_centre)} trees/poles, {len(plan.town.stubs)} side streets, "
             f"road {plan.town.road.length:.0f} m"]  # fmt: skip
    for s in plan.sequences:
        c = s.condition
        fog = "no fog" if math.isinf(c.fog_distance) else f"fog {c.fog_distance:.0f} m"
        lines.append(f"  {s.name}: {len(s.drive)} frames, sun az {c.sun_azimuth_deg:.0f} el "
                     f"{c.sun_elevation_deg:.0f} deg, {fog}, clouds {c.cloud_cover:.2f}, "
                     f"season {c.season:.1f}, {len(s.traffic.parked_corners)} parked / "
                     f"{len(s.traffic.moving_s0)} oncoming cars")  # fmt: skip
    return "\n".join(lines)
