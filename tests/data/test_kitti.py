"""Tests of udf_lib.data.kitti: exact round trips, the devkit encodings, malformed files."""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from udf_lib.data import kitti
from udf_lib.data.kitti import KittiFormatError

# Calibration lines of KITTI raw 2011_09_26 (cameras 02/03) and odometry sequence 00 (P2/P3):
# baselines (44.85728 + 339.5242) / 721.5377 and (45.38225 + 337.2877) / 718.856.
RAW_P2 = ("7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 "
          "1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03")
RAW_P3 = ("7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 "
          "1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03")
ODO_P2 = ("7.188560e+02 0.000000e+00 6.071928e+02 4.538225e+01 0.000000e+00 7.188560e+02 "
          "1.852157e+02 -1.130887e-01 0.000000e+00 0.000000e+00 1.000000e+00 3.779761e-03")
ODO_P3 = ("7.188560e+02 0.000000e+00 6.071928e+02 -3.372877e+02 0.000000e+00 7.188560e+02 "
          "1.852157e+02 2.369057e+00 0.000000e+00 0.000000e+00 1.000000e+00 4.915215e-03")


def raw_calib_text(p2: str = RAW_P2, p3: str | None = RAW_P3) -> str:
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02",
             "S_02: 1.392000e+03 5.120000e+02", f"P_rect_02: {p2}"]
    if p3 is not None:
        lines.append(f"P_rect_03: {p3}")
    return "\n".join(lines) + "\n"


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    R, _ = cv2.Rodrigues(rng.normal(size=3) * 0.5)
    return R


# ------------------------------------------------------------------------------------ images


def test_image_round_trip_rgb_order(tmp_path: Path) -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (7, 9, 3), dtype=np.uint8)
    kitti.write_image(tmp_path / "sub" / "a.png", rgb)
    np.testing.assert_array_equal(kitti.read_image(tmp_path / "sub" / "a.png"), rgb)
    # OpenCV stores BGR: the blue channel of the file is our channel 2.
    bgr = cv2.imread(str(tmp_path / "sub" / "a.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(bgr[..., 0], rgb[..., 2])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_image_float_is_rounded(tmp_path: Path, dtype: type) -> None:
    values = np.array([0.0, 0.5 / 255 - 1e-4, 0.5 / 255 + 1e-4, 100.4 / 255, 1.0], dtype=dtype)
    rgb = np.repeat(values[None, :, None], 3, axis=2)
    kitti.write_image(tmp_path / "f.png", rgb)
    assert kitti.read_image(tmp_path / "f.png")[0, :, 1].tolist() == [0, 0, 1, 100, 255]


def test_image_float_out_of_range_raises(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        kitti.write_image(tmp_path / "f.png", np.full((2, 2, 3), 1.5))


def test_image_16bit_raises(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "deep.png"), np.zeros((4, 4, 3), np.uint16))
    with pytest.raises(KittiFormatError, match="deep.png.*16-bit"):
        kitti.read_image(tmp_path / "deep.png")


def test_missing_file_names_path(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nothere.png"):
        kitti.read_flow_png(tmp_path / "nothere.png")


def test_not_an_image_raises(tmp_path: Path) -> None:
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(KittiFormatError, match="junk.png"):
        kitti.read_disparity_png(tmp_path / "junk.png")


def test_writes_are_atomic_and_leave_no_temp_files(tmp_path: Path) -> None:
    kitti.write_flow_png(tmp_path / "a" / "b" / "f.png", np.zeros((3, 4, 2)))
    kitti.write_flow_png(tmp_path / "a" / "b" / "f.png", np.ones((3, 4, 2)))  # overwrite
    assert os.listdir(tmp_path / "a" / "b") == ["f.png"]
    assert np.all(kitti.read_flow_png(tmp_path / "a" / "b" / "f.png")[0] == 1.0)


# -------------------------------------------------------------------------------------- flow


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_flow_round_trip_within_resolution(tmp_path: Path, dtype: type) -> None:
    """Values on a 1/1024 grid make 64 u + 2^15 exact in float32: pure truncation, [0, 1/64)."""
    rng = np.random.default_rng(1)
    flow = (rng.integers(-500 * 1024, 500 * 1024, (12, 17, 2)) / 1024).astype(dtype)
    valid = rng.random((12, 17)) > 0.3
    kitti.write_flow_png(tmp_path / "f.png", flow, valid)
    back, back_valid = kitti.read_flow_png(tmp_path / "f.png")
    assert back.dtype == np.float32 and back.shape == (12, 17, 2)
    np.testing.assert_array_equal(back_valid, valid)
    err = flow.astype(np.float64)[valid] - back[valid]  # truncation: always rounds down
    assert err.min() >= 0.0 and err.max() < 1 / 64
    assert err.max() > 0.9 / 64  # the grid really probes the whole code interval
    assert np.all(back[~valid] == 0.0)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_flow_round_trip_arbitrary_values(tmp_path: Path, dtype: type) -> None:
    """Any value: truncation plus the devkit's float32 rounding of 64 u + 2^15 (< 1/256 px)."""
    flow = np.random.default_rng(8).uniform(-511, 511, (64, 64, 2)).astype(dtype)
    kitti.write_flow_png(tmp_path / "f.png", flow)
    err = flow.astype(np.float64) - kitti.read_flow_png(tmp_path / "f.png")[0]
    assert err.min() > -1 / 256 - 1e-4 and err.max() < 1 / 64


def test_flow_multiples_of_1_64_exact_and_all_valid_default(tmp_path: Path) -> None:
    codes = np.random.default_rng(2).integers(-512 * 64, 512 * 64, (5, 6, 2))
    flow = codes / 64.0
    kitti.write_flow_png(tmp_path / "f.png", flow)
    back, valid = kitti.read_flow_png(tmp_path / "f.png")
    np.testing.assert_array_equal(back, flow)
    assert valid.all()


def test_flow_clamped_to_code_range(tmp_path: Path) -> None:
    flow = np.array([[[600.0, -600.0], [511.99, -512.0]]])
    kitti.write_flow_png(tmp_path / "f.png", flow)
    back, _ = kitti.read_flow_png(tmp_path / "f.png")
    largest = (65535 - 32768) / 64  # 511.984375
    np.testing.assert_array_equal(back[0], [[largest, -512.0], [largest, -512.0]])


def test_flow_encoding_bytes_bgr(tmp_path: Path) -> None:
    """The file holds (valid, V, U) in OpenCV's BGR order; invalid pixels are (0, 0, 0)."""
    flow = np.array([[[1.0, -2.0], [3.0, 4.0]]])
    valid = np.array([[True, False]])
    kitti.write_flow_png(tmp_path / "f.png", flow, valid)
    bgr = cv2.imread(str(tmp_path / "f.png"), cv2.IMREAD_UNCHANGED)
    assert bgr.dtype == np.uint16
    assert bgr[0, 0].tolist() == [1, 32768 - 128, 32768 + 64]
    assert bgr[0, 1].tolist() == [0, 0, 0]


def test_flow_decode_hand_written_png(tmp_path: Path) -> None:
    """A PNG made with OpenCV directly: channel 2 is U, channel 1 is V, channel 0 is valid."""
    bgr = np.zeros((2, 3, 3), np.uint16)
    bgr[..., 2] = [[32768 + 64, 32768 - 32, 40000], [0, 65535, 32768]]  # U
    bgr[..., 1] = [[32768, 32768 + 640, 1000], [5, 32768, 32768 - 1]]    # V
    bgr[..., 0] = [[1, 1, 1], [0, 1, 1]]                                # valid
    cv2.imwrite(str(tmp_path / "hand.png"), bgr)
    flow, valid = kitti.read_flow_png(tmp_path / "hand.png")
    np.testing.assert_array_equal(valid, [[True, True, True], [False, True, True]])
    np.testing.assert_array_equal(flow[..., 0], [[1.0, -0.5, (40000 - 32768) / 64],
                                                 [0.0, 32767 / 64, 0.0]])
    np.testing.assert_array_equal(flow[..., 1], [[0.0, 10.0, (1000 - 32768) / 64],
                                                 [0.0, 0.0, -1 / 64]])


def test_flow_encoded_in_float32_like_the_devkit(tmp_path: Path) -> None:
    """float64 input just below a code boundary: float32 arithmetic (devkit) rounds it up."""
    u = (40000 - 32768) / 64 - 1e-12
    assert np.floor(u * 64 + 32768) == 39999  # what float64 arithmetic would store
    kitti.write_flow_png(tmp_path / "f.png", np.array([[[u, 0.0]]]))
    bgr = cv2.imread(str(tmp_path / "f.png"), cv2.IMREAD_UNCHANGED)
    assert bgr[0, 0, 2] == 40000


def test_flow_nonfinite_valid_raises_but_invalid_ignored(tmp_path: Path) -> None:
    flow = np.array([[[np.nan, 0.0], [1.0, 1.0]]])
    with pytest.raises(ValueError, match="finite"):
        kitti.write_flow_png(tmp_path / "f.png", flow)
    kitti.write_flow_png(tmp_path / "f.png", flow, np.array([[False, True]]))
    assert kitti.read_flow_png(tmp_path / "f.png")[0][0, 0].tolist() == [0.0, 0.0]


def test_flow_8bit_raises(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "flow8.png"), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(KittiFormatError, match=r"flow8\.png.*16-bit.*got 8-bit"):
        kitti.read_flow_png(tmp_path / "flow8.png")


def test_flow_1channel_raises(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "flow1.png"), np.zeros((4, 4), np.uint16))
    with pytest.raises(KittiFormatError, match=r"flow1\.png.*got 16-bit with 1 channel"):
        kitti.read_flow_png(tmp_path / "flow1.png")


# --------------------------------------------------------------------------------- disparity


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_disparity_round_trip_within_resolution(tmp_path: Path, dtype: type) -> None:
    rng = np.random.default_rng(3)
    disp = rng.uniform(0.01, 250, (9, 11)).astype(dtype)
    valid = rng.random((9, 11)) > 0.4
    kitti.write_disparity_png(tmp_path / "d.png", disp, valid)
    back, back_valid = kitti.read_disparity_png(tmp_path / "d.png")
    assert back.dtype == np.float32 and back.shape == (9, 11)
    np.testing.assert_array_equal(back_valid, valid)
    err = disp.astype(np.float64)[valid] - back[valid]  # >= 0 up to the float32 cast of disp
    assert err.min() >= -2e-5 and err.max() < 1 / 256
    assert np.all(back[~valid] == 0.0)


def test_disparity_devkit_edge_cases(tmp_path: Path) -> None:
    """Valid pixels never become 0 (max(256 d, 1)); codes clip at 65535; invalid -> 0."""
    disp = np.array([[0.0, 1e-4, -3.0, 300.0, 2.5, 7.0]])
    valid = np.array([[True, True, True, True, True, False]])
    kitti.write_disparity_png(tmp_path / "d.png", disp, valid)
    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.ndim == 2
    assert raw[0].tolist() == [1, 1, 1, 65535, 640, 0]


def test_disparity_3channel_raises(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "disp3.png"), np.zeros((4, 4, 3), np.uint16))
    with pytest.raises(KittiFormatError, match=r"disp3\.png.*1 channel.*got 16-bit with 3"):
        kitti.read_disparity_png(tmp_path / "disp3.png")


def test_disparity_8bit_raises(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "disp8.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(KittiFormatError, match=r"disp8\.png.*16-bit.*got 8-bit"):
        kitti.read_disparity_png(tmp_path / "disp8.png")


# ---------------------------------------------------------------------------------- obj_map


def test_obj_map_round_trip_exact(tmp_path: Path) -> None:
    obj = np.random.default_rng(4).integers(0, 256, (6, 8)).astype(np.int64)
    kitti.write_obj_map(tmp_path / "o.png", obj)
    back = kitti.read_obj_map(tmp_path / "o.png")
    assert back.dtype == np.uint8
    np.testing.assert_array_equal(back, obj)


def test_obj_map_bad_inputs(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="0..255"):
        kitti.write_obj_map(tmp_path / "o.png", np.full((2, 2), 300))
    cv2.imwrite(str(tmp_path / "o16.png"), np.zeros((2, 2), np.uint16))
    with pytest.raises(KittiFormatError, match="o16.png"):
        kitti.read_obj_map(tmp_path / "o16.png")


# ------------------------------------------------------------------------------ calibration


def test_read_real_calib_cam_to_cam(tmp_path: Path) -> None:
    (tmp_path / "calib_cam_to_cam.txt").write_text(raw_calib_text())
    calib = kitti.read_calib_cam_to_cam(tmp_path / "calib_cam_to_cam.txt")
    assert calib.fx == 721.5377
    np.testing.assert_array_equal(calib.K, [[721.5377, 0, 609.5593], [0, 721.5377, 172.854],
                                            [0, 0, 1]])
    assert calib.baseline == pytest.approx((44.85728 + 339.5242) / 721.5377, rel=1e-12)
    assert calib.baseline == pytest.approx(0.5327, abs=1e-4)
    assert calib.P3[0, 3] == -339.5242 and calib.K.dtype == np.float64
    with pytest.raises(ValueError):
        calib.K[0, 0] = 1.0  # read-only


@pytest.mark.parametrize("size", [(64, 32), (1242, 375)])
def test_calib_cam_to_cam_round_trip(tmp_path: Path, size: tuple[int, int]) -> None:
    K = np.array([[707.0493, 0.0, 604.0814], [0.0, 707.0493, 180.5066], [0.0, 0.0, 1.0]])
    K[:2] *= size[0] / 1242
    kitti.write_calib_cam_to_cam(tmp_path / "c" / "calib_cam_to_cam.txt", K, 0.5372, size)
    calib = kitti.read_calib_cam_to_cam(tmp_path / "c" / "calib_cam_to_cam.txt")
    np.testing.assert_array_equal(calib.K, K)
    assert calib.baseline == pytest.approx(0.5372, rel=1e-14)
    text = (tmp_path / "c" / "calib_cam_to_cam.txt").read_text()
    keys = [line.split(":")[0] for line in text.splitlines()]
    expected = ["calib_time", "corner_dist"] + [
        f"{k}_{c}" for c in ("00", "01", "02", "03")
        for k in ("S", "K", "D", "R", "T", "S_rect", "R_rect", "P_rect")]
    assert keys == expected
    assert f"S_rect_02: {size[0]:.6e} {size[1]:.6e}" in text


def test_calib_missing_p_rect_03(tmp_path: Path) -> None:
    (tmp_path / "calib.txt").write_text(raw_calib_text(p3=None))
    with pytest.raises(KittiFormatError, match=r"calib\.txt.*missing key 'P_rect_03'"):
        kitti.read_calib_cam_to_cam(tmp_path / "calib.txt")


def test_calib_p_rect_02_with_11_numbers(tmp_path: Path) -> None:
    (tmp_path / "calib.txt").write_text(raw_calib_text(p2=RAW_P2.rsplit(" ", 1)[0]))
    with pytest.raises(KittiFormatError, match=r"calib\.txt.*'P_rect_02'.*12 numbers, got 11"):
        kitti.read_calib_cam_to_cam(tmp_path / "calib.txt")


def test_calib_non_numeric_and_malformed_line(tmp_path: Path) -> None:
    (tmp_path / "calib.txt").write_text(raw_calib_text(p2=RAW_P2.replace("6.095593e+02", "abc")))
    with pytest.raises(KittiFormatError, match=r"calib\.txt.*non-numeric"):
        kitti.read_calib_cam_to_cam(tmp_path / "calib.txt")
    (tmp_path / "calib2.txt").write_text(raw_calib_text() + "garbage line\n")
    with pytest.raises(KittiFormatError, match=r"calib2\.txt, line 6"):
        kitti.read_calib_cam_to_cam(tmp_path / "calib2.txt")


def test_calib_missing_file() -> None:
    with pytest.raises(FileNotFoundError, match="no_calib.txt"):
        kitti.read_calib_cam_to_cam("/nonexistent/no_calib.txt")


def test_read_real_odometry_calib(tmp_path: Path) -> None:
    p0 = "7.188560e+02 0 6.071928e+02 0 0 7.188560e+02 1.852157e+02 0 0 0 1 0"
    (tmp_path / "calib.txt").write_text(f"P0: {p0}\nP1: {p0}\nP2: {ODO_P2}\nP3: {ODO_P3}\n"
                                        "Tr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n")
    calib = kitti.read_odometry_calib(tmp_path / "calib.txt")
    assert calib.fx == 718.856 and calib.K[1, 2] == 185.2157
    assert calib.baseline == pytest.approx((45.38225 + 337.2877) / 718.856, rel=1e-12)


def test_odometry_calib_round_trip(tmp_path: Path) -> None:
    K = np.array([[40.5, 0.0, 31.25], [0.0, 41.0, 15.5], [0.0, 0.0, 1.0]])
    kitti.write_odometry_calib(tmp_path / "s" / "calib.txt", K, 0.54)
    calib = kitti.read_odometry_calib(tmp_path / "s" / "calib.txt")
    np.testing.assert_array_equal(calib.K, K)
    assert calib.baseline == pytest.approx(0.54, rel=1e-14)
    keys = [line.split(":")[0] for line in (tmp_path / "s" / "calib.txt").read_text().splitlines()]
    assert keys == ["P0", "P1", "P2", "P3", "Tr"]


#: The five raw calibration files of the dates of KITTI raw, as KITTI ships them, in the shared
#: folder beside the repository (absent in a user's clone: the test then skips).
REAL_RAW_CALIB = Path(__file__).resolve().parents[3] / "shared" / "real_kitti" / "raw_calib"
#: Image size of each date (S_rect_02), the variety one training set must take.
RAW_DATE_SIZES = {"2011_09_26": (1242, 375), "2011_09_28": (1224, 370),
                  "2011_09_29": (1238, 374), "2011_09_30": (1226, 370),
                  "2011_10_03": (1241, 376)}


@pytest.mark.skipif(not REAL_RAW_CALIB.is_dir(),
                    reason=f"{REAL_RAW_CALIB}: the real KITTI raw calibration files are not "
                           "here (they are not part of the repository)")
@pytest.mark.parametrize("date", sorted(RAW_DATE_SIZES))
def test_the_real_raw_calibration_files(date: str) -> None:
    """fx and the camera-2/3 baseline exactly as computed from the file's own P_rect_02 and
    P_rect_03 (parsed here independently), on every date's real file."""
    path = REAL_RAW_CALIB / f"calib_cam_to_cam_{date}.txt"
    rows = dict(line.split(":", 1) for line in path.read_text().splitlines() if ":" in line)
    P2 = np.array(rows["P_rect_02"].split(), dtype=float).reshape(3, 4)
    P3 = np.array(rows["P_rect_03"].split(), dtype=float).reshape(3, 4)
    calib = kitti.read_calib_cam_to_cam(path)
    assert calib.fx == P2[0, 0]
    np.testing.assert_array_equal(calib.K, P2[:, :3])
    assert calib.baseline == pytest.approx((P2[0, 3] - P3[0, 3]) / P2[0, 0], rel=1e-15)
    assert 0.53 < calib.baseline < 0.54 and 700 < calib.fx < 725
    w, h = (float(x) for x in rows["S_rect_02"].split())
    assert (w, h) == RAW_DATE_SIZES[date]


def test_odometry_times(tmp_path: Path) -> None:
    (tmp_path / "times.txt").write_text("0.000000e+00\n1.036224e-01\n2.073368e-01\n")
    times = kitti.read_odometry_times(tmp_path / "times.txt")
    np.testing.assert_array_equal(times, [0.0, 0.1036224, 0.2073368])
    assert times.dtype == np.float64
    (tmp_path / "bad.txt").write_text("0.0\n0.1 0.2\n")
    with pytest.raises(KittiFormatError, match=r"bad\.txt, line 2: expected one number"):
        kitti.read_odometry_times(tmp_path / "bad.txt")
    (tmp_path / "back.txt").write_text("0.2\n0.1\n")
    with pytest.raises(KittiFormatError, match="non-decreasing"):
        kitti.read_odometry_times(tmp_path / "back.txt")
    with pytest.raises(FileNotFoundError, match="nothing.txt"):
        kitti.read_odometry_times(tmp_path / "nothing.txt")


def test_kitti2012_calib_has_no_tr(tmp_path: Path) -> None:
    K = np.array([[40.5, 0.0, 31.25], [0.0, 41.0, 15.5], [0.0, 0.0, 1.0]])
    kitti.write_odometry_calib(tmp_path / "000000.txt", K, 0.54, velo_to_cam=False)
    keys = [line.split(":")[0] for line in (tmp_path / "000000.txt").read_text().splitlines()]
    assert keys == ["P0", "P1", "P2", "P3"]
    np.testing.assert_array_equal(kitti.read_odometry_calib(tmp_path / "000000.txt").K, K)


def test_odometry_calib_missing_p3(tmp_path: Path) -> None:
    (tmp_path / "calib.txt").write_text(f"P2: {ODO_P2}\n")
    with pytest.raises(KittiFormatError, match=r"calib\.txt.*'P3'"):
        kitti.read_odometry_calib(tmp_path / "calib.txt")


# ------------------------------------------------------------------------------------ poses


@pytest.mark.parametrize("rows", [3, 4])
def test_odometry_poses_round_trip(tmp_path: Path, rows: int) -> None:
    rng = np.random.default_rng(5)
    poses = np.tile(np.eye(4), (6, 1, 1))
    for P in poses[1:]:
        P[:3, :3] = random_rotation(rng)
        P[:3, 3] = rng.uniform(-300, 300, 3)
    kitti.write_odometry_poses(tmp_path / "poses" / "00.txt", poses[:, :rows])
    back = kitti.read_odometry_poses(tmp_path / "poses" / "00.txt")
    assert back.shape == (6, 4, 4) and back.dtype == np.float64
    np.testing.assert_allclose(back, poses, rtol=1e-9, atol=1e-12)
    lines = (tmp_path / "poses" / "00.txt").read_text().splitlines()
    assert len(lines) == 6 and all(len(line.split()) == 12 for line in lines)


def test_odometry_poses_with_leading_index(tmp_path: Path) -> None:
    (tmp_path / "p.txt").write_text("0 1 0 0 0 0 1 0 0 0 0 1 0\n\n"
                                    "1 1 0 0 0.5 0 1 0 0.25 0 0 1 2.0\n")
    poses = kitti.read_odometry_poses(tmp_path / "p.txt")
    assert poses.shape == (2, 4, 4)
    np.testing.assert_array_equal(poses[1, :3, 3], [0.5, 0.25, 2.0])
    np.testing.assert_array_equal(poses[1, 3], [0, 0, 0, 1])


def test_odometry_pose_line_with_11_numbers(tmp_path: Path) -> None:
    (tmp_path / "09.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(KittiFormatError, match=r"09\.txt, line 2.*12 numbers.*got 11"):
        kitti.read_odometry_poses(tmp_path / "09.txt")


def test_odometry_poses_not_rigid_and_non_numeric(tmp_path: Path) -> None:
    (tmp_path / "p.txt").write_text("2 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(KittiFormatError, match=r"p\.txt, line 1.*not a rotation"):
        kitti.read_odometry_poses(tmp_path / "p.txt")
    assert kitti.read_odometry_poses(tmp_path / "p.txt", rigid_tolerance=None)[0, 0, 0] == 2.0
    (tmp_path / "q.txt").write_text("1 0 0 0 0 1 0 x 0 0 1 0\n")
    with pytest.raises(KittiFormatError, match=r"q\.txt, line 1.*non-numeric"):
        kitti.read_odometry_poses(tmp_path / "q.txt")
    (tmp_path / "empty.txt").write_text("\n")
    with pytest.raises(KittiFormatError, match="empty.txt.*no poses"):
        kitti.read_odometry_poses(tmp_path / "empty.txt")


def test_pose_matrix_round_trip_exact(tmp_path: Path) -> None:
    T = np.eye(4)
    T[:3, :3] = random_rotation(np.random.default_rng(6))
    T[:3, 3] = [0.1, -0.02, 1.3]
    kitti.write_pose_matrix(tmp_path / "pose" / "000000.txt", T)
    np.testing.assert_array_equal(kitti.read_pose_matrix(tmp_path / "pose" / "000000.txt"), T)
    (tmp_path / "bad.txt").write_text(" ".join(["1"] * 15))
    with pytest.raises(KittiFormatError, match="bad.txt.*16 numbers, got 15"):
        kitti.read_pose_matrix(tmp_path / "bad.txt")


def test_depth_npy_round_trip(tmp_path: Path) -> None:
    depth = np.random.default_rng(7).uniform(1, 80, (5, 7))
    kitti.write_depth_npy(tmp_path / "depth" / "000000_10.npy", depth)
    back = kitti.read_depth_npy(tmp_path / "depth" / "000000_10.npy")
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, depth.astype(np.float32))
    np.save(tmp_path / "bad.npy", np.zeros((2, 2, 2), np.float32))
    with pytest.raises(KittiFormatError, match="bad.npy.*2-D"):
        kitti.read_depth_npy(tmp_path / "bad.npy")


def test_stereo_calib_validates_shapes() -> None:
    with pytest.raises(ValueError, match="K must have shape"):
        kitti.StereoCalib(K=np.eye(2), baseline=0.5, P2=np.zeros((3, 4)), P3=np.zeros((3, 4)))


# ----------------------------------------------------------------------- physical plausibility


def _with_entry(p: str, index: int, value: str) -> str:
    """The 12 numbers of ``p`` with number ``index`` (row-major) replaced by ``value``."""
    numbers = p.split()
    numbers[index] = value
    return " ".join(numbers)


@pytest.mark.parametrize("p2, p3, message", [
    (_with_entry(RAW_P2, 0, "0"), RAW_P3, r"fx = P_rect_02\[0,0\] = 0"),
    (_with_entry(RAW_P2, 0, "-7.2e+02"), RAW_P3, "focal lengths must be > 0"),
    (_with_entry(RAW_P2, 5, "0"), RAW_P3, r"fy = P_rect_02\[1,1\] = 0"),
    (RAW_P2, _with_entry(RAW_P3, 3, "3.395242e+02"), r"baseline .* = -0.40.* m must be > 0"),
    (RAW_P2, _with_entry(RAW_P3, 3, "4.485728e+01"), r"baseline .* = 0 m must be > 0"),
])
def test_calib_that_no_rig_can_have_is_refused(tmp_path: Path, p2: str, p3: str,
                                               message: str) -> None:
    """fx = 0 used to raise numpy's LinAlgError later; a negative baseline (P_rect_03's tx with
    the wrong sign) was accepted and gave a rigid-flow EPE of 1.5 million px."""
    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text(raw_calib_text(p2, p3))
    with pytest.raises(KittiFormatError, match=f"calib_cam_to_cam.txt: .*{message}"):
        kitti.read_calib_cam_to_cam(path)


def test_odometry_calib_with_a_negative_baseline_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "calib.txt"
    path.write_text(f"P2: {ODO_P2}\nP3: {_with_entry(ODO_P3, 3, '3.372877e+02')}\n")
    with pytest.raises(KittiFormatError, match=r"calib.txt: the baseline \(P2\[0,3\] - P3"):
        kitti.read_odometry_calib(path)


def test_calib_non_finite_values_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text(raw_calib_text(_with_entry(RAW_P2, 2, "nan")))
    with pytest.raises(KittiFormatError, match="P_rect_02.*non-finite"):
        kitti.read_calib_cam_to_cam(path)


def test_calib_size_comes_from_s_rect_02(tmp_path: Path) -> None:
    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text(raw_calib_text())
    assert kitti.read_calib_cam_to_cam(path).size is None   # S_02 is not S_rect_02
    path.write_text(raw_calib_text() + "S_rect_02: 1.242000e+03 3.750000e+02\n")
    assert kitti.read_calib_cam_to_cam(path).size == (1242, 375)
    path.write_text(raw_calib_text() + "S_rect_02: 1242.5 375\n")
    with pytest.raises(KittiFormatError, match="S_rect_02 must be the image size"):
        kitti.read_calib_cam_to_cam(path)
    kitti.write_calib_cam_to_cam(path, np.array([[50.0, 0, 31.5], [0, 50, 15.5], [0, 0, 1]]),
                                 0.5, (64, 32))
    assert kitti.read_calib_cam_to_cam(path).size == (64, 32)


@pytest.mark.parametrize("bad", ["nan", "inf"])
def test_non_finite_poses_are_refused(tmp_path: Path, bad: str) -> None:
    """A NaN in an odometry pose used to give '--' rows in the tables and exit 0."""
    rows = ["1 0 0 0 0 1 0 0 0 0 1 0", f"1 0 0 0 0 1 0 0 0 0 1 {bad}"]
    (tmp_path / "00.txt").write_text("\n".join(rows) + "\n")
    with pytest.raises(KittiFormatError, match="00.txt, line 2: non-finite"):
        kitti.read_odometry_poses(tmp_path / "00.txt")
    (tmp_path / "000000.txt").write_text(f"1 0 0 {bad}\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(KittiFormatError, match="000000.txt: non-finite"):
        kitti.read_pose_matrix(tmp_path / "000000.txt")


def test_empty_or_truncated_depth_npy_is_a_format_error(tmp_path: Path) -> None:
    """A zero-byte depth/*.npy used to raise numpy's EOFError."""
    (tmp_path / "empty.npy").write_bytes(b"")
    with pytest.raises(KittiFormatError, match="empty.npy: not a readable .npy array "
                                               r"\(an empty file\)"):
        kitti.read_depth_npy(tmp_path / "empty.npy")
    kitti.write_depth_npy(tmp_path / "whole.npy", np.ones((8, 9)))
    (tmp_path / "cut.npy").write_bytes((tmp_path / "whole.npy").read_bytes()[:100])
    with pytest.raises(KittiFormatError, match="cut.npy: not a readable .npy array"):
        kitti.read_depth_npy(tmp_path / "cut.npy")
