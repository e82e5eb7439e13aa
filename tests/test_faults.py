"""Faults met while a job runs: a full disk, a run resumed after it finished, a frame store whose
contents changed, two jobs in one folder, NaN weights, signals during setup, a scene replaced
under a job.

A full disk is made real with a file size limit (``RLIMIT_FSIZE``, ``SIGXFSZ`` ignored): writes
past it fail with ``EFBIG`` as they do with ``ENOSPC`` on a full disk, through the same code
paths (``torch.save`` raises its ``RuntimeError``). Faults that would kill the test process on a
defective build (a signal, a bus error) run in a forked child.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import resource
import shutil
import signal
import struct
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from filelock import FileLock
from lightning.pytorch.callbacks import Callback
from PIL import Image

from robustloc.data.framestore import (
    SAMPLED_FRAMES,
    FrameStoreChangedError,
    FrameStoreError,
    open_frame_store,
    store_problem,
)
from robustloc.data.images import read_png
from robustloc.data.layout import read_sequence
from robustloc.training.callbacks import LastCheckpointOnException, Preempted
from robustloc.training.checkpoint_io import CheckpointWriteError
from robustloc.training.run import RUN_LOCK, RunDirLockedError, run
from tests.training.test_run import _cfg, _results

pytestmark = pytest.mark.usefixtures("one_thread")

SHORT = ["trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1",
         "trainer.limit_test_batches=1", "trainer.num_sanity_val_steps=0", "logger=none"]


@contextlib.contextmanager
def file_size_limit(limit: int) -> Iterator[None]:
    """No file of this process may grow past ``limit`` bytes while the block runs."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, handler)


def in_child(target: Callable[[], object]) -> tuple[int, object]:
    """Run ``target`` in a forked child: (its exit code, what it returned or raised)."""
    ctx = multiprocessing.get_context("fork")
    queue = ctx.SimpleQueue()

    def body() -> None:
        try:
            queue.put(target())
        except BaseException as exc:
            queue.put(f"{type(exc).__name__}: {exc}")
            raise

    child = ctx.Process(target=body)
    child.start()
    child.join(900)  # a hang guard with room for a loaded machine (the slowest took 250 s)
    if child.exitcode is None:  # a hang: stopped, reported as exit code None
        child.kill()
        child.join()
        return None, "still running after 900 s"
    return child.exitcode, (None if queue.empty() else queue.get())


def _data(tiny_root: Path, tmp_path: Path) -> Path:
    """A copy of the tiny scene without the frame stores that other tests built in it."""
    data = tmp_path / "data"
    shutil.copytree(tiny_root, data, ignore=shutil.ignore_patterns("frames_*"))
    return data


def _temporaries(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob(".*tmp*") if p.is_file())


# ------------------------------------------------------------------ checkpoints


def test_a_full_disk_at_a_checkpoint_write_is_one_line_and_results_json(tiny_root, tmp_path):
    with file_size_limit(2_000_000), pytest.raises(CheckpointWriteError) as err:
        run(_cfg(tiny_root, tmp_path, *SHORT, "callbacks.last_checkpoint.every_n_train_steps=1"))
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"{tmp_path / 'checkpoints'}/")
    assert "cannot write the checkpoint" in message and "MiB free" in message
    res = _results(tmp_path)
    assert res["status"] == "failed" and "cannot write the checkpoint" in res["error"]
    assert _temporaries(tmp_path / "checkpoints") == []


def test_temporary_checkpoints_of_a_killed_writer_are_removed_at_the_next_start(tiny_root,
                                                                                tmp_path):
    ckpts = tmp_path / "checkpoints"
    ckpts.mkdir()
    stale = [ckpts / ".last.ckpt.k2j9x_1a.tmp.ckpt",
             ckpts / ".best-epoch000-step0000001.ckpt.abcdefgh.tmp.ckpt"]
    for path in stale:
        path.write_bytes(b"\0" * 4096)
    keep = ckpts / "notes.txt"
    keep.write_text("mine\n")
    run(_cfg(tiny_root, tmp_path, *SHORT, "test=false"))
    assert not any(p.exists() for p in stale)
    assert keep.read_text() == "mine\n" and (ckpts / "last.ckpt").is_file()


def _best_named(last: Path) -> str:
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    [best] = [state["best_model_path"] for key, state in ckpt["callbacks"].items()
              if key.startswith("ModelCheckpoint")]
    return best


def test_finished_and_preempted_runs_resume_and_last_ckpt_never_names_a_deleted_best(
        tiny_root, tmp_path, capsys):
    # Two epochs of 3 steps, a periodic save at each epoch's last step, before its validation.
    args = ["trainer.max_epochs=2", "trainer.limit_train_batches=3",
            "trainer.limit_val_batches=1", "trainer.limit_test_batches=1",
            "trainer.num_sanity_val_steps=0", "logger=none",
            "callbacks.last_checkpoint.every_n_train_steps=3"]
    run(_cfg(tiny_root, tmp_path, *args))
    last = tmp_path / "checkpoints" / "last.ckpt"
    best = _results(tmp_path)["best_ckpt"]
    assert _best_named(last) == best and Path(best).is_file()
    saved, results = last.read_bytes(), (tmp_path / "results.json").read_bytes()
    capsys.readouterr()
    # A finished run: nothing left to do, nothing rewritten.
    run(_cfg(tiny_root, tmp_path, *args, f"ckpt_path={last}"))
    assert "nothing left to do" in capsys.readouterr().out
    assert last.read_bytes() == saved and (tmp_path / "results.json").read_bytes() == results
    # Stopped during its final test: the resume tests it, and keeps last.ckpt as it was.
    preempted = {**json.loads(results), "status": "preempted", "test": None}
    (tmp_path / "results.json").write_text(json.dumps(preempted))
    run(_cfg(tiny_root, tmp_path, *args, f"ckpt_path={last}"))
    res = _results(tmp_path)
    assert res["status"] == "ok" and res["test"] == json.loads(results)["test"]
    assert last.read_bytes() == saved
    # The best checkpoint deleted: the latest state is tested instead, and said so.
    Path(best).unlink()
    (tmp_path / "results.json").write_text(json.dumps(preempted))
    capsys.readouterr()
    run(_cfg(tiny_root, tmp_path, *args, f"ckpt_path={last}"))
    assert f"the best checkpoint {best} is missing" in capsys.readouterr().out
    res = _results(tmp_path)
    assert res["status"] == "ok" and res["best_ckpt"] == str(last)
    assert last.read_bytes() == saved


class _SignalAt(Callback):
    """Send this process ``signum`` once, during training step ``at`` (after its backward)."""

    def __init__(self, at: int, signum: int) -> None:
        self.at, self.signum, self.sent = at, signum, False

    def on_before_optimizer_step(self, trainer, pl_module, optimizer):
        if trainer.global_step == self.at and not self.sent:
            self.sent = True
            os.kill(os.getpid(), self.signum)


@pytest.mark.parametrize("batches", [None, 4], ids=["mid-epoch", "last-batch-of-an-epoch"])
def test_sigusr1_then_resume_keeps_every_metrics_row_and_the_weights(tiny_root, tmp_path,
                                                                     batches):
    from tests.training.test_module import logged_losses, resumable_fit

    def fit(folder: Path, ckpt_path: str | None = None, callbacks=()) -> dict:
        return resumable_fit(tiny_root, folder, ckpt_path, callbacks, limit_train_batches=batches)

    losses = logged_losses

    whole = fit(tmp_path / "a")
    ckpts = tmp_path / "b" / "checkpoints"
    with pytest.raises(Preempted):  # SIGUSR1 during step 3 (with 4 batches, an epoch's last)
        fit(tmp_path / "b", callbacks=[_SignalAt(3, signal.SIGUSR1),
                                       LastCheckpointOnException(ckpts)])
    # The signalled step finished: its row is logged and the state saved is after it.
    assert losses(tmp_path / "b").index.tolist() == [0, 1, 2, 3]
    assert torch.load(ckpts / "last.ckpt", map_location="cpu",
                      weights_only=True)["global_step"] == 4
    resumed = fit(tmp_path / "b", str(ckpts / "last.ckpt"))
    for key, value in whole.items():
        assert torch.equal(value, resumed[key]), key
    assert losses(tmp_path / "b").index.tolist() == list(range(6))
    assert losses(tmp_path / "b").tolist() == losses(tmp_path / "a").tolist()


# ------------------------------------------------------------------ run folder


def test_a_second_job_in_a_locked_run_folder_is_refused(tiny_root, tmp_path):
    (tmp_path / "results.json").write_text('{"status": "ok"}\n')
    lock = FileLock(tmp_path / RUN_LOCK, timeout=0)
    with lock, pytest.raises(RunDirLockedError, match="another job is running in this folder"):
        run(_cfg(tiny_root, tmp_path, *SHORT))
    assert (tmp_path / "results.json").read_text() == '{"status": "ok"}\n'
    assert not (tmp_path / "checkpoints").exists()


@pytest.mark.parametrize(("stop", "exit_status", "status", "error"), [
    (signal.SIGTERM, 128 + signal.SIGTERM, "preempted", "preempted by SIGTERM at step 0"),
    (signal.SIGINT, 1, "failed", "interrupted (KeyboardInterrupt / Ctrl-C)"),
], ids=["SIGTERM", "SIGINT"])
def test_a_signal_during_data_setup_records_the_status_and_removes_the_temporary_store(
        tiny_root, tmp_path, monkeypatch, stop, exit_status, status, error):
    data = _data(tiny_root, tmp_path)
    import robustloc.data.framestore as framestore

    calls = []

    def read_then_terminate(path):
        calls.append(path)
        if len(calls) == 3:  # part way through the first frame store's build
            os.kill(os.getpid(), stop)
        return read_png(path)

    monkeypatch.setattr(framestore, "read_png", read_then_terminate)

    def job() -> float:
        # As in a terminal: a shell starts a background job with SIGINT ignored.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        return run(_cfg(data, tmp_path / "run", *SHORT))

    code, outcome = in_child(job)
    assert code == exit_status, outcome
    res = _results(tmp_path / "run")
    assert (res["status"], res["error"]) == (status, error)
    assert _temporaries(data) == [] and not list(data.rglob("frames_*"))


# ------------------------------------------------------------------ frame store


def test_a_store_copied_from_another_sequence_or_zeroed_is_rebuilt(tiny_root, tmp_path, caplog):
    data = _data(tiny_root, tmp_path)
    seq_a, seq_b = (read_sequence(data / "synth_loop" / n) for n in ("test_a", "test_b"))
    store_a, store_b = open_frame_store(seq_a).path, open_frame_store(seq_b).path
    for damage in (lambda: shutil.copyfile(store_b, store_a),
                   lambda: store_a.write_bytes(store_a.read_bytes()[:128] + bytes(
                       store_a.stat().st_size - 128))):
        damage()
        assert "differs from the PNGs" in store_problem(seq_a)
        caplog.clear()
        store = open_frame_store(seq_a)
        assert "differs from the PNGs" in caplog.text and "rebuilding" in caplog.text
        for f, path in enumerate(seq_a.image_paths):
            assert np.array_equal(store[np.array([f])][0], read_png(path).transpose(2, 0, 1))
    record = json.loads(store_a.with_suffix(".json").read_text())
    frames = b"".join(read_png(p).transpose(2, 0, 1).tobytes() for p in seq_a.image_paths)
    import hashlib

    assert record["sha256"] == hashlib.sha256(frames).hexdigest()


def test_a_store_truncated_under_a_running_job_stops_it_with_one_line(tiny_root, tmp_path):
    data = _data(tiny_root, tmp_path)
    seq = read_sequence(data / "synth_loop" / "test_a")
    store = open_frame_store(seq)
    before = store[np.array([0, 5])]

    def read_after_truncation() -> str:
        os.truncate(store.path, store.path.stat().st_size // 2)
        try:
            store[np.array([len(seq) - 1])]
        except FrameStoreChangedError as exc:
            return str(exc)
        return "read"

    status, message = in_child(read_after_truncation)
    assert status == 0, message  # a memory-mapped read dies of SIGBUS here (status -7)
    assert message.startswith(f"{store.path}: the frame store was truncated while in use")
    assert "\n" not in message
    assert before.shape == (2, 3, 32, 32)


def test_a_store_truncated_under_a_loader_worker_stops_the_run_with_one_line(
        tiny_root, tmp_path, monkeypatch):
    from robustloc.training.module import RobustLocModule

    data = _data(tiny_root, tmp_path)
    stores = [data / "synth_loop" / name / "frames_32x32.npy" for name in ("train_a", "train_b")]
    training_step = RobustLocModule.training_step

    def truncate_at_step_1(module, batch, batch_idx):
        if module.global_step == 1:
            for store in stores:
                os.truncate(store, store.stat().st_size // 2)
        return training_step(module, batch, batch_idx)

    monkeypatch.setattr(RobustLocModule, "training_step", truncate_at_step_1)
    run_dir = tmp_path / "run"
    status, message = in_child(lambda: run(_cfg(
        data, run_dir, "trainer.max_epochs=3", "trainer.limit_val_batches=0", "test=false",
        "logger=none", "data.num_workers=1")))
    assert status == 1, message  # not a hang (None) nor a worker killed by a signal
    assert "\n" not in message, message
    named = Path(message.split(": ")[1])
    assert message.startswith("FrameStoreChangedError: ") and named in stores, message
    with open(named, "rb") as f:
        np.lib.format.read_magic(f)
        np.lib.format.read_array_header_1_0(f)
        full = f.tell() + len(read_sequence(named.parent)) * 3 * 32 * 32
    assert named.stat().st_size == full // 2
    assert message.endswith(f": the frame store was truncated while in use ({full // 2} bytes, "
                            f"{full} expected); the next run rebuilds it"), message
    res = _results(run_dir)
    assert res["status"] == "failed" and res["error"] == message


class _FlipAByteOfFrame:
    """A file opened for writing whose ``index``-th write of ``frame_bytes`` bytes (frame
    ``index`` of a store) reaches the file with its first byte inverted: a disk that does not
    keep what was written."""

    def __init__(self, file, frame_bytes: int, index: int) -> None:
        self._file, self._frame_bytes, self._index, self._frames = file, frame_bytes, index, 0

    def write(self, data: bytes) -> int:
        if len(data) == self._frame_bytes:
            if self._frames == self._index:
                data = bytes([data[0] ^ 0xFF]) + data[1:]
            self._frames += 1
        return self._file.write(data)

    def __getattr__(self, name: str):
        return getattr(self._file, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._file.close()


def test_a_store_whose_file_does_not_keep_the_frames_written_is_refused(tiny_root, tmp_path,
                                                                        monkeypatch):
    import builtins

    import robustloc.data.framestore as framestore

    data = _data(tiny_root, tmp_path)
    seq = read_sequence(data / "synth_loop" / "test_a")
    # Frame 1 is not among the frames that the check at each open decodes again.
    assert 1 not in np.linspace(0, len(seq) - 1, SAMPLED_FRAMES).round()

    def flipping_open(path, mode="r", *args, **kwargs):
        file = builtins.open(path, mode, *args, **kwargs)
        return _FlipAByteOfFrame(file, 3 * 32 * 32, 1) if "w" in mode else file

    monkeypatch.setattr(framestore, "open", flipping_open, raising=False)
    with pytest.raises(ValueError) as err:
        open_frame_store(seq)
    message = str(err.value)
    assert isinstance(err.value, FrameStoreError) and "\n" not in message
    assert message.startswith(f"{seq.path / 'frames_32x32.npy'}: the frame store read back "
                              "differs from the frames written to it (SHA-256 ")
    assert not list(seq.path.glob("frames_*")) and _temporaries(data) == []
    monkeypatch.undo()
    store = open_frame_store(seq)
    assert np.array_equal(store[np.array([1])][0], read_png(seq.image_paths[1]).transpose(2, 0, 1))


def test_a_full_disk_while_building_a_store_names_it_and_leaves_no_temporary(tiny_root,
                                                                             tmp_path):
    data = _data(tiny_root, tmp_path)
    seq = read_sequence(data / "synth_loop" / "train_a")
    with file_size_limit(20_000), pytest.raises(OSError) as err:
        open_frame_store(seq)
    message = str(err.value)
    assert "frames_32x32.npy: cannot write the frame store" in message
    assert "MiB free" in message and "\n" not in message
    assert _temporaries(data) == [] and not list(seq.path.glob("frames_*"))


# ------------------------------------------------------------------ NaN weights


@pytest.fixture
def nan_run(tiny_run, tmp_path) -> Path:
    """A copy of the tiny run whose last.ckpt has NaN weights."""
    run_dir = tmp_path / "nan_run"
    shutil.copytree(tiny_run, run_dir)
    path = run_dir / "checkpoints" / "last.ckpt"
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    for key, value in ckpt["state_dict"].items():
        if key.startswith("model.") and value.is_floating_point():
            value.fill_(float("nan"))
    torch.save(ckpt, path)
    return run_dir


def test_nan_weights_stop_eval_with_one_line_naming_the_checkpoint(tiny_root, nan_run, tmp_path):
    ckpt = nan_run / "checkpoints" / "last.ckpt"
    out = tmp_path / "eval"
    with pytest.raises(ValueError) as err:
        run(_cfg(tiny_root, out, "trainer.limit_val_batches=1", "trainer.limit_test_batches=1",
                 "logger=none", f"ckpt_path={ckpt}"), mode="eval")
    assert str(err.value).startswith(f"ckpt_path={ckpt}: the network's outputs are NaN")
    assert _results(out)["status"] == "failed"


def test_nan_weights_stop_stream_and_robustness(tiny_root, nan_run, tmp_path, capsys):
    from robustloc.inference.robustness_cli import main as robustness
    from robustloc.inference.stream_cli import main as stream

    ckpt = nan_run / "checkpoints" / "last.ckpt"
    status = stream(["--checkpoint", str(ckpt), "--input",
                     str(tiny_root / "synth_loop" / "test_a" / "images"), "--out",
                     str(tmp_path / "est.tum"), "--device", "cpu"])
    err = capsys.readouterr().err.strip()
    assert status == 1 and err.startswith(f"robustloc-stream: {ckpt}: the network's outputs")
    assert len(err.splitlines()) == 1 and not (tmp_path / "est.tum").exists()
    status = robustness(["--checkpoint", str(ckpt), "--corruptions", "fog", "--severities", "1",
                         "--out", str(tmp_path / "rob"), "--no-progress", "--device", "cpu"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and err.startswith(f"robustloc-robustness: {ckpt}: the network's")
    assert len(err.splitlines()) == 1 and not list((tmp_path / "rob").glob("*"))


def test_stream_refuses_an_image_size_below_the_networks_minimum(tiny_run, tiny_root, tmp_path,
                                                                capsys):
    from robustloc.inference.stream_cli import main as stream

    status = stream(["--checkpoint", str(tiny_run / "checkpoints" / "last.ckpt"), "--input",
                     str(tiny_root / "synth_loop" / "test_a" / "images"), "--out",
                     str(tmp_path / "est.tum"), "--image-size", "2", "--device", "cpu"])
    err = capsys.readouterr().err.strip()
    assert status == 1 and "--image-size 2: this network needs at least 16 px" in err
    assert not (tmp_path / "est.tum").exists()


# ------------------------------------------------------------------ scene readers


def test_prepare_overwrite_refuses_while_a_job_reads_the_scene(tiny_root, tmp_path, capsys):
    from robustloc.data.datamodule import PoseDataModule
    from robustloc.data.prepare.command import main as prepare

    data = _data(tiny_root, tmp_path)
    ctx = multiprocessing.get_context("fork")
    ready, done = ctx.Event(), ctx.Event()

    def job() -> None:
        dm = PoseDataModule(root=str(data), scene="synth_loop", train_sequences=["train_a"],
                            test_sequences=["test_a"], n_frames=3, skip=1, image_size=32,
                            num_workers=0)
        dm.setup("fit")
        ready.set()
        done.wait(120)
        dm.teardown("fit")

    reader = ctx.Process(target=job)
    reader.start()
    try:
        assert ready.wait(120)
        before = sorted(p.name for p in (data / "synth_loop" / "train_a" / "images").iterdir())
        status = prepare(["synthetic", "--root", str(data), "--scene", "synth_loop",
                          "--overwrite", "--max-frames", "2", "--image-size", "16",
                          "--no-progress"])
    finally:
        done.set()
        reader.join(60)
    err = capsys.readouterr().err.strip()
    assert status == 2
    assert "a training or evaluation job is reading this scene" in err
    assert sorted(p.name for p in (data / "synth_loop" / "train_a" / "images").iterdir()) == before


# ------------------------------------------------------------------ images


def test_16_bit_images_are_scaled_to_8_bits(tmp_path):
    grey = np.array([[0, 257 * 128, 65535]], dtype=np.uint16)
    Image.fromarray(grey).save(tmp_path / "grey16.png")
    assert Image.open(tmp_path / "grey16.png").mode == "I;16"
    rgb = read_png(tmp_path / "grey16.png")
    assert rgb.dtype == np.uint8 and rgb[0, :, 0].tolist() == [0, 128, 255]
    assert (rgb == rgb[..., :1]).all()
    # PIL writes no 16-bit colour PNG: one written by hand (signature, IHDR of bit depth 16,
    # colour type 2, one unfiltered row, IEND).
    wide = np.array([[[0, 257 * 128, 65535], [65535, 0, 257]]], dtype=np.uint16)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))

    (tmp_path / "rgb16.png").write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 1, 16, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(b"\0" + wide[0].astype(">u2").tobytes()))
        + chunk(b"IEND", b""))
    assert read_png(tmp_path / "rgb16.png").tolist() == [[[0, 128, 255], [255, 0, 1]]]
    Image.fromarray(np.full((2, 2), 0.5, dtype=np.float32)).save(tmp_path / "float.tiff")
    with pytest.raises(ValueError, match=r"float.tiff: an image of 32-bit float pixels"):
        read_png(tmp_path / "float.tiff")
