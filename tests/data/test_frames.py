"""Training on one's own frames: FramePairs (udf_lib.data.datasets.frames), the camera
(udf_lib.data.camera), what a --data path is (udf_lib.data.sources), the config's camera."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from udf_lib.data.camera import CameraError, camera_for
from udf_lib.data.datasets import (DatasetError, FramePairs, RawPairs, frame_folders,
                                   training_pairs)
from udf_lib.data.kitti import read_calib_cam_to_cam, write_odometry_calib
from udf_lib.data.sources import check_training_source, training_source
from udf_lib.demo import DATA_SAMPLES
from udf_lib.train_config import TrainConfig, config_from_dict, config_to_dict

RAW = DATA_SAMPLES / "raw"
DATE = RAW / "2011_09_26"
DRIVE = DATE / "2011_09_26_drive_0001_sync"
CALIB = DATE / "calib_cam_to_cam.txt"


def plain_copy(out: Path, count: int = 4, left: str = "left", right: str = "right") -> Path:
    """The first ``count`` stereo frames of rendered drive 1 copied into ``out/left``,
    ``out/right`` (or other folder names), file names unchanged."""
    for cam, name in (("image_02", left), ("image_03", right)):
        (out / name).mkdir(parents=True)
        for path in sorted((DRIVE / cam / "data").iterdir())[:count]:
            shutil.copy(path, out / name / path.name)
    return out


def write_random_frames(folder: Path, names: list[str], w: int, h: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        assert cv2.imwrite(str(folder / name), rng.integers(0, 256, (h, w, 3), dtype=np.uint8))


# ------------------------------------------------------------------ items as RawPairs gives them


@pytest.mark.parametrize("size", [(208, 64), None])
def test_frame_pairs_equal_raw_pairs_of_the_same_frames(tmp_path, size):
    """A rendered drive copied into left/ right/ with its own calibration file gives the items
    RawPairs gives for that drive, tensor for tensor, augmentations (mirror, time order,
    photometric) and epochs included (drive 1 is the first of data_samples/raw: same
    indices, same coin flips; standing cameras too)."""
    plain = plain_copy(tmp_path / "plain")
    kwargs = dict(augment=True, seed=3, photometric=True, standing=0.3)
    ours = FramePairs(plain, size, calib=CALIB, **kwargs)
    raw = RawPairs(RAW, size, **kwargs)
    assert len(ours) == 3 and ours.image_size == (416, 128)
    flips = set()
    for epoch in (0, 1):
        ours.set_epoch(epoch)
        raw.set_epoch(epoch)
        for i in range(len(ours)):
            a, b = ours[i], raw[i]
            assert a.keys() == b.keys() == {"L1", "R1", "L2", "R2", "K", "baseline",
                                            "mirrored", "time_swapped", "standing"}
            for key in a:
                assert a[key].dtype == b[key].dtype and torch.equal(a[key], b[key]), (i, key)
            flips.add((bool(a["mirrored"]), bool(a["time_swapped"])))
    assert len(flips) >= 3          # the comparison covered the augmentations
    if size is not None:
        assert ours[0]["L1"].shape == (3, size[1], size[0])


def test_fx_and_baseline_give_the_centred_camera_scaled_to_the_training_size(tmp_path):
    """``--fx F --baseline B`` of 416x128 frames trained at 208x64: K = [[F/2, 0, 415/4],
    [0, F/2, 127/4], [0, 0, 1]] (fx and cx times 208/416, fy and cy times 64/128; the principal
    point at the centre (W0 - 1)/2, (H0 - 1)/2), baseline B; the images as RawPairs's."""
    plain = plain_copy(tmp_path / "plain")
    fx = 241.67446312399355
    ours = FramePairs(plain, (208, 64), fx=fx, baseline=0.54)
    item = ours[1]
    expected = torch.tensor([[fx / 2, 0.0, 415 / 4], [0.0, fx / 2, 127 / 4], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(item["K"], expected, rtol=1e-6, atol=1e-5)
    assert item["baseline"].item() == pytest.approx(0.54)
    raw = RawPairs(RAW, (208, 64))[1]
    for key in ("L1", "R1", "L2", "R2"):
        assert torch.equal(item[key], raw[key]), key
    # the rendered drive's own calibration: its baseline is 0.54 m too
    assert read_calib_cam_to_cam(CALIB).baseline == pytest.approx(0.54)


@pytest.mark.parametrize("layout", [("image_02", "image_03"), ("image_02/data", "image_03/data")])
def test_frames_of_any_size_and_name_jpeg_or_png_in_kitti_folder_names(tmp_path, layout):
    """JPEG and PNG frames of 300x100 named in any way are paired in name order, resized to
    the training size as cv2.resize (INTER_AREA) of the decoded files does, and K scaled by
    W/W0, H/H0; a calib.txt (P2/P3) gives the camera."""
    names = ["a_frame.jpg", "b_frame.png", "c_frame.JPG"]
    write_random_frames(tmp_path / "own" / layout[0], names, 300, 100, seed=1)
    write_random_frames(tmp_path / "own" / layout[1], names, 300, 100, seed=2)
    (tmp_path / "own" / layout[0] / "notes.txt").write_text("not a frame")
    K = np.array([[250.0, 0.0, 148.0], [0.0, 260.0, 51.0], [0.0, 0.0, 1.0]])
    write_odometry_calib(tmp_path / "calib.txt", K, 0.3)
    data = FramePairs(tmp_path / "own", (64, 32), calib=tmp_path / "calib.txt")
    assert len(data) == 2
    assert data.pairs[1][0] == tuple(str(tmp_path / "own" / f / n) for f, n in
                                     ((layout[0], names[1]), (layout[1], names[1]),
                                      (layout[0], names[2]), (layout[1], names[2])))
    item = data[1]
    bgr = cv2.imread(str(tmp_path / "own" / layout[1] / names[2])).astype(np.float32) / 255
    truth = cv2.resize(bgr[:, :, ::-1], (64, 32), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(item["R2"].permute(1, 2, 0).numpy(), truth, atol=1e-6)
    expected = K * np.array([[64 / 300], [32 / 100], [1.0]])
    np.testing.assert_allclose(item["K"].numpy(), expected, rtol=1e-6)
    assert item["baseline"].item() == pytest.approx(0.3)


def test_training_pairs_builds_frame_pairs_for_split_frames(tmp_path):
    plain = plain_copy(tmp_path / "plain")
    data = training_pairs(plain, "frames", (64, 32), fx=100.0, baseline=0.5, augment=True,
                          seed=1, time_swap=False)
    assert type(data) is FramePairs and len(data) == 3 and not data.time_swap
    with pytest.raises(DatasetError, match="has its own calibration"):
        training_pairs(RAW, "all", (64, 32), fx=100.0, baseline=0.5)


# ------------------------------------------------------------------------------ every refusal


def test_a_missing_right_frame_is_named(tmp_path):
    plain = plain_copy(tmp_path / "plain")
    (plain / "right" / "0000000002.png").unlink()
    with pytest.raises(DatasetError, match=r"right/0000000002\.png: missing right frame for "
                                           r".*left/0000000002\.png"):
        FramePairs(plain, (64, 32), fx=100.0, baseline=0.5)


def test_left_and_right_of_different_frame_counts_are_refused(tmp_path):
    plain = plain_copy(tmp_path / "plain")
    shutil.copy(DRIVE / "image_03" / "data" / "0000000010.png", plain / "right")
    with pytest.raises(DatasetError, match=r"right: 5 frames, but .*left has 4 .*0000000010"):
        FramePairs(plain, (64, 32), fx=100.0, baseline=0.5)


def test_fewer_than_two_frames_are_refused(tmp_path):
    plain = plain_copy(tmp_path / "plain", count=1)
    with pytest.raises(DatasetError, match=r"left: 1 frame\(s\).*at least two"):
        FramePairs(plain, (64, 32), fx=100.0, baseline=0.5)


def test_no_camera_and_a_calibration_of_another_size_are_refused(tmp_path):
    plain = plain_copy(tmp_path / "plain")
    with pytest.raises(CameraError, match="need the camera: --calib FILE .* or --fx PX "
                                          "--baseline M"):
        FramePairs(plain, (64, 32))
    small = tmp_path / "small"
    for side in ("left", "right"):
        (small / side).mkdir(parents=True)
        for path in sorted((plain / side).iterdir()):
            image = cv2.imread(str(path))
            cv2.imwrite(str(small / side / path.name), cv2.resize(image, (208, 64)))
    with pytest.raises(CameraError, match=r"calib_cam_to_cam\.txt: a calibration of 416x128 "
                                          r"images \(S_rect_02\), but the images are 208x64"):
        FramePairs(small, (64, 32), calib=CALIB)
    with pytest.raises(CameraError, match="go together"):
        FramePairs(plain, (64, 32), fx=100.0)


def test_frames_of_another_size_than_the_first_are_refused_by_name(tmp_path):
    plain = plain_copy(tmp_path / "plain")
    path = plain / "right" / "0000000003.png"
    cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path)), (200, 100)))
    data = FramePairs(plain, (64, 32), fx=100.0, baseline=0.5)
    data[0]
    with pytest.raises(ValueError, match=r"right/0000000003\.png: image size \(200, 100\) "
                                         r"differs"):
        data[2]


def test_a_left_folder_without_its_right_folder_is_named(tmp_path):
    plain = plain_copy(tmp_path / "plain")
    shutil.rmtree(plain / "right")
    with pytest.raises(DatasetError, match=r"plain/right: missing folder"):
        frame_folders(plain)
    shutil.rmtree(plain / "left")
    assert frame_folders(plain) is None
    with pytest.raises(DatasetError, match="no left/ and right/"):
        FramePairs(plain, (64, 32), fx=100.0, baseline=0.5)


# ------------------------------------------------------------------------- what --data is


def test_training_source_tells_the_inputs_apart(tmp_path):
    plain = plain_copy(tmp_path / "plain")
    assert training_source(RAW).kind == "kitti"
    assert training_source(DATA_SAMPLES / "odometry").kind == "kitti"
    assert training_source(plain).kind == "frames"
    assert training_source(DRIVE).kind == "frames"        # image_02/data, image_03/data
    videos = tmp_path / "videos"
    videos.mkdir()
    (videos / "left.avi").write_bytes(b"x")
    with pytest.raises(ValueError, match="exactly one left.<ext> and one right.<ext>"):
        training_source(videos)
    (videos / "right.avi").write_bytes(b"x")
    source = training_source(videos)
    assert (source.kind, source.left, source.right) == ("video", videos / "left.avi",
                                                        videos / "right.avi")
    sbs = training_source(videos / "left.avi", side_by_side=True)
    assert sbs.side_by_side and sbs.right is None
    with pytest.raises(DatasetError, match="no such file or folder"):
        training_source(tmp_path / "missing")
    with pytest.raises(DatasetError, match="neither a KITTI raw folder"):
        training_source(DATE / "2011_09_26_drive_0001_sync" / "image_02")
    with pytest.raises(ValueError, match=r"--side-by-side: for a video .* a KITTI layout"):
        training_source(RAW, side_by_side=True)
    with pytest.raises(ValueError, match=r"--right: for a video .* a folder of frames"):
        training_source(plain, right=videos / "right.avi")
    with pytest.raises(ValueError, match="needs the right camera's video"):
        training_source(videos / "left.avi")


def test_check_training_source_refuses_a_camera_for_a_kitti_layout(tmp_path):
    check_training_source(training_source(RAW))
    with pytest.raises(CameraError, match="has its own calibration"):
        check_training_source(training_source(RAW), fx=100.0, baseline=0.5)
    check_training_source(training_source(plain_copy(tmp_path / "p")), fx=100.0, baseline=0.5)


# ------------------------------------------------------------------ the camera and the config


def test_camera_for_is_the_data_layers_and_predict_keeps_its_error_type(tmp_path):
    from udf_lib.predict import PredictInputError
    from udf_lib.predict import camera_for as predict_camera_for

    camera = camera_for((416, 128), CALIB)
    np.testing.assert_array_equal(camera.K, read_calib_cam_to_cam(CALIB).K)
    assert issubclass(CameraError, ValueError)
    with pytest.raises(CameraError, match="no such calibration file"):
        camera_for((416, 128), tmp_path / "none.txt")
    with pytest.raises(PredictInputError, match="no such calibration file"):
        predict_camera_for((416, 128), tmp_path / "none.txt")
    pinhole = camera_for((101, 51), fx=80.0, baseline=0.25)
    np.testing.assert_array_equal(pinhole.K, [[80.0, 0.0, 50.0], [0.0, 80.0, 25.0],
                                              [0.0, 0.0, 1.0]])
    assert pinhole.baseline == pytest.approx(0.25)


def test_the_data_layer_does_not_import_predict_or_train():
    code = ("import sys, udf_lib.data.camera, udf_lib.data.sources, udf_lib.data.videos, "
            "udf_lib.data.datasets; "
            "print(any(m.startswith(('udf_lib.predict', 'udf_lib.train')) for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_the_camera_lives_in_the_config_and_old_configs_load_unchanged():
    tutorial = TrainConfig.preset("tutorial")
    assert (tutorial.data.calib, tutorial.data.fx, tutorial.data.baseline) == (None,) * 3
    old = config_to_dict(tutorial)
    for key in ("calib", "fx", "baseline"):
        del old["data"][key]
    assert config_from_dict(old) == tutorial
    own = tutorial.set("data.split", "frames").set("data.fx", 700).set("data.baseline", 0.5)
    assert config_from_dict(config_to_dict(own)) == own and own.data.fx == 700.0
    assert own.data.camera() == {"calib": None, "fx": 700.0, "baseline": 0.5}
    for path, value in (("data.fx", -1.0), ("data.baseline", 0.0), ("data.fx", float("nan")),
                        ("data.calib", "")):
        with pytest.raises(ValueError, match=path):
            tutorial.set(path, value)
