"""Decode once: every frame of a prepared sequence in one uint8 array file.

::

    <root>/<scene>/<sequence>/frames_<H>x<W>.npy    (count, 3, H, W) uint8, the decoded PNGs
    <root>/<scene>/<sequence>/frames_<H>x<W>.json   what it was built from (written last)

The array holds the images exactly as :func:`~robustloc.data.images.read_frame` decodes them, in
the order of ``poses.txt``, so a window gathered from it equals the window decoded from the PNGs
bit for bit. The JSON record names the shape, the file size, a fingerprint of the PNGs (name,
size and modification time of each) and the SHA-256 of the decoded frames' bytes. Before the
record is written the whole array is read back from the file and hashed: a store whose file does
not hold the bytes written (a failing disk or file system) is removed and refused with one
:class:`FrameStoreError` naming it, never recorded as built. A store whose record
is missing, whose shape, count or size disagrees with the PNGs, whose file is truncated, or
whose sampled frames (:data:`SAMPLED_FRAMES`, spread over the sequence, decoded again at each
open) differ from their PNGs (a store copied from another sequence, bytes overwritten) is
rebuilt with one warning and never read. Both files are written atomically with ordinary file
writes (a full disk is an ``OSError`` naming the file, and the temporary file is removed), the
record after the array. Frames are read with ordinary positioned reads, so a file truncated
under a running job is a one-line error naming it (a memory map would die of a bus error), and
DataLoader workers share the file through the page cache.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from PIL import Image

from robustloc.atomic import atomic_path, atomic_write
from robustloc.data.images import read_png
from robustloc.data.layout import PreparedSequence

__all__ = ["FrameStore", "FrameStoreChangedError", "FrameStoreError", "open_frame_store",
           "store_problem"]

log = logging.getLogger(__name__)

#: Frames decoded again and compared with the store at each open (the first, the last and
#: evenly spaced ones between).
SAMPLED_FRAMES = 8


class FrameStoreError(ValueError):
    """A frame store that cannot be made to hold its sequence's frames; one line naming it."""


class FrameStoreChangedError(FrameStoreError):
    """The store's file changed under a running job (truncated, replaced); one line naming it."""


def _image_size(path: Path) -> tuple[int, int]:
    """(H, W) from a PNG header, without decoding."""
    try:
        with Image.open(path) as img:
            width, height = img.size
    except (OSError, SyntaxError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable PNG image ({exc})") from None
    return height, width


def fingerprint(seq: PreparedSequence) -> str:
    """Digest of the name, byte size and modification time of every image of ``seq``, in order."""
    digest = hashlib.sha256()
    for path in seq.image_paths:
        st = path.stat()
        digest.update(f"{path.name} {st.st_size} {st.st_mtime_ns}\n".encode())
    return digest.hexdigest()


def _paths(seq: PreparedSequence) -> tuple[Path, Path, tuple[int, int]]:
    height, width = _image_size(seq.image_paths[0])
    stem = seq.path / f"frames_{height}x{width}"
    return stem.with_suffix(".npy"), stem.with_suffix(".json"), (height, width)


def _array_layout(path: Path) -> tuple[tuple[int, ...], np.dtype, int]:
    """(shape, dtype, offset of the data) from the header of a ``.npy`` file."""
    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        if version not in ((1, 0), (2, 0)):
            raise ValueError(f"npy format version {version}")
        read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                else np.lib.format.read_array_header_2_0)
        shape, fortran, dtype = read(f)
        if fortran:
            raise ValueError("Fortran order")
        return shape, dtype, f.tell()


def _data_sha256(path: Path) -> str:
    """SHA-256 of the frames' bytes of a ``.npy`` store (everything after its header), read back
    from the file."""
    _, _, offset = _array_layout(path)
    with open(path, "rb") as f:
        f.seek(offset)
        return hashlib.file_digest(f, "sha256").hexdigest()


def store_problem(seq: PreparedSequence) -> str | None:
    """Why the frame store of ``seq`` cannot be read (missing, stale, truncated), or None."""
    array, record, (height, width) = _paths(seq)
    if not array.is_file() or not record.is_file():
        return "not built"
    try:
        saved = json.loads(record.read_text())
        shape, dtype, offset = _array_layout(array)
    except (OSError, ValueError, json.JSONDecodeError) as exc:
        return f"unreadable ({exc})"
    expected = (len(seq), 3, height, width)
    if tuple(shape) != expected or dtype != np.uint8:
        return f"holds {tuple(shape)} {dtype}, the PNGs give {expected} uint8"
    size, want = array.stat().st_size, offset + int(np.prod(expected))
    if size != want or saved.get("bytes") != size:
        return f"truncated or overwritten ({size} bytes, expected {want})"
    if saved.get("shape") != list(expected) or saved.get("fingerprint") != fingerprint(seq):
        return "stale (the PNGs changed since it was built)"
    store = FrameStore(array)
    for i in np.unique(np.linspace(0, len(seq) - 1, SAMPLED_FRAMES).round().astype(np.int64)):
        if not np.array_equal(store[np.array([i])][0], read_png(seq.image_paths[i])
                              .transpose(2, 0, 1)):
            return (f"differs from the PNGs (frame {i}, {seq.image_paths[i].name}: copied from "
                    "another sequence or overwritten)")
    return None


def build(seq: PreparedSequence, workers: int = 4) -> Path:
    """Decode every PNG of ``seq`` into its frame store (atomically), read it back and check its
    full SHA-256 against the decoded frames', then write its record; the array's path."""
    array, record, (height, width) = _paths(seq)
    shape = (len(seq), 3, height, width)
    paths = seq.image_paths
    log.info("%s: decoding %d frames into %s", seq.path, len(seq), array.name)

    def decode(i: int) -> tuple[int, np.ndarray]:
        rgb = read_png(paths[i])
        if rgb.shape != (height, width, 3):
            raise ValueError(f"{paths[i]}: image of {rgb.shape[1]}x{rgb.shape[0]}, the "
                             f"sequence's first is {width}x{height}")
        return i, rgb

    digest = hashlib.sha256()
    try:
        with atomic_path(array) as tmp, open(tmp, "wb") as f:
            np.lib.format.write_array_header_1_0(
                f, {"descr": np.lib.format.dtype_to_descr(np.dtype(np.uint8)),
                    "fortran_order": False, "shape": shape})
            # PIL releases the GIL while decoding, so threads decode in parallel.
            with ThreadPoolExecutor(max(1, workers)) as pool:
                for _, rgb in pool.map(decode, range(len(seq))):
                    frame = np.ascontiguousarray(rgb.transpose(2, 0, 1)).tobytes()
                    digest.update(frame)
                    f.write(frame)
            f.flush()
        written = _data_sha256(array)
        if written != digest.hexdigest():
            array.unlink(missing_ok=True)
            raise FrameStoreError(
                f"{array}: the frame store read back differs from the frames written to it "
                f"(SHA-256 {written[:16]}..., written {digest.hexdigest()[:16]}...): check the "
                "disk or file system, or set data.frame_store=false")
        atomic_write(record, json.dumps({
            "shape": list(shape), "bytes": array.stat().st_size, "fingerprint": fingerprint(seq),
            "sha256": written,
        }, indent=2) + "\n")
    except PermissionError as exc:
        raise PermissionError(f"{seq.path}: cannot write the frame store ({exc.strerror}); make "
                              "the folder writable or set data.frame_store=false") from None
    except OSError as exc:
        free = shutil.disk_usage(seq.path).free / 2**20
        raise OSError(exc.errno, f"{array}: cannot write the frame store ({exc.strerror or exc}; "
                      f"{free:.1f} MiB free); free some space or set data.frame_store=false"
                      ) from None
    return array


class FrameStore:
    """The frames of one prepared sequence, gathered by index from the store's file.

    ``store[frames]`` with ``frames`` (K,) int gives uint8 (K, 3, H, W), read with positioned
    reads (``os.pread``), never a memory map: a file truncated or replaced meanwhile raises
    :class:`FrameStoreChangedError`. The file is opened lazily in each process and the
    descriptor is not pickled, so DataLoader workers (fork or spawn) each open their own and
    share the file's pages in the page cache.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.shape, _, self._offset = _array_layout(self.path)
        self._frame_bytes = int(np.prod(self.shape[1:]))
        self._size = self._offset + self._frame_bytes * self.shape[0]
        self._fd: int | None = None
        self._pid: int | None = None

    def _descriptor(self) -> int:
        if self._fd is None or self._pid != os.getpid():
            self._fd, self._pid = os.open(self.path, os.O_RDONLY), os.getpid()
        return self._fd

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, frames: np.ndarray) -> np.ndarray:
        frames = np.asarray(frames, dtype=np.int64).reshape(-1)
        out = np.empty((len(frames), *self.shape[1:]), dtype=np.uint8)
        fd = self._descriptor()
        for k, i in enumerate(frames.tolist()):
            if not 0 <= i < self.shape[0]:
                raise IndexError(f"{self.path}: frame {i} of {self.shape[0]}")
            data = os.pread(fd, self._frame_bytes, self._offset + i * self._frame_bytes)
            if len(data) != self._frame_bytes:
                raise FrameStoreChangedError(
                    f"{self.path}: the frame store was truncated while in use "
                    f"({os.fstat(fd).st_size} bytes, {self._size} expected); the next run "
                    "rebuilds it")
            out[k] = np.frombuffer(data, dtype=np.uint8).reshape(self.shape[1:])
        return out

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_fd": None, "_pid": None}

    def __del__(self) -> None:
        if getattr(self, "_fd", None) is not None and self._pid == os.getpid():
            os.close(self._fd)


def open_frame_store(seq: PreparedSequence, workers: int = 4) -> FrameStore:
    """The valid frame store of ``seq``, (re)built first when it is missing, stale or truncated."""
    problem = store_problem(seq)
    if problem is not None:
        if problem != "not built":
            log.warning("%s: frame store %s; rebuilding it", seq.path, problem)
        build(seq, workers)
        problem = store_problem(seq)
        if problem is not None:
            raise FrameStoreError(f"{_paths(seq)[0]}: frame store still {problem} after "
                                  "rebuilding it; check the disk, or set data.frame_store=false")
    return FrameStore(_paths(seq)[0])
