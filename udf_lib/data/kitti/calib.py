"""KITTI's calibration files (raw ``calib_cam_to_cam.txt``, odometry ``calib.txt`` and
``times.txt``) as a :class:`StereoCalib`, read and written exactly."""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ...fileio import atomic_write_bytes
from .png import COLOUR_CAMERA_OFFSET, KittiFormatError, PathLike


@dataclass(frozen=True, eq=False)
class StereoCalib:
    """Rectified stereo calibration of the colour cameras 02 (left) and 03 (right).

    Attributes:
        K: ``(3, 3)`` float64 intrinsics in pixels of the full-resolution rectified images.
        baseline: distance in metres from the left to the right camera (the right camera is the
            left one moved by ``+baseline`` along x).
        P2, P3: ``(3, 4)`` float64 rectified projection matrices of cameras 2 and 3.
        size: ``(W, H)`` of the rectified images the calibration belongs to (``S_rect_02``), or
            None where the file does not say (odometry ``calib.txt``).

    The arrays are read-only copies. The readers check the values with
    :func:`check_stereo_calib`.
    """

    K: np.ndarray
    baseline: float
    P2: np.ndarray
    P3: np.ndarray
    size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        for name, shape in (("K", (3, 3)), ("P2", (3, 4)), ("P3", (3, 4))):
            value = np.array(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"StereoCalib.{name} must have shape {shape}, got {value.shape}")
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        object.__setattr__(self, "baseline", float(self.baseline))

    @property
    def fx(self) -> float:
        """Horizontal focal length in pixels, ``K[0, 0]``."""
        return float(self.K[0, 0])

    @classmethod
    def from_projections(cls, P2: np.ndarray, P3: np.ndarray,
                         size: tuple[int, int] | None = None) -> "StereoCalib":
        """``K = P2[:3, :3]``, ``baseline = (P2[0, 3] - P3[0, 3]) / fx`` (NaN where ``fx`` is
        0: :func:`check_stereo_calib` refuses it)."""
        P2 = np.asarray(P2, dtype=np.float64)
        P3 = np.asarray(P3, dtype=np.float64)
        fx = P2[0, 0]
        baseline = (P2[0, 3] - P3[0, 3]) / fx if fx != 0 else float("nan")
        return cls(K=P2[:, :3], baseline=baseline, P2=P2, P3=P3, size=size)


def check_stereo_calib(calib: StereoCalib, where: str, keys: tuple[str, str]) -> StereoCalib:
    """Refuse a calibration that no rectified stereo rig can have; returns ``calib``.

    Checked: every number finite; ``fx = K[0, 0] > 0`` and ``fy = K[1, 1] > 0`` (pixels);
    ``baseline > 0`` metres (the right camera at ``+baseline`` along x: a negative one means
    the sign of ``P3``'s ``tx`` is wrong, and every depth would come out negative).

    Args:
        where: the file, for the message.
        keys: the names of ``P2`` and ``P3`` in that file, e.g. ``("P_rect_02", "P_rect_03")``.

    Raises:
        KittiFormatError: naming ``where``, the value and what it must be.
    """
    p2, p3 = keys
    if not (np.all(np.isfinite(calib.P2)) and np.all(np.isfinite(calib.P3))):
        raise KittiFormatError(f"{where}: {p2} / {p3} hold non-finite values")
    fx, fy = calib.K[0, 0], calib.K[1, 1]
    if not (fx > 0 and fy > 0):
        raise KittiFormatError(f"{where}: focal lengths must be > 0 pixels, got fx = {p2}[0,0] = "
                               f"{fx:g}, fy = {p2}[1,1] = {fy:g}")
    if not (np.isfinite(calib.baseline) and calib.baseline > 0):
        raise KittiFormatError(
            f"{where}: the baseline ({p2}[0,3] - {p3}[0,3]) / fx = {calib.baseline:g} m must be "
            f"> 0 (the right camera 3 lies at +baseline along x, so {p3}[0,3] = -fx baseline); "
            f"check the sign of {p3}[0,3]")
    return calib


def _read_key_values(path: PathLike) -> dict[str, str]:
    """Parse ``key: values`` lines (split at the first colon; ``calib_time`` has colons)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    entries: dict[str, str] = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            if not line.strip():
                continue
            key, sep, values = line.partition(":")
            if not sep:
                raise KittiFormatError(f"{path}, line {number}: expected 'key: values', "
                                       f"got {line.strip()[:60]!r}")
            entries[key.strip()] = values.strip()
    return entries


def _numbers(entries: dict[str, str], key: str, shape: tuple[int, ...],
             path: PathLike) -> np.ndarray:
    """The values of ``key`` as a float64 array of ``shape``, or a KittiFormatError."""
    if key not in entries:
        raise KittiFormatError(f"{path}: missing key {key!r}")
    fields = entries[key].split()
    try:
        values = np.array([float(x) for x in fields], dtype=np.float64)
    except ValueError:
        raise KittiFormatError(f"{path}: key {key!r} has non-numeric values: "
                               f"{entries[key][:60]!r}") from None
    expected = int(np.prod(shape))
    if values.size != expected:
        raise KittiFormatError(f"{path}: key {key!r} must have {expected} numbers, "
                               f"got {values.size}")
    if not np.all(np.isfinite(values)):
        raise KittiFormatError(f"{path}: key {key!r} has non-finite values")
    return values.reshape(shape)


def _check_K(K: np.ndarray, baseline: float) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got {K.shape}")
    if not baseline > 0:
        raise ValueError(f"baseline must be positive (metres), got {baseline}")
    return K


def _format_row(values: np.ndarray) -> str:
    """KITTI's ``%e`` look (``7.215377e+02``) with as many digits as an exact round trip needs."""
    return " ".join(np.format_float_scientific(float(x), unique=True, min_digits=6, exp_digits=2)
                    for x in np.ravel(values))


def _rectified_projection(K: np.ndarray, x_position: float) -> np.ndarray:
    """``P = K [I | -c]`` for a rectified camera at ``c = (x_position, 0, 0)``."""
    P = np.zeros((3, 4))
    P[:, :3] = K
    P[:, 3] = K @ np.array([-x_position, 0.0, 0.0])
    return P


def _camera_positions(baseline: float) -> dict[str, float]:
    """x position of cameras 00..03 in camera-00 coordinates: grey and colour pairs, each pair
    ``baseline`` apart, the colour pair shifted by :data:`COLOUR_CAMERA_OFFSET`."""
    return {"00": 0.0, "01": baseline,
            "02": COLOUR_CAMERA_OFFSET, "03": COLOUR_CAMERA_OFFSET + baseline}


def read_calib_cam_to_cam(path: PathLike) -> StereoCalib:
    """Read a raw or KITTI 2015 ``calib_cam_to_cam.txt``.

    ``K = P_rect_02[:3, :3]`` and ``baseline = (P_rect_02[0, 3] - P_rect_03[0, 3]) / fx``
    (about 0.5327 m for KITTI); ``size`` from ``S_rect_02`` where the file has it. Only
    ``P_rect_02`` and ``P_rect_03`` are required.

    Raises:
        FileNotFoundError: no file at ``path``.
        KittiFormatError: a malformed line, a missing key, a wrong count of numbers,
            non-numeric values, an ``S_rect_02`` that is not two positive whole numbers, or a
            calibration :func:`check_stereo_calib` refuses.
    """
    entries = _read_key_values(path)
    size = None
    if "S_rect_02" in entries:
        w, h = _numbers(entries, "S_rect_02", (2,), path)
        if not (w == int(w) and h == int(h) and w > 0 and h > 0):
            raise KittiFormatError(f"{path}: S_rect_02 must be the image size W H in whole "
                                   f"pixels, got {entries['S_rect_02'][:60]!r}")
        size = (int(w), int(h))
    calib = StereoCalib.from_projections(_numbers(entries, "P_rect_02", (3, 4), path),
                                         _numbers(entries, "P_rect_03", (3, 4), path), size)
    return check_stereo_calib(calib, str(path), ("P_rect_02", "P_rect_03"))


def write_calib_cam_to_cam(path: PathLike, K: np.ndarray, baseline: float,
                           size: tuple[int, int],
                           calib_time: str = "01-Jan-2019 00:00:00") -> None:
    """Write a complete ``calib_cam_to_cam.txt`` for an ideal rectified rig.

    Cameras 00/01 (grey) and 02/03 (colour) all have intrinsics ``K``, no distortion and no
    rotation; each pair is ``baseline`` apart along x and the colour pair sits 6 cm left of the
    grey pair, as in KITTI. ``T_xx`` maps camera-00 coordinates to camera xx and
    ``P_rect_xx = K [I | T_xx]``, so :func:`read_calib_cam_to_cam` returns ``K`` exactly and
    ``baseline`` to within float64 rounding.

    Args:
        K: ``(3, 3)`` intrinsics in pixels of images of ``size``.
        baseline: stereo baseline in metres (> 0).
        size: ``(W, H)`` image size in pixels.
        calib_time: the ``calib_time`` string.
    """
    K = _check_K(K, baseline)
    width, height = (int(s) for s in size)
    lines = [f"calib_time: {calib_time}", "corner_dist: 9.950000e-02"]
    for cam, x in _camera_positions(baseline).items():
        T = np.array([-x, 0.0, 0.0])
        lines += [
            f"S_{cam}: {_format_row([width, height])}",
            f"K_{cam}: {_format_row(K)}",
            f"D_{cam}: {_format_row(np.zeros(5))}",
            f"R_{cam}: {_format_row(np.eye(3))}",
            f"T_{cam}: {_format_row(T)}",
            f"S_rect_{cam}: {_format_row([width, height])}",
            f"R_rect_{cam}: {_format_row(np.eye(3))}",
            f"P_rect_{cam}: {_format_row(_rectified_projection(K, x))}",
        ]
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())


def read_odometry_calib(path: PathLike) -> StereoCalib:
    """Read an odometry ``sequences/SS/calib.txt``; K and baseline come from ``P2`` and ``P3``
    (the only keys required).

    Raises:
        FileNotFoundError, KittiFormatError: as :func:`read_calib_cam_to_cam`.
    """
    entries = _read_key_values(path)
    calib = StereoCalib.from_projections(_numbers(entries, "P2", (3, 4), path),
                                         _numbers(entries, "P3", (3, 4), path))
    return check_stereo_calib(calib, str(path), ("P2", "P3"))


def read_odometry_times(path: PathLike) -> np.ndarray:
    """Read an odometry ``sequences/SS/times.txt``: one timestamp per frame, in seconds from
    the sequence's start (KITTI writes ``%e``, e.g. ``1.036224e-01``).

    Returns:
        ``(N,)`` float64 seconds, non-decreasing.

    Raises:
        FileNotFoundError: no file at ``path``.
        KittiFormatError: a line that is not one number, a non-finite or decreasing time.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    times = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                (value,) = (float(x) for x in line.split())
            except ValueError:
                raise KittiFormatError(f"{path}, line {number}: expected one number (seconds), "
                                       f"got {line.strip()[:60]!r}") from None
            times.append(value)
    out = np.array(times, dtype=np.float64)
    if not np.all(np.isfinite(out)) or np.any(np.diff(out) < 0):
        raise KittiFormatError(f"{path}: times must be finite and non-decreasing")
    return out


#: Velodyne-to-camera-0 transform written by :func:`write_odometry_calib`: the axis permutation
#: from the lidar frame (x forward, y left, z up) to the camera frame (x right, y down, z forward).
VELO_TO_CAM = np.array([[0.0, -1.0, 0.0, 0.0],
                        [0.0, 0.0, -1.0, 0.0],
                        [1.0, 0.0, 0.0, 0.0]])


def write_odometry_calib(path: PathLike, K: np.ndarray, baseline: float,
                         velo_to_cam: bool = True) -> None:
    """Write an odometry ``calib.txt`` (``P0``..``P3``, ``Tr``) for the rig of
    :func:`write_calib_cam_to_cam`; ``Tr`` is :data:`VELO_TO_CAM`. ``velo_to_cam=False`` leaves
    out ``Tr``: a KITTI 2012 ``calib/NNNNNN.txt`` (``P0``..``P3`` only; read it with
    :func:`read_odometry_calib`)."""
    K = _check_K(K, baseline)
    lines = [f"P{i}: {_format_row(_rectified_projection(K, x))}"
             for i, x in enumerate(_camera_positions(baseline).values())]
    if velo_to_cam:
        lines.append(f"Tr: {_format_row(VELO_TO_CAM)}")
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())
