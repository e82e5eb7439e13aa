"""A pose-free pretraining corpus: frames and per-pixel class labels of procedural towns that no
built-in scene uses.

The corpus stands in for ImageNet where no ImageNet weights can be had: a trunk is pretrained on
it for semantic segmentation (:data:`~robustloc.data.synthetic.renderer.LABELS`), a task that
involves no camera pose, and then fine-tuned on a scene's poses.

Disjointness from every scene a table tests on is by construction and checked:

- the corpus towns are drawn from their own random domain (:data:`CORPUS_DOMAIN` in the road's
  ``SeedSequence``, where the built-in scenes use ``0x100B`` and ``0x20BC``) and their own town
  seeds (``CORPUS_SEED_BASE + k``), so no corpus road or building layout is a built-in one;
- :func:`layout_fingerprint` hashes a town's road and buildings; :func:`check_disjoint` compares
  every corpus town's fingerprint with those of the built-in scenes at the world seeds given,
  and raises when any is shared.

Town ``k`` of a corpus of ``n`` towns is held out for the pretraining task's own score when
``k >= n - held_out``. Each town is one ``town-<k>.npz`` (``images`` uint8 (F, H, W, 3),
``labels`` uint8 (F, H, W), ``frames`` int64 (F,) indices into the drive) under
``<root>/corpus-<hash>/``, written atomically, so an interrupted render resumes town by town;
``<hash>`` is :meth:`CorpusSpec.digest`, the content hash of everything that determines the
files.
"""

from __future__ import annotations

import datetime as dt
import functools
import hashlib
import io
import json
import os
import zlib
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from robustloc.atomic import atomic_write
from robustloc.data.synthetic.conditions import daylight
from robustloc.data.synthetic.drives import procedural_drive
from robustloc.data.synthetic.generate import GENERATOR_VERSION, RenderSettings
from robustloc.data.synthetic.renderer import Renderer
from robustloc.data.synthetic.road import procedural_loop
from robustloc.data.synthetic.scenes import OXFORD, SPLITS, ScenePlan, SequencePlan, plan_scene
from robustloc.data.synthetic.town import KeepOut, Town, build_town
from robustloc.data.synthetic.traffic import draw_traffic

__all__ = ["CORPUS_DOMAIN", "CorpusSpec", "check_disjoint", "layout_fingerprint",
           "load_corpus", "render_corpus"]

#: The corpus roads' random domain (built-in scenes: 0x100B synth_loop, 0x20BC synth_robotcar).
CORPUS_DOMAIN = 0xC0705
#: Town seeds of the corpus start here; built-in scenes use the world seed (0 by default).
CORPUS_SEED_BASE = 1_000_003


@dataclass(frozen=True)
class CorpusSpec:
    """What a corpus holds: ``towns`` towns, ``frames`` labelled frames of each (spread evenly
    over one drive round the town), rendered at ``image_size`` px (short side) and ``aspect``,
    from corpus seed ``seed``; the last ``held_out`` towns score the pretraining task."""

    towns: int = 8
    frames: int = 240
    image_size: int = 64
    aspect: float = 4.0 / 3.0
    seed: int = 0
    held_out: int = 1

    def __post_init__(self) -> None:
        if self.towns < 2 or not 1 <= self.held_out < self.towns:
            raise ValueError(f"corpus: need towns >= 2 and 1 <= held_out < towns, got towns="
                             f"{self.towns}, held_out={self.held_out}")
        if self.frames < 1 or self.image_size < 16:
            raise ValueError(f"corpus: need frames >= 1 and image_size >= 16, got frames="
                             f"{self.frames}, image_size={self.image_size}")

    def digest(self) -> str:
        """Content hash of the corpus files (the spec and the renderer's version)."""
        text = json.dumps({**asdict(self), "generator": GENERATOR_VERSION}, sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:12]

    def folder(self, root: str | os.PathLike) -> Path:
        return Path(root) / f"corpus-{self.digest()}"


def _town_rng(spec: CorpusSpec, k: int, purpose: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([spec.seed, CORPUS_DOMAIN, k, purpose]))


def corpus_town(spec: CorpusSpec, k: int) -> ScenePlan:
    """The plan of corpus town ``k``: its own road length, corner count and town seed, one drive
    under a random daylight condition (hour, clouds, fog, season), and its traffic."""
    shape = _town_rng(spec, k, 0)
    road = procedural_loop(_town_rng(spec, k, 1), length=float(shape.uniform(700.0, 1300.0)),
                           corners=int(shape.integers(5, 10)))  # fmt: skip
    start = dt.datetime(2024, 3, 1, tzinfo=dt.timezone.utc) + dt.timedelta(days=k)
    drive = procedural_drive(road, _town_rng(spec, k, 2), start)
    town = build_town(road, CORPUS_SEED_BASE + spec.seed * 10_000 + k,
                      [KeepOut(drive.poses[::3, :2, 3], 6.5)])
    cond = daylight(float(shape.uniform(8.0, 18.0)), int(shape.integers(60, 300)), OXFORD[0],
                    cloud_cover=float(shape.uniform(0.1, 0.9)),
                    fog_distance=float(shape.choice([np.inf, shape.uniform(150.0, 900.0)])),
                    season=float(shape.uniform(0.0, 1.0)),
                    seed=zlib.crc32(f"corpus:{spec.seed}:{k}".encode()))  # fmt: skip
    traffic = draw_traffic(town, _town_rng(spec, k, 3), 4.0, 6.0,
                           [KeepOut(drive.poses[:, :2, 3], 1.4)])
    traffic = traffic.drop_close_to(drive.poses[:, :2, 3], drive.times)
    return ScenePlan(f"corpus-{k}", town.seed, town, [SequencePlan("drive", cond, drive, traffic)],
                     {"road": "procedural corpus loop", "length_m": round(road.length, 1)})


def layout_fingerprint(town: Town) -> str:
    """A hash of a town's layout: its road centreline and its buildings' footprints, rounded to
    centimetres (two towns with the same fingerprint are the same place)."""
    digest = hashlib.sha1()
    for arr in (town.road.points, town.building_corners, town.origin):
        digest.update(np.round(np.asarray(arr, dtype=np.float64), 2).tobytes())
    return digest.hexdigest()


@functools.cache
def _builtin_fingerprint(scene: str, seed: int) -> str:
    # A built-in scene's plan is a function of its name and seed alone; planning one takes
    # about a second, and every pretraining checks its corpus against all of them.
    return layout_fingerprint(plan_scene(scene, seed, procedural=True).town)


def check_disjoint(spec: CorpusSpec, world_seeds: Iterable[int] = (0,),
                   scenes: Iterable[str] = tuple(SPLITS)) -> None:  # fmt: skip
    """Raise ``ValueError`` if any corpus town has the layout of a built-in scene at any of
    ``world_seeds`` (``synth_robotcar`` procedurally: the real trajectories are RobotCar's)."""
    builtin = {_builtin_fingerprint(scene, seed): f"{scene} (seed {seed})"
               for seed in world_seeds for scene in scenes}
    for k in range(spec.towns):
        fp = layout_fingerprint(corpus_town(spec, k).town)
        if fp in builtin:
            raise ValueError(f"corpus town {k} has the layout of {builtin[fp]}")


def _render_town(spec: CorpusSpec, k: int, device: str | None) -> dict[str, np.ndarray]:
    plan = corpus_town(spec, k)
    seq = plan.sequences[0]
    drive = seq.drive
    frames = np.linspace(0, len(drive) - 1, spec.frames).round().astype(np.int64)
    settings = RenderSettings(spec.image_size, spec.aspect, device=device)
    renderer = Renderer(plan.town, settings.camera(), device=device)
    images, labels = [], []
    for lo in range(0, len(frames), settings.batch_size):
        chunk = frames[lo:lo + settings.batch_size]
        img, lab = renderer.render_float(drive.poses[chunk], seq.condition, seq.traffic,
                                         drive.times[chunk], drive.ground_z[chunk],
                                         with_labels=True)  # fmt: skip
        images.append((img * 255.0 + 0.5).to(torch.uint8).cpu().numpy())
        labels.append(lab.cpu().numpy())
    return {"images": np.concatenate(images), "labels": np.concatenate(labels), "frames": frames}


def render_corpus(root: str | os.PathLike, spec: CorpusSpec, device: str | None = "cpu",
                  progress: Callable[[int, int], None] | None = None) -> Path:  # fmt: skip
    """Render the corpus under ``root`` (cached: towns already written are kept) and return its
    folder. ``progress(done, total)`` is called after each town."""
    folder = spec.folder(root)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write(folder / "spec.json", json.dumps({**asdict(spec), "digest": spec.digest(),
                                                   "generator": GENERATOR_VERSION}, indent=1))
    for k in range(spec.towns):
        path = folder / f"town-{k}.npz"
        if not path.is_file():
            arrays = _render_town(spec, k, device)
            buffer = io.BytesIO()
            np.savez_compressed(buffer, **arrays)
            atomic_write(path, buffer.getvalue())
        if progress is not None:
            progress(k + 1, spec.towns)
    return folder


def load_corpus(root: str | os.PathLike, spec: CorpusSpec) -> dict[str, dict[str, np.ndarray]]:
    """``{"train": {...}, "held_out": {...}}``, each ``images`` (F, H, W, 3) uint8 and
    ``labels`` (F, H, W) uint8, from a corpus that :func:`render_corpus` wrote."""
    folder = spec.folder(root)
    parts: dict[str, list[dict[str, np.ndarray]]] = {"train": [], "held_out": []}
    for k in range(spec.towns):
        path = folder / f"town-{k}.npz"
        try:
            with np.load(path) as data:
                arrays = {name: data[name] for name in ("images", "labels")}
        except (OSError, KeyError, ValueError) as err:
            raise ValueError(f"{path}: not a corpus town file ({err}); render the corpus "
                             "again (robustloc-pretrain renders it)") from None
        parts["held_out" if k >= spec.towns - spec.held_out else "train"].append(arrays)
    return {name: {key: np.concatenate([a[key] for a in items])
                   for key in ("images", "labels")} for name, items in parts.items()}
