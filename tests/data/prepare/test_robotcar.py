"""RobotCar raw traversals and the reference package -> prepared layout, on tiny recordings."""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
from filelock import FileLock
from PIL import Image
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation

from robustloc.data.layout import read_sequence, sequence_defect
from robustloc.data.prepare.command import main as prepare_main
from robustloc.data.prepare.reference import prepare_reference
from robustloc.data.prepare.robotcar import (
    CameraModel,
    demosaic,
    extrapolate_poses,
    ins_to_poses,
    interpolate_poses,
    prepare_robotcar,
    read_ins,
)

RAW_H, RAW_W = 64, 80
N_IMAGES = 12
T0 = 1_403_774_000_000_000  # µs, like 2014-06-26
DT_IMAGE = 66_667  # 15 Hz
DT_INS = 50_000  # 20 Hz
HEADER = ("timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
          "velocity_north,velocity_east,velocity_down,roll,pitch,yaw").split(",")


def motion(t_us):
    """Known linear motion: (northing, easting, altitude, roll, pitch, yaw) at time t (µs)."""
    s = (np.asarray(t_us, dtype=np.float64) - T0) / 1e6
    return np.stack([5736000.0 + 4.0 * s, 620000.0 - 2.5 * s, 110.0 + 0.1 * s,
                     np.full_like(s, 0.02), np.full_like(s, -0.03), 0.3 + 0.2 * s], axis=-1)


def rgb_frame(k: int) -> np.ndarray:
    """A smooth colour image with the frame number drawn in (uint8 RAW_H x RAW_W x 3)."""
    rows, cols = np.mgrid[0:RAW_H, 0:RAW_W].astype(np.float64)
    img = np.stack([60 + 2.0 * cols + 5 * k, 40 + 2.5 * rows, 200 - cols - rows], axis=-1)
    img = np.clip(img, 0, 255).astype(np.uint8)
    cv2.putText(img, str(k), (6, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
    return img


def mosaic_gbrg(rgb: np.ndarray) -> np.ndarray:
    """The gbrg Bayer mosaic of an RGB image: G B on even rows, R G on odd rows."""
    raw = np.empty(rgb.shape[:2], dtype=np.uint8)
    raw[0::2, 0::2] = rgb[0::2, 0::2, 1]
    raw[0::2, 1::2] = rgb[0::2, 1::2, 2]
    raw[1::2, 0::2] = rgb[1::2, 0::2, 0]
    raw[1::2, 1::2] = rgb[1::2, 1::2, 1]
    return raw


def image_times():
    return T0 + np.arange(N_IMAGES, dtype=np.int64) * DT_IMAGE


def write_traversal(folder: Path, ins_start=None, ins_stop=None) -> Path:
    """A raw traversal: Bayer PNGs, stereo.timestamps, and an ins.csv covering [start, stop]."""
    stamps = image_times()
    centre = folder / "stereo" / "centre"
    centre.mkdir(parents=True)
    for k, ts in enumerate(stamps):
        Image.fromarray(mosaic_gbrg(rgb_frame(k))).save(centre / f"{ts}.png")
    (folder / "stereo.timestamps").write_text("".join(f"{ts} 1\n" for ts in stamps))
    start = stamps[0] - 20_000 if ins_start is None else ins_start
    stop = stamps[-1] + 20_000 if ins_stop is None else ins_stop
    ins_t = np.arange(start, stop + DT_INS, DT_INS, dtype=np.int64)
    (folder / "gps").mkdir()
    with open(folder / "gps" / "ins.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        for i, (ts, m) in enumerate(zip(ins_t.tolist(), motion(ins_t).tolist(), strict=True)):
            n, e, alt, roll, pitch, yaw = m  # Python floats: their str() round-trips
            status = "INS_ALIGNMENT_COMPLETE" if i == 3 else "INS_SOLUTION_GOOD"
            if status != "INS_SOLUTION_GOOD":
                n, e, yaw = 0.0, 0.0, 3.0  # garbage that must be filtered out
            w.writerow([ts, status, 51.76, -1.26, alt, n, e, -alt, "30U", 0, 0, 0, roll, pitch,
                        yaw])
    return folder


def expected_pose(ts) -> np.ndarray:
    return ins_to_poses(motion(np.atleast_1d(ts)))[0]


@pytest.fixture()
def raw_root(tmp_path) -> Path:
    write_traversal(tmp_path / "raw" / "2014-06-26-08-53-56")
    return tmp_path / "raw"


# ---------------------------------------------------------------- units


def test_euler_convention_is_rz_ry_rx():
    roll, pitch, yaw = 0.1, -0.2, 0.7
    c, s = np.cos, np.sin
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    pose = ins_to_poses(np.array([[1.0, 2.0, 3.0, roll, pitch, yaw]]))[0]
    np.testing.assert_allclose(pose[:3, :3], rz @ ry @ rx, atol=1e-12)
    np.testing.assert_array_equal(pose[:3, 3], [1.0, 2.0, 3.0])


def test_interpolation_is_exact_on_linear_motion_and_leaves_inputs_alone():
    src = T0 + np.arange(0, 10) * DT_INS
    query = np.array([src[0], src[0] + 1, src[0] + 12_345, src[4] + 49_999, src[-1],
                      src[0] - 1, src[-1] + 1], dtype=np.int64)
    query_copy, src_copy = query.copy(), src.copy()
    inside, poses = interpolate_poses(src, ins_to_poses(motion(src)), query)
    np.testing.assert_array_equal(query, query_copy)
    np.testing.assert_array_equal(src, src_copy)
    assert inside.tolist() == [True] * 5 + [False, False]
    np.testing.assert_allclose(poses, ins_to_poses(motion(query[:5])), atol=1e-9, rtol=0)


def test_demosaic_recovers_the_image():
    rgb = rgb_frame(3)
    out = demosaic(mosaic_gbrg(rgb))
    assert out.shape == rgb.shape and out.dtype == np.uint8
    err = np.abs(out.astype(int) - rgb.astype(int))[2:-2, 2:-2]
    assert err.mean() < 3.0
    # wrong channel order would be far off: a red-only image stays red
    red = np.zeros((16, 16, 3), np.uint8)
    red[..., 0] = 200
    out = demosaic(mosaic_gbrg(red))[2:-2, 2:-2]
    assert out[..., 0].min() == 200 and out[..., 1:].max() == 0


def test_undistortion_matches_the_sdk_lookup(tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    (models / "stereo_narrow_left.txt").write_text("40.0 41.0 39.5 31.5\n1 0 0 0\n0 1 0 0\n"
                                                   "0 0 1 0\n0 0 0 1\n")
    rows, cols = np.mgrid[0:RAW_H, 0:RAW_W].astype(np.float64)
    r2 = ((cols - 40) ** 2 + (rows - 32) ** 2) / 40**2
    x, y = 40 + (cols - 40) * (1 + 0.1 * r2), 32 + (rows - 32) * (1 + 0.1 * r2)
    np.stack([x.ravel(), y.ravel()]).astype(np.float64).tofile(
        models / "stereo_narrow_left_distortion_lut.bin")
    model = CameraModel.load(models)
    rgb = rgb_frame(5)
    out = model.undistort(rgb)
    # the SDK: map_coordinates(channel, lut[:, ::-1].T.reshape(2, H, W), order=1)
    lut = model.lut[:, 1::-1].T.reshape(2, RAW_H, RAW_W)
    sdk = np.stack([map_coordinates(rgb[..., c], lut, order=1) for c in range(3)], axis=-1)
    inner = (x > 1) & (x < RAW_W - 2) & (y > 1) & (y < RAW_H - 2)
    assert np.abs(out.astype(int) - sdk.astype(int))[inner].max() <= 1
    assert np.abs(out.astype(int) - rgb.astype(int))[inner].mean() > 2  # it did warp
    with pytest.raises(ValueError, match="LUT covers"):
        model.undistort(rgb[:10])
    with pytest.raises(FileNotFoundError, match="stereo_narrow_left.txt"):
        CameraModel.load(tmp_path)


# ---------------------------------------------------------------- preparation


def test_prepare_gives_every_image_its_own_pose(raw_root, tmp_path):
    [seq_dir] = prepare_robotcar(raw_root, tmp_path / "out", "loop", image_size=32,
                                 progress=False)
    seq = read_sequence(seq_dir)
    np.testing.assert_array_equal(seq.timestamps, image_times())
    np.testing.assert_allclose(seq.poses, ins_to_poses(motion(image_times())), atol=1e-6,
                               rtol=0)
    assert seq.meta["source"] == "robotcar" and seq.meta["image_size"] == [32, 40]
    assert seq.meta["camera"] is None
    # image k shows frame k: it is closest to the resized original of frame k, not k +- 1
    originals = [np.asarray(Image.fromarray(rgb_frame(k)).resize((40, 32), Image.BILINEAR))
                 .astype(int) for k in range(N_IMAGES)]
    for k, path in enumerate(seq.image_paths):
        img = np.asarray(Image.open(path)).astype(int)
        errors = [np.abs(img - o).mean() for o in originals]
        assert int(np.argmin(errors)) == k and errors[k] < 4


def test_images_outside_the_ins_range_are_reported_and_skipped(tmp_path, caplog):
    stamps = image_times()
    write_traversal(tmp_path / "raw" / "t", ins_start=stamps[2] - 10, ins_stop=stamps[-3] + 10)
    [seq_dir] = prepare_robotcar(tmp_path / "raw", tmp_path / "out", "loop", image_size=32,
                                 progress=False)
    seq = read_sequence(seq_dir)
    np.testing.assert_array_equal(seq.timestamps, stamps[2:-2])
    assert np.isfinite(seq.poses).all()
    np.testing.assert_allclose(seq.poses, ins_to_poses(motion(stamps[2:-2])), atol=1e-6, rtol=0)
    assert "4 of 12 images outside the INS time range" in caplog.text
    assert seq.meta["skipped_outside_ins"] == 4


def test_prepare_is_resumable_and_a_finished_run_is_a_no_op(raw_root, tmp_path):
    out = tmp_path / "out"
    [seq_dir] = prepare_robotcar(raw_root, out, "loop", image_size=32, progress=False)
    images = read_sequence(seq_dir).image_paths
    before = {p: p.stat().st_mtime_ns for p in images}
    prepare_robotcar(raw_root, out, "loop", image_size=32, progress=False)
    assert {p: p.stat().st_mtime_ns for p in images} == before
    # an interrupted run: meta.json never written, one image missing, one truncated, a temp left
    (seq_dir / "meta.json").unlink()
    images[0].unlink()
    images[1].write_bytes(images[1].read_bytes()[:40])
    (seq_dir / "images" / f".{images[2].name}.abc.tmp.png").write_bytes(b"partial")
    prepare_robotcar(raw_root, out, "loop", image_size=32, progress=False)
    read_sequence(seq_dir)
    assert sorted(p.name for p in (seq_dir / "images").iterdir()) == sorted(
        p.name for p in images)
    for p in images[:2]:
        Image.open(p).load()
    assert all(images[k].stat().st_mtime_ns == before[images[k]] for k in range(2, N_IMAGES))
    assert not (seq_dir / ".prepare.json").exists()
    # resuming an unfinished sequence with other options is refused
    (seq_dir / "meta.json").unlink()
    (seq_dir / ".prepare.json").write_text(json.dumps(
        {"source": "robotcar", "image_size": 64, "undistort": False}))
    with pytest.raises(ValueError, match="other options"):
        prepare_robotcar(raw_root, out, "loop", image_size=32, progress=False)


def test_command_line_with_parallel_workers(raw_root, tmp_path, capsys):
    out = tmp_path / "out"
    status = prepare_main(["robotcar", str(raw_root), "--root", str(out), "--scene", "loop",
                           "--image-size", "32", "--workers", "2", "--no-progress"])
    assert status == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        f"robustloc-prepare robotcar: done; the prepared data are in {out / 'loop'} (check "
        f"them with: robustloc-prepare check --root {out})")
    seq = read_sequence(out / "loop" / "2014-06-26-08-53-56")
    assert len(seq) == N_IMAGES
    status = prepare_main(["robotcar", str(tmp_path / "nowhere"), "--root", str(out),
                           "--scene", "loop", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "nowhere" in err
    # --out, the old name of --root, still works and says so in one line.
    status = prepare_main(["robotcar", str(raw_root), "--out", str(tmp_path / "old"), "--scene",
                           "loop", "--image-size", "32", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert status == 0 and err == ("robustloc-prepare robotcar: --out is deprecated, use --root "
                                   "(same meaning)")
    assert len(read_sequence(tmp_path / "old" / "loop" / "2014-06-26-08-53-56")) == N_IMAGES


def _prepare_expecting(raw_root, tmp_path, match):
    with pytest.raises((ValueError, FileNotFoundError), match=match) as info:
        prepare_robotcar(raw_root, tmp_path / "out", "loop", image_size=32, progress=False)
    assert "\n" not in str(info.value)
    seq_dir = tmp_path / "out" / "loop" / "2014-06-26-08-53-56"
    assert not (seq_dir / "meta.json").exists()
    if (seq_dir / "images").is_dir():
        assert not [p for p in (seq_dir / "images").iterdir() if p.name.startswith(".")]


def test_missing_ins_file_is_named(raw_root, tmp_path):
    (raw_root / "2014-06-26-08-53-56" / "gps" / "ins.csv").unlink()
    _prepare_expecting(raw_root, tmp_path, r"ins\.csv: not found")


def test_timestamps_that_do_not_match_the_images(raw_root, tmp_path):
    stamps_file = raw_root / "2014-06-26-08-53-56" / "stereo.timestamps"
    stamps_file.write_text(stamps_file.read_text() + f"{T0 + 10**7} 1\n")
    _prepare_expecting(raw_root, tmp_path, r"stereo\.timestamps: lists 13 images .* holds 12")


def test_corrupt_png_is_named_and_nothing_half_written(raw_root, tmp_path):
    bad = raw_root / "2014-06-26-08-53-56" / "stereo" / "centre" / f"{image_times()[5]}.png"
    bad.write_bytes(bad.read_bytes()[:30])
    _prepare_expecting(raw_root, tmp_path, rf"{image_times()[5]}\.png: not a readable PNG")


def test_ins_without_good_rows(tmp_path):
    path = tmp_path / "ins.csv"
    path.write_text(",".join(HEADER) + "\n" + f"{T0},INS_ALIGNMENT_COMPLETE" + ",0" * 13 + "\n")
    with pytest.raises(ValueError, match="no row with ins_status INS_SOLUTION_GOOD"):
        read_ins(path)
    path.write_text("timestamp,ins_status,northing\n")
    with pytest.raises(ValueError, match=r"header lacks columns \['easting'"):
        read_ins(path)


# ---------------------------------------------------------------- reference package


def _write_reference(root: Path, n_images: int, n_poses: int) -> tuple[Path, Path]:
    images = root / "pkg" / "2014-06-23-15-41-25" / "stereo" / "centre_128"
    images.mkdir(parents=True)
    stamps = image_times()[:n_images]
    for k, ts in enumerate(stamps):
        Image.fromarray(rgb_frame(k)[:32, :40]).save(images / f"{ts}.png")
    poses = ins_to_poses(motion(stamps[:n_poses]))
    (root / "poses").mkdir()
    np.savetxt(root / "poses" / "2014-06-23-15-41-25_tR.txt", poses[:, :3, :].reshape(-1, 12))
    return root / "pkg", root / "poses"


def test_reference_package_is_accepted(tmp_path):
    pkg, poses = _write_reference(tmp_path, 6, 6)
    [seq_dir] = prepare_reference(pkg, poses, tmp_path / "out", "loop", image_size=32,
                                  progress=False)
    seq = read_sequence(seq_dir)
    np.testing.assert_array_equal(seq.timestamps, image_times()[:6])
    np.testing.assert_allclose(seq.poses, ins_to_poses(motion(image_times()[:6])), atol=1e-5)
    np.testing.assert_array_equal(np.asarray(Image.open(seq.image_paths[2])),
                                  rgb_frame(2)[:32, :40])


def test_reference_package_with_extra_images(tmp_path):
    pkg, poses = _write_reference(tmp_path, 6, 4)
    with pytest.raises(ValueError, match="4 pose rows but .* holds 6 images.*drop-trailing"):
        prepare_reference(pkg, poses, tmp_path / "out", "loop", image_size=32, progress=False)
    [seq_dir] = prepare_reference(pkg, poses, tmp_path / "out", "loop", image_size=32,
                                  drop_trailing_images=True, progress=False)
    np.testing.assert_array_equal(read_sequence(seq_dir).timestamps, image_times()[:4])


def test_synthetic_subcommand_delegates_its_arguments(monkeypatch):
    import robustloc.data.prepare.synthetic as synthetic

    seen = []
    monkeypatch.setattr(synthetic, "prepare_synthetic_cli", lambda argv: seen.append(argv) or 0,
                        raising=False)
    assert prepare_main(["synthetic", "--scene", "synth_loop", "--help-me"]) == 0
    assert seen == [["--scene", "synth_loop", "--help-me"]]


def test_colour_image_where_a_mosaic_is_expected(raw_root, tmp_path):
    bad = raw_root / "2014-06-26-08-53-56" / "stereo" / "centre" / f"{image_times()[0]}.png"
    Image.fromarray(rgb_frame(0)).save(bad)
    _prepare_expecting(raw_root, tmp_path, r"expected an 8-bit single-channel Bayer mosaic")


def test_prepare_with_a_camera_model_stores_scaled_intrinsics(raw_root, tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    (models / "stereo_narrow_left.txt").write_text("40.0 42.0 39.5 31.5\n")
    rows, cols = np.mgrid[0:RAW_H, 0:RAW_W].astype(np.float64)
    np.stack([cols.ravel(), rows.ravel()]).tofile(models / "stereo_narrow_left_distortion_lut.bin")
    [plain] = prepare_robotcar(raw_root, tmp_path / "a", "loop", image_size=32, progress=False)
    [undist] = prepare_robotcar(raw_root, tmp_path / "b", "loop", image_size=32,
                                models_dir=models, progress=False)
    meta = read_sequence(undist).meta
    assert meta["undistorted"] is True
    assert meta["camera"] == {"fx": 20.0, "fy": 21.0, "cx": 19.75, "cy": 15.75}
    # an identity look-up table leaves the image as it was
    for a, b in zip(read_sequence(plain).image_paths, read_sequence(undist).image_paths,
                    strict=True):
        np.testing.assert_array_equal(np.asarray(Image.open(a)), np.asarray(Image.open(b)))


def test_a_rerun_repairs_a_damaged_finished_sequence(raw_root, tmp_path, caplog):
    out = tmp_path / "out"
    [seq_dir] = prepare_robotcar(raw_root, out, "loop", image_size=32, progress=False)
    images = read_sequence(seq_dir).image_paths
    content = {p: p.read_bytes() for p in images}
    before = {p: p.stat().st_mtime_ns for p in images}
    # A finished sequence (meta.json there) with one image gone and one of another size.
    images[0].unlink()
    Image.new("RGB", (7, 5)).save(images[1])
    prepare_robotcar(raw_root, out, "loop", image_size=32, progress=False)
    assert "of the 12 images of poses.txt present" in caplog.text
    assert sequence_defect(seq_dir) is None
    for p in images:
        assert p.read_bytes() == content[p]
    assert all(images[k].stat().st_mtime_ns == before[images[k]] for k in range(2, N_IMAGES))


def test_a_concurrent_writer_is_refused_with_one_line(raw_root, tmp_path, capsys):
    scene_dir = tmp_path / "out" / "loop"
    scene_dir.mkdir(parents=True)
    with FileLock(scene_dir / ".prepare.lock", timeout=0):
        status = prepare_main(["robotcar", str(raw_root), "--root", str(tmp_path / "out"),
                               "--scene", "loop", "--image-size", "32", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1
    assert "another robustloc-prepare is writing this scene" in err[0]
    assert sorted(p.name for p in scene_dir.iterdir()) == [".prepare.lock"]


# ---------------------------------------------------------------- the public package's frames


def test_an_image_just_before_the_ins_range_keeps_its_pose(tmp_path, caplog):
    """2014-06-26-08-53-56: the first image 12.2 ms before the first good INS row. The SDK fork
    gives it a pose; on linear motion its rule (continue from row 0 away from the last row read)
    is the motion itself, computed here from the motion model alone."""
    caplog.set_level(logging.INFO, "robustloc.prepare")
    stamps = image_times()
    write_traversal(tmp_path / "raw" / "2014-06-26-08-53-56", ins_start=stamps[0] + 12_200)
    [seq_dir] = prepare_robotcar(tmp_path / "raw", tmp_path / "out", "loop", image_size=32,
                                 progress=False)
    seq = read_sequence(seq_dir)
    np.testing.assert_array_equal(seq.timestamps, stamps)
    np.testing.assert_allclose(seq.poses, ins_to_poses(motion(stamps)), atol=1e-6, rtol=0)
    assert seq.meta["extrapolated"] == [int(stamps[0])]
    assert "1 images within 25 ms of the INS time range kept" in caplog.text


def test_extrapolation_follows_the_sdk_fork_on_curved_motion():
    """Row L is the first INS row at or after the last image; the pose before row 0 continues the
    way from row L to row 0 (translation on that line, rotation R_0 (R_L^T R_0)^delta)."""
    src = T0 + np.arange(0, 20) * DT_INS
    rng = np.random.default_rng(4)
    values = np.column_stack([5736000 + np.cumsum(rng.normal(size=20)),
                              620000 + rng.normal(size=20), 110 + rng.normal(size=20),
                              0.1 * rng.normal(size=(20, 3))])
    poses = ins_to_poses(values)
    query = np.array([src[0] - 12_200, src[3] + 7, src[12] + 10], dtype=np.int64)
    kept, out = extrapolate_poses(src, poses, query)
    assert kept.tolist() == [True, False, False]
    last = 13  # the first row at or after src[12] + 10
    delta = 12_200 / (src[last] - src[0])
    want_t = poses[0, :3, 3] + delta * (poses[0, :3, 3] - poses[last, :3, 3])
    step = Rotation.from_matrix(poses[last, :3, :3].T @ poses[0, :3, :3]).as_rotvec()
    want_r = poses[0, :3, :3] @ Rotation.from_rotvec(delta * step).as_matrix()
    np.testing.assert_allclose(out[0, :3, 3], want_t, atol=1e-8, rtol=0)
    np.testing.assert_allclose(out[0, :3, :3], want_r, atol=1e-10)
    # after the range: the last INS step continued
    kept, out = extrapolate_poses(src, poses, np.array([src[-1] + 10_000]))
    fraction = 1 + 10_000 / DT_INS
    np.testing.assert_allclose(out[0, :3, 3], poses[-2, :3, 3] + fraction * (
        poses[-1, :3, 3] - poses[-2, :3, 3]), atol=1e-8, rtol=0)
    # beyond the tolerance nothing is invented
    kept, _ = extrapolate_poses(src, poses, np.array([src[0] - 25_001, src[-1] + 25_001]))
    assert not kept.any()


def test_full_size_frames_become_128_x_170(tmp_path):
    """The public pipeline's size: torchvision Resize(128) truncates 1280 * 128 / 960 = 170.7."""
    folder = tmp_path / "raw" / "2014-06-26-08-53-56"
    (folder / "stereo" / "centre").mkdir(parents=True)
    stamps = image_times()[:2]
    rows, cols = np.mgrid[0:960, 0:1280]
    for ts in stamps:
        rgb = np.stack([cols % 256, rows % 256, (rows + cols) % 256], axis=-1).astype(np.uint8)
        Image.fromarray(mosaic_gbrg(rgb)).save(folder / "stereo" / "centre" / f"{ts}.png")
    (folder / "stereo.timestamps").write_text("".join(f"{ts} 1\n" for ts in stamps))
    ins = write_traversal(tmp_path / "other" / "t") / "gps"
    (folder / "gps").mkdir()
    (folder / "gps" / "ins.csv").write_bytes((ins / "ins.csv").read_bytes())
    [seq_dir] = prepare_robotcar(tmp_path / "raw", tmp_path / "out", "loop", progress=False)
    seq = read_sequence(seq_dir)
    assert seq.meta["image_size"] == [128, 170] and seq.meta["raw_image_size"] == [960, 1280]
    assert Image.open(seq.image_paths[0]).size == (170, 128)


def test_intrinsics_are_scaled_per_axis(tmp_path):
    """48 x 64 -> 32 x 42 (truncated): x and y scale by 42/64 and 32/48."""
    folder = tmp_path / "raw" / "t"
    (folder / "stereo" / "centre").mkdir(parents=True)
    stamps = image_times()[:3]
    for k, ts in enumerate(stamps):
        Image.fromarray(mosaic_gbrg(rgb_frame(k)[:48, :64])).save(
            folder / "stereo" / "centre" / f"{ts}.png")
    (folder / "stereo.timestamps").write_text("".join(f"{ts} 1\n" for ts in stamps))
    ins = write_traversal(tmp_path / "other" / "t") / "gps"
    (folder / "gps").mkdir()
    (folder / "gps" / "ins.csv").write_bytes((ins / "ins.csv").read_bytes())
    models = tmp_path / "models"
    models.mkdir()
    (models / "stereo_narrow_left.txt").write_text("40.0 42.0 32.0 24.0\n")
    rows, cols = np.mgrid[0:48, 0:64].astype(np.float64)
    np.stack([cols.ravel(), rows.ravel()]).tofile(models / "stereo_narrow_left_distortion_lut.bin")
    [seq_dir] = prepare_robotcar(tmp_path / "raw", tmp_path / "out", "loop", image_size=32,
                                 models_dir=models, progress=False)
    meta = read_sequence(seq_dir).meta
    assert meta["image_size"] == [32, 42]
    assert meta["camera"] == pytest.approx({"fx": 40.0 * 42 / 64, "fy": 42.0 * 32 / 48,
                                            "cx": 32.0 * 42 / 64, "cy": 24.0 * 32 / 48})
