"""Every preparer writes, byte for byte, what it wrote when ``written_digests.json`` was
recorded: each prepares its tiny raw fixture (those of the preparers' own tests), and the SHA-256
of every file under the prepared root (images, ``poses.txt``, ``meta.json``, lock files) and the
target of every link are compared with the recorded ones.

The digests were recorded with the pinned requirements.lock before the preparers shared their
per-sequence scaffold (``writer.write_sequence``). ``meta.json`` names the fixture's absolute
paths; they are hashed with the temporary folder written as ``<tmp>``. A deliberate change of
what a preparer writes re-records the file: the failure lists every differing path with its new
digest.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from robustloc.data.prepare.cambridge import prepare_cambridge
from robustloc.data.prepare.fourseasons import prepare_fourseasons
from robustloc.data.prepare.perturb import perturb_scene
from robustloc.data.prepare.reference import prepare_reference
from robustloc.data.prepare.robotcar import CENTRE_MODEL, prepare_robotcar
from robustloc.data.prepare.sevenscenes import prepare_sevenscenes
from tests.data.prepare import test_cambridge, test_fourseasons, test_robotcar, test_sevenscenes

DIGESTS = Path(__file__).with_name("written_digests.json")
TRAVERSAL = "2014-06-26-08-53-56"

# The perturbed copy goes through torch; another thread count may round its pixels otherwise.
pytestmark = pytest.mark.usefixtures("one_thread")


def _models(folder: Path) -> Path:
    """An SDK camera model whose look-up table shifts every pixel by half a pixel (bilinear)."""
    folder.mkdir(parents=True)
    (folder / f"{CENTRE_MODEL}.txt").write_text("40.0 42.0 39.5 31.5\n")
    rows, cols = np.mgrid[0:test_robotcar.RAW_H, 0:test_robotcar.RAW_W].astype(np.float64)
    lut = np.stack([cols.ravel() + 0.5, rows.ravel()])
    lut.tofile(folder / f"{CENTRE_MODEL}_distortion_lut.bin")
    return folder


def prepare_every_source(tmp: Path) -> Path:
    """The prepared root of every preparer's fixture, one scene each (and a perturbed one)."""
    raw, root = tmp / "raw", tmp / "prepared"
    test_sevenscenes.write_scene(raw / "7scenes", "fixture")
    prepare_sevenscenes(raw / "7scenes", root, image_size=16, progress=False)
    test_cambridge.write_scene(raw / "cambridge", "Fixture")
    prepare_cambridge(raw / "cambridge", root, image_size=9, progress=False)
    for name, seed in ((test_fourseasons.FIRST, 1), (test_fourseasons.SECOND, 2)):
        test_fourseasons.write_recording(raw / "4seasons" / name, seed=seed)
    prepare_fourseasons(raw / "4seasons", root, "4seasons_campus", image_size=32,
                        progress=False)
    test_robotcar.write_traversal(raw / "robotcar" / TRAVERSAL)
    test_robotcar.write_traversal(raw / "robotcar" / "2014-06-26-09-00-00",
                                  ins_start=test_robotcar.image_times()[2] + 10_000)
    prepare_robotcar(raw / "robotcar", root, "loop", image_size=32, progress=False)
    prepare_robotcar(raw / "robotcar", root, "loop_undistorted", [TRAVERSAL], image_size=32,
                     models_dir=_models(raw / "models"), progress=False)
    pkg, poses = test_robotcar._write_reference(raw / "reference", 6, 4)
    prepare_reference(pkg, poses, root, "loop_reference", image_size=16,
                      drop_trailing_images=True, progress=False)
    perturb_scene(root, "loop", "loop_hard", [TRAVERSAL], "hard", severity=2, seed=1,
                  progress=False)
    return root


def digests(root: Path, tmp: Path) -> dict[str, str]:
    """``{path relative to root: SHA-256 of its bytes, or "-> target" of a link}``."""
    out = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = Path(folder) / name
            rel = path.relative_to(root).as_posix()
            if path.is_symlink():
                out[rel] = "-> " + os.readlink(path)
            elif path.is_file():
                data = path.read_bytes()
                if path.suffix != ".png":
                    for prefix in {str(tmp.resolve()), str(tmp)}:
                        data = data.replace(prefix.encode(), b"<tmp>")
                out[rel] = hashlib.sha256(data).hexdigest()
    return dict(sorted(out.items()))


def test_every_preparer_writes_the_recorded_bytes(tmp_path):
    got = digests(prepare_every_source(tmp_path), tmp_path)
    want = json.loads(DIGESTS.read_text())
    differ = {k: got.get(k, "missing") for k in sorted(set(got) | set(want))
              if got.get(k) != want.get(k)}
    assert not differ, f"{DIGESTS.name}: {len(differ)} paths differ: {json.dumps(differ)}"
    assert len(want) > 100
