"""A corpus of malformed inputs, each tried as a user would meet it through a command.

Every case asserts that the command fails with a non-zero exit status, that its error is one line
naming the file, key or value at fault (no traceback), and that no file that existed before the
command changed. Commands run in-process through their console-script entry points (the exit
status is the return value or the ``SystemExit`` code), so that the corpus stays fast; the Hydra
apps run in-process as well, their process-wide state put back after each case.
"""

from __future__ import annotations

import hashlib
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from tests.helpers import run_hydra_app

pytestmark = pytest.mark.usefixtures("one_thread")

TINY = ["debug=test", "trainer.max_steps=1", "trainer.limit_val_batches=1",
        "trainer.limit_test_batches=1", "trainer.num_sanity_val_steps=0", "logger=none"]


def _status(call: Callable[[], object]) -> int:
    try:
        result = call()
    except SystemExit as done:
        return done.code if isinstance(done.code, int) else 1
    return result if isinstance(result, int) else 0


def _prepare(*args: str) -> int:
    from robustloc.data.prepare.command import main

    return _status(lambda: main(list(args)))


def _tables(*args: str) -> int:
    from robustloc.paper.tables import main

    return _status(lambda: main(list(args)))


def _stream(*args: str) -> int:
    from robustloc.inference.stream_cli import main

    return _status(lambda: main(list(args)))


def _convert(*args: str) -> int:
    from robustloc.training.convert import main

    return _status(lambda: main(list(args)))


def _hydra(module: str, name: str, run_dir: Path, *args: str) -> int:
    """A Hydra app in this process (:func:`tests.helpers.run_hydra_app`) from the run folder's
    parent: its exit status."""
    import importlib

    return run_hydra_app(importlib.import_module(module).main, *args, cwd=run_dir.parent,
                         name=name)


def _train(root: Path, run_dir: Path, *args: str) -> int:
    return _hydra("robustloc.training.train", "robustloc-train", run_dir, f"data_root={root}",
                  *TINY, f"run_dir={run_dir}", f"hydra.run.dir={run_dir}", *args)


def _eval(root: Path, run_dir: Path, *args: str) -> int:
    return _hydra("robustloc.training.evaluate", "robustloc-eval", run_dir, f"data_root={root}",
                  *TINY, f"run_dir={run_dir}", f"hydra.run.dir={run_dir}", *args)


def _poses_file(root: Path) -> Path:
    return root / "synth_loop" / "train_a" / "poses.txt"


def _edit_row(path: Path, row: int, edit: Callable[[list[str]], list[str]]) -> None:
    lines = path.read_text().splitlines()
    lines[row] = " ".join(edit(lines[row].split()))
    path.write_text("\n".join(lines) + "\n")


def _stretch(values: list[str]) -> list[str]:
    """Scale the first column of R by 1.1: not a rotation any more."""
    out = list(values)
    for k in (1, 5, 9):
        out[k] = repr(1.1 * float(out[k]))
    return out


def _checkpoint(path: Path) -> Path:
    torch.save({"state_dict": {"model.w": torch.zeros(3)}, "pose_stats": {}}, path)
    return path


def _truncated(path: Path) -> Path:
    full = _checkpoint(path.with_name("full.ckpt")).read_bytes()
    path.write_bytes(full[: len(full) // 2])
    return path


def _raw_robotcar(tmp: Path, stamps: bytes) -> Path:
    trav = tmp / "raw" / "2014-06-26-08-53-56"
    (trav / "stereo" / "centre").mkdir(parents=True)
    (trav / "gps").mkdir()
    (trav / "stereo.timestamps").write_bytes(stamps)
    (trav / "gps" / "ins.csv").write_text("timestamp,ins_status,northing\n")
    return tmp / "raw"


def _mixed_sizes(root: Path) -> None:
    """Every other image of every sequence 40 x 32 instead of 32 x 32: any window meets one."""
    for image in sorted(root.glob("synth_loop/*/images/*.png"))[::2]:
        Image.fromarray(np.zeros((40, 32, 3), dtype=np.uint8)).save(image)


# (name, setup(tmp, data) -> None or extra args, run(tmp, data, extra) -> status,
#  what the one error line must contain)
CASES: list[tuple[str, Callable, Callable, str]] = [
    # robustloc-prepare
    ("prepare: raw RobotCar folder missing", lambda t, d: None,
     lambda t, d, x: _prepare("robotcar", str(t / "nowhere"), "--root", str(t / "out"),
                                 "--scene", "s", "--no-progress"), "nowhere"),
    ("prepare: binary stereo.timestamps", lambda t, d: _raw_robotcar(t, b"\x89PNG\x00\xff\xfe"),
     lambda t, d, x: _prepare("robotcar", str(x), "--root", str(t / "out"), "--scene", "s",
                                 "--no-progress"), "stereo.timestamps:1"),
    ("prepare: malformed stereo.timestamps line",
     lambda t, d: _raw_robotcar(t, b"1403774036000000 1\nnot a line\n"),
     lambda t, d, x: _prepare("robotcar", str(x), "--root", str(t / "out"), "--scene", "s",
                                 "--no-progress"), "stereo.timestamps:2"),
    ("prepare: raw 4Seasons folder missing", lambda t, d: None,
     lambda t, d, x: _prepare("4seasons", str(t / "no4s"), "--root", str(t / "out"),
                                 "--scene", "s", "--no-progress"), "no4s"),
    ("prepare: perturb severity out of range", lambda t, d: None,
     lambda t, d, x: _prepare("perturb", "--root", str(d), "--scene", "synth_loop",
                                 "--sequences", "test_a", "--severity", "9"), "9"),
    ("prepare: perturb of a scene that is not there", lambda t, d: None,
     lambda t, d, x: _prepare("perturb", "--root", str(d), "--scene", "no_scene",
                                 "--sequences", "test_a", "--no-progress"), "no_scene"),
    ("prepare: unknown synthetic scene", lambda t, d: None,
     lambda t, d, x: _prepare("synthetic", "--root", str(t / "out"), "--scene", "atlantis"),
     "atlantis"),
    ("prepare: synthetic trajectory file missing", lambda t, d: None,
     lambda t, d, x: _prepare("synthetic", "--root", str(t / "out"), "--scene", "mine",
                                 "--trajectory", str(t / "none_tR.txt")), "none_tR.txt"),
    ("prepare: reference images without their folder", lambda t, d: None,
     lambda t, d, x: _prepare("reference", str(t), str(t / "noposes"), "--root",
                                 str(t / "out"), "--scene", "s", "--no-progress"),
     "stereo/centre_128"),
    ("prepare: negative image size", lambda t, d: None,
     lambda t, d, x: _prepare("robotcar", str(t), "--image-size", "abc", "--scene", "s"),
     "abc"),
    # robustloc-tables
    ("tables: sweeps folder missing", lambda t, d: None,
     lambda t, d, x: _tables("--sweeps", str(t / "nosweeps"), "--out", str(t / "tables")),
     "nosweeps"),
    ("tables: --out is a file", lambda t, d: (t / "file.txt").write_text("keep me\n"),
     lambda t, d, x: _tables("--sweeps", str(t), "--out", str(t / "file.txt")), "file.txt"),
    ("tables: unknown scale", lambda t, d: None,
     lambda t, d, x: _tables("--sweeps", str(t), "--out", str(t / "o"), "--scale", "huge"),
     "huge"),
    # robustloc-stream
    ("stream: checkpoint missing", lambda t, d: None,
     lambda t, d, x: _stream("--checkpoint", str(t / "absent.ckpt"), "--input", str(d),
                                "--out", str(t / "o.tum")), "absent.ckpt"),
    ("stream: zero-byte checkpoint", lambda t, d: _zero(t),
     lambda t, d, x: _stream("--checkpoint", str(x), "--config", str(_yaml(t)), "--input",
                                str(d), "--out", str(t / "o.tum")), "zero.ckpt"),
    ("stream: truncated checkpoint", lambda t, d: _truncated(t / "half.ckpt"),
     lambda t, d, x: _stream("--checkpoint", str(x), "--config", str(_yaml(t)), "--input",
                                str(d), "--out", str(t / "o.tum")), "half.ckpt"),
    ("stream: zero frames per window", lambda t, d: None,
     lambda t, d, x: _stream("--checkpoint", "c.ckpt", "--input", str(d), "--out", "o",
                                "--n-frames", "0"), "0"),
    ("stream: image size 0", lambda t, d: None,
     lambda t, d, x: _stream("--checkpoint", "c.ckpt", "--input", str(d), "--out", "o",
                                "--image-size", "0"), "0"),
    ("stream: config is not YAML", lambda t, d: _bad_yaml(t),
     lambda t, d, x: _stream("--checkpoint", str(_checkpoint(t / "c.ckpt")), "--config",
                                str(x), "--input", str(d), "--out", str(t / "o.tum")),
     "bad.yaml"),
    # robustloc-train
    ("train: data root missing", lambda t, d: None,
     lambda t, d, x: _train(t / "noroot", t / "run"), "noroot"),
    ("train: rotation not orthonormal",
     lambda t, d: _edit_row(_poses_file(d), 3, _stretch),
     lambda t, d, x: _train(d, t / "run"), "poses.txt: row 4"),
    ("train: poses.txt row with a missing number",
     lambda t, d: _edit_row(_poses_file(d), 2, lambda v: v[:-1]),
     lambda t, d, x: _train(d, t / "run"), "poses.txt:3"),
    ("train: poses.txt with a word for a number",
     lambda t, d: _edit_row(_poses_file(d), 1, lambda v: [*v[:5], "north", *v[6:]]),
     lambda t, d, x: _train(d, t / "run"), "poses.txt:2"),
    ("train: zero frames per window", lambda t, d: None,
     lambda t, d, x: _train(d, t / "run", "data.n_frames=0"), "data.n_frames"),
    ("train: image size 0", lambda t, d: None,
     lambda t, d, x: _train(d, t / "run", "data.image_size=0"), "data.image_size"),
    ("train: grid graph at 32 px", lambda t, d: None,
     lambda t, d, x: _train(d, t / "run", "graph=grid"), "data.image_size"),
    ("train: a single-frame baseline at 8 px", lambda t, d: None,
     lambda t, d, x: _train(d, t / "run", "model=geoposenet", "data.n_frames=1",
                               "data.image_size=8"), "too small for PoseNet (at least 16 px"),
    ("train: images of mixed sizes", lambda t, d: _mixed_sizes(d),
     lambda t, d, x: _train(d, t / "run", "data.frame_store=false"), "meta.json says"),
    ("train: resume from a zero-byte checkpoint", lambda t, d: _zero(t),
     lambda t, d, x: _train(d, t / "run", f"ckpt_path={x}"), "zero.ckpt"),
    ("train: negative validation fraction", lambda t, d: None,
     lambda t, d, x: _train(d, t / "run", "data.val_fraction=-0.5"), "data.val_fraction"),
    # robustloc-eval
    ("eval: no checkpoint given", lambda t, d: None,
     lambda t, d, x: _eval(d, t / "run"), "ckpt_path"),
    ("eval: checkpoint missing", lambda t, d: None,
     lambda t, d, x: _eval(d, t / "run", f"ckpt_path={t / 'gone.ckpt'}"), "gone.ckpt"),
    ("eval: zero-byte checkpoint", lambda t, d: _zero(t),
     lambda t, d, x: _eval(d, t / "run", f"ckpt_path={x}"), "zero.ckpt"),
    ("eval: truncated checkpoint", lambda t, d: _truncated(t / "half.ckpt"),
     lambda t, d, x: _eval(d, t / "run", f"ckpt_path={x}"), "half.ckpt"),
    # robustloc-convert
    ("convert: source file missing", lambda t, d: None,
     lambda t, d, x: _convert("--from", "reference", str(t / "theirs.pth.tar"), "--out",
                                 str(t / "m.ckpt")), "theirs.pth.tar"),
    ("convert: zero frames and a negative skip", lambda t, d: None,
     lambda t, d, x: _convert("--from", "reference", str(t / "theirs.pth.tar"), "--out",
                                 str(t / "m.ckpt"), "--n-frames", "0", "--skip", "-3"),
     "--n-frames"),
    ("convert: an even window", lambda t, d: None,
     lambda t, d, x: _convert("--from", "reference", str(t / "theirs.pth.tar"), "--out",
                                 str(t / "m.ckpt"), "--n-frames", "4"), "--n-frames 4"),
    ("convert: crop larger than the image", lambda t, d: None,
     lambda t, d, x: _convert("--from", "reference", str(t / "theirs.pth.tar"), "--out",
                                 str(t / "m.ckpt"), "--image-size", "64", "--crop-size", "128"),
     "--crop-size 128"),
]


def _zero(tmp: Path) -> Path:
    path = tmp / "zero.ckpt"
    path.write_bytes(b"")
    return path


def _yaml(tmp: Path) -> Path:
    path = tmp / "model.yaml"
    path.write_text("backbone: resnet18\n")
    return path


def _bad_yaml(tmp: Path) -> Path:
    path = tmp / "bad.yaml"
    path.write_text("model: [unclosed\n  : :\n")
    return path


def _snapshot(folder: Path) -> dict[Path, str]:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in folder.rglob("*") if p.is_file()}


def test_the_corpus_is_large_enough():
    assert len(CASES) >= 30


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_fails_in_one_line_and_changes_nothing(case, tiny_root, tmp_path, capfd):
    _, setup, command, named = case
    data = tmp_path / "data"
    shutil.copytree(tiny_root, data)
    extra = setup(tmp_path, data)
    before = _snapshot(tmp_path)
    capfd.readouterr()
    status = command(tmp_path, data, extra)
    err = capfd.readouterr().err
    assert status != 0, err
    assert "Traceback" not in err
    # The message is one line, and that line names what is wrong.
    assert any(named in line for line in err.splitlines()), err
    after = _snapshot(tmp_path)
    changed = [p for p, digest in before.items() if after.get(p) != digest]
    assert not changed, changed

