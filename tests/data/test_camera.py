"""udf_lib.data.camera: a calibration without a size field checked against the images, and the
calibration KITTI keeps beside its frame folders."""
from pathlib import Path

import numpy as np
import pytest

from udf_lib.data.camera import CameraError, camera_for, folder_calibration
from udf_lib.data.kitti import write_calib_cam_to_cam, write_odometry_calib
from udf_lib.demo import DATA_SAMPLES

#: The camera of 416 x 128 images (KITTI's, scaled).
K_416 = np.array([[241.7, 0.0, 207.5], [0.0, 241.7, 63.5], [0.0, 0.0, 1.0]])


def sizeless_files(folder: Path, K: np.ndarray, size: tuple[int, int]) -> list[Path]:
    """A ``calib_cam_to_cam.txt`` without its ``S_`` lines and an odometry ``calib.txt`` (which
    has none), both of ``K``."""
    write_calib_cam_to_cam(folder / "full.txt", K, 0.54, size)
    lines = (folder / "full.txt").read_text().splitlines()
    (folder / "calib_cam_to_cam.txt").write_text(
        "\n".join(line for line in lines if not line.startswith("S_")) + "\n")
    write_odometry_calib(folder / "calib.txt", K, 0.54)
    return [folder / "calib_cam_to_cam.txt", folder / "calib.txt"]


def test_a_calibration_without_a_size_is_refused_for_images_of_another_size(tmp_path):
    """Used with 832 x 256 images, a 416 x 128 calibration without S_rect_02 (or an odometry
    calib.txt) used to halve every depth; its principal point gives it away."""
    for path in sizeless_files(tmp_path, K_416, (416, 128)):
        assert camera_for((416, 128), path).fx == pytest.approx(241.7)
        with pytest.raises(CameraError) as e:
            camera_for((832, 256), path)
        message = str(e.value)
        assert message.startswith(f"{path}: its principal point (207.5, 63.5) px lies far "
                                  f"from the centre of these 832x256 images")
        assert "seems to be for 416x128 images" in message
        assert "S_rect_02 832 256" in message and "--fx PX --baseline M" in message
        assert "\n" not in message


def test_a_real_off_centre_principal_point_passes_and_an_implausible_focal_length_does_not(
        tmp_path):
    kitti = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
    write_odometry_calib(tmp_path / "kitti.txt", kitti, 0.54)
    assert camera_for((1242, 375), tmp_path / "kitti.txt").fx == pytest.approx(721.5377)
    tiny_fx = K_416.copy()
    tiny_fx[0, 0] = tiny_fx[1, 1] = 10.0
    write_odometry_calib(tmp_path / "wide.txt", tiny_fx, 0.54)
    with pytest.raises(CameraError, match=r"fx = 10\.0 px is 0\.02 times the width of these "
                                          r"416x128 images"):
        camera_for((416, 128), tmp_path / "wide.txt")


def test_the_calibration_beside_a_kitti_frame_folder_is_found(tmp_path):
    date = DATA_SAMPLES / "raw" / "2011_09_26"
    assert folder_calibration(date / "2011_09_26_drive_0001_sync") == \
        date / "calib_cam_to_cam.txt"
    sequence = DATA_SAMPLES / "odometry" / "sequences" / "00"
    assert folder_calibration(sequence) == sequence / "calib.txt"
    (tmp_path / "left").mkdir()
    assert folder_calibration(tmp_path) is None
    drive = tmp_path / "2011_09_26_drive_0001_sync"
    (drive / "image_02" / "data").mkdir(parents=True)
    assert folder_calibration(drive) is None           # no calib_cam_to_cam.txt beside it
