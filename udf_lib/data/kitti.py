"""KITTI file formats, read and written exactly as the KITTI devkits do.

Formats (``shared/reference/metrics.md`` section 1, ``conventions.md``):

* **Colour image**: 8-bit, 3-channel PNG; returned as RGB ``(H, W, 3)`` uint8.
* **Flow PNG** (``flow_occ/``, ``flow_noc/``): 16-bit, 3 channels, channel order R, G, B =
  ``U, V, valid`` with ``u = (U - 2^15) / 64`` and ``v = (V - 2^15) / 64`` pixels. OpenCV reads and
  writes BGR, so channel 2 of an OpenCV array is ``U``. Range about +-512 px, resolution 1/64 px.
* **Disparity PNG** (``disp_occ_0/``, ``disp_noc_0/``): 1-channel uint16, ``d = value / 256`` px,
  ``value == 0`` means "no ground truth".
* **Object map** (``obj_map/``): 1-channel uint8, 0 background, > 0 object index.
* **Calibration**: ``calib_cam_to_cam.txt`` (raw and KITTI 2015, keys ``P_rect_02``/``P_rect_03``)
  and odometry ``calib.txt`` (keys ``P0``..``P3``, ``Tr``; KITTI 2012's ``calib/NNNNNN.txt`` has
  ``P0``..``P3`` only); all are ``key: values`` lines.
* **Odometry times** (``sequences/SS/times.txt``): one number per line, seconds.
* **Odometry poses** (``poses/SS.txt``): a line of 12 numbers per frame, the row-major 3x4
  camera-to-world pose of the left camera.

udf extras that KITTI lacks (written by the renderer, read by :mod:`udf_lib.data.datasets`):

* ``depth/NNNNNN_10.npy``: float32 ``(H, W)`` depth in metres (:func:`read_depth_npy`).
* ``pose/NNNNNN.txt``: 16 numbers, the row-major 4x4 ``T12`` mapping camera-1 coordinates to
  camera-2 coordinates (:func:`read_pose_matrix`).

Every writer creates the parent folders and writes atomically (a temporary file in the same
folder, then ``os.replace``), so a crash never leaves a half-written file under the final name.
Never read 16-bit PNGs with Pillow: it silently converts 48-bit RGB to 8 bits.
"""
from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import cv2
import numpy as np

from ..fileio import atomic_write_bytes

__all__ = [
    "KittiFormatError",
    "StereoCalib",
    "read_image",
    "write_image",
    "read_flow_png",
    "write_flow_png",
    "read_disparity_png",
    "write_disparity_png",
    "read_obj_map",
    "write_obj_map",
    "check_stereo_calib",
    "read_calib_cam_to_cam",
    "write_calib_cam_to_cam",
    "read_odometry_calib",
    "write_odometry_calib",
    "read_odometry_times",
    "read_odometry_poses",
    "write_odometry_poses",
    "read_pose_matrix",
    "write_pose_matrix",
    "read_depth_npy",
    "write_depth_npy",
]

PathLike = Union[str, os.PathLike]

#: Offset of the flow PNG encoding, ``U = 64 u + 2^15``.
FLOW_OFFSET = 32768.0
#: Flow PNG resolution: 64 codes per pixel of flow.
FLOW_SCALE = 64.0
#: Disparity PNG resolution: 256 codes per pixel of disparity.
DISP_SCALE = 256.0
#: Position of the colour cameras 02/03 relative to the grey cameras 00/01 along x (metres) in the
#: calibration files written here; KITTI's colour cameras sit about 6 cm left of the grey ones.
COLOUR_CAMERA_OFFSET = -0.06


class KittiFormatError(ValueError):
    """A file that exists but does not hold what its KITTI format requires."""


# --------------------------------------------------------------------------------------------
# Atomic writing and checked reading


def _write_png(path: PathLike, array: np.ndarray, compression: int = 9) -> None:
    # Level 9 (default): the slowest, smallest encoding (about half the size of OpenCV's default
    # level 1 on the rendered world); the pixels are identical at any level.
    ok, buf = cv2.imencode(".png", array, [cv2.IMWRITE_PNG_COMPRESSION, int(compression)])
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode a PNG from an array of shape "
                      f"{array.shape} and dtype {array.dtype}")
    atomic_write_bytes(path, buf.tobytes())


def _read_png(path: PathLike) -> np.ndarray:
    """Read an image file unchanged (bit depth and channels kept; OpenCV's BGR order)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    array = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if array is None:
        raise KittiFormatError(f"{path}: not a readable image file")
    return array


def _describe(array: np.ndarray) -> str:
    channels = 1 if array.ndim == 2 else array.shape[2]
    bits = array.dtype.itemsize * 8
    return f"{bits}-bit with {channels} channel{'s' if channels != 1 else ''}"


def _check_hw(array: np.ndarray, name: str, ndim: int, channels: int | None = None) -> None:
    if array.ndim != ndim or (channels is not None and array.shape[-1] != channels):
        shape = "(H, W)" if ndim == 2 else f"(H, W, {channels})"
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")


def _valid_mask(valid: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    if valid is None:
        return np.ones(shape, dtype=bool)
    valid = np.asarray(valid)
    if valid.shape != shape:
        raise ValueError(f"valid must have shape {shape}, got {valid.shape}")
    return valid.astype(bool)


# --------------------------------------------------------------------------------------------
# Images


def read_image(path: PathLike) -> np.ndarray:
    """Read an 8-bit colour PNG as RGB.

    Returns:
        ``(H, W, 3)`` uint8, RGB order. An alpha channel, if present, is dropped.

    Raises:
        FileNotFoundError: no file at ``path``.
        KittiFormatError: not an 8-bit image with 3 or 4 channels.
    """
    bgr = _read_png(path)
    if bgr.dtype != np.uint8 or bgr.ndim != 3 or bgr.shape[2] not in (3, 4):
        raise KittiFormatError(f"{path}: a colour image must be 8-bit with 3 channels, "
                               f"got {_describe(bgr)}")
    return np.ascontiguousarray(bgr[:, :, 2::-1])


def write_image(path: PathLike, rgb: np.ndarray) -> None:
    """Write an RGB image as an 8-bit PNG.

    Args:
        rgb: ``(H, W, 3)`` uint8, or floating point in ``[0, 1]`` (converted to
            ``round(255 x)``; values outside ``[0, 1]`` or non-finite raise ``ValueError``).
    """
    rgb = np.asarray(rgb)
    _check_hw(rgb, "rgb", 3, 3)
    if np.issubdtype(rgb.dtype, np.floating):
        if not np.all((rgb >= 0.0) & (rgb <= 1.0)):
            raise ValueError(f"{path}: a float image must lie in [0, 1] (clip it first), got "
                             f"values in [{np.nanmin(rgb)}, {np.nanmax(rgb)}]")
        rgb = np.round(rgb * 255.0).astype(np.uint8)
    elif rgb.dtype != np.uint8:
        raise ValueError(f"{path}: rgb must be uint8 or float in [0, 1], got {rgb.dtype}")
    _write_png(path, np.ascontiguousarray(rgb[:, :, ::-1]))


# --------------------------------------------------------------------------------------------
# Optical flow


def read_flow_png(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a KITTI flow PNG (devkit ``readFlowField``).

    Returns:
        ``(flow, valid)``: flow ``(H, W, 2)`` float32 ``(u, v)`` in pixels, 0 where invalid;
        valid ``(H, W)`` bool (the blue channel is > 0).

    Raises:
        KittiFormatError: not a 16-bit, 3-channel PNG.
    """
    bgr = _read_png(path)
    if bgr.dtype != np.uint16 or bgr.ndim != 3 or bgr.shape[2] != 3:
        raise KittiFormatError(f"{path}: a KITTI flow PNG must be 16-bit with 3 channels, "
                               f"got {_describe(bgr)}")
    valid = bgr[:, :, 0] > 0
    uv = (bgr[:, :, 2:0:-1].astype(np.float32) - np.float32(FLOW_OFFSET)) / np.float32(FLOW_SCALE)
    uv[~valid] = 0.0
    return uv, valid


def write_flow_png(path: PathLike, flow: np.ndarray, valid: np.ndarray | None = None,
                   compression: int = 9) -> None:
    """Write a KITTI flow PNG exactly as the devkit's ``writeFlowField``.

    Valid pixels get ``U = uint16(clamp(64 u + 2^15, 0, 65535))`` computed in float32 with
    truncation (the flow is cast to float32 first, as the devkit stores it), likewise ``V``, and
    ``valid = 1``; invalid pixels are written as ``(0, 0, 0)``. Read back, a flow within the
    range +-512 px comes back smaller by ``[0, 1/64)`` px (exact for multiples of 1/64), except
    where the float32 sum rounds up across a code, which can make it larger by < 1/256 px.

    Args:
        flow: ``(H, W, 2)`` ``(u, v)`` in pixels.
        valid: ``(H, W)`` bool, or None for "every pixel valid".
        compression: PNG level 0-9 (the same pixels; 9, the default, is smallest and slowest:
            a one-off measurement on a predicted 1242x375 flow here gave 3.6 s and 378 kB at
            level 9, 0.1-0.2 s and 593 kB at level 1).

    Raises:
        ValueError: wrong shapes, or a non-finite flow at a valid pixel.
    """
    flow = np.asarray(flow)
    _check_hw(flow, "flow", 3, 2)
    valid = _valid_mask(valid, flow.shape[:2])
    uv = flow.astype(np.float32)
    if not np.all(np.isfinite(uv[valid])):
        raise ValueError(f"{path}: flow is not finite at some valid pixels")
    codes = np.clip(uv * np.float32(FLOW_SCALE) + np.float32(FLOW_OFFSET),
                    np.float32(0.0), np.float32(65535.0))
    codes[~valid] = 0.0
    bgr = np.empty(flow.shape[:2] + (3,), dtype=np.uint16)
    bgr[:, :, 0] = valid
    bgr[:, :, 1] = codes[:, :, 1].astype(np.uint16)
    bgr[:, :, 2] = codes[:, :, 0].astype(np.uint16)
    _write_png(path, bgr, compression)


# --------------------------------------------------------------------------------------------
# Disparity and object map


def read_disparity_png(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a KITTI disparity PNG (devkit ``readDisparityMap``).

    Returns:
        ``(disp, valid)``: disp ``(H, W)`` float32 in pixels (``value / 256``, 0 where invalid);
        valid ``(H, W)`` bool (``value > 0``).

    Raises:
        KittiFormatError: not a 16-bit, 1-channel PNG.
    """
    raw = _read_png(path)
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise KittiFormatError(f"{path}: a KITTI disparity PNG must be 16-bit with 1 channel, "
                               f"got {_describe(raw)}")
    return raw.astype(np.float32) / np.float32(DISP_SCALE), raw > 0


def write_disparity_png(path: PathLike, disp: np.ndarray, valid: np.ndarray | None = None,
                        compression: int = 9) -> None:
    """Write a KITTI disparity PNG exactly as the devkit's ``writeDisparityMap``.

    Valid pixels get ``uint16(max(256 d, 1))`` (truncation; a valid pixel never becomes 0;
    clipped to 65535), invalid pixels 0. Read back, a disparity in ``[1/256, 256)`` differs from
    the written one by ``[0, 1/256)`` px.

    Args:
        disp: ``(H, W)`` disparity in pixels.
        valid: ``(H, W)`` bool, or None for "every pixel valid".
        compression: PNG level 0-9, as :func:`write_flow_png`.

    Raises:
        ValueError: wrong shapes, or a non-finite disparity at a valid pixel.
    """
    disp = np.asarray(disp)
    _check_hw(disp, "disp", 2)
    valid = _valid_mask(valid, disp.shape)
    # The devkit multiplies its float32 map by the double 256.0.
    d = disp.astype(np.float32).astype(np.float64)
    if not np.all(np.isfinite(d[valid])):
        raise ValueError(f"{path}: disparity is not finite at some valid pixels")
    codes = np.clip(np.maximum(d * DISP_SCALE, 1.0), 0.0, 65535.0)
    codes[~valid] = 0.0
    _write_png(path, codes.astype(np.uint16), compression)


def read_obj_map(path: PathLike) -> np.ndarray:
    """Read a KITTI 2015 object map: ``(H, W)`` uint8, 0 background, > 0 object index.

    Raises:
        KittiFormatError: not an 8-bit, 1-channel PNG.
    """
    raw = _read_png(path)
    if raw.dtype != np.uint8 or raw.ndim != 2:
        raise KittiFormatError(f"{path}: a KITTI obj_map must be 8-bit with 1 channel, "
                               f"got {_describe(raw)}")
    return raw


def write_obj_map(path: PathLike, obj: np.ndarray) -> None:
    """Write an object map, ``(H, W)`` integers in ``0..255`` (or bool), as an 8-bit PNG."""
    obj = np.asarray(obj)
    _check_hw(obj, "obj", 2)
    if obj.dtype != bool and not np.issubdtype(obj.dtype, np.integer):
        raise ValueError(f"{path}: obj must hold integers, got {obj.dtype}")
    if obj.size and (obj.min() < 0 or obj.max() > 255):
        raise ValueError(f"{path}: obj values must lie in 0..255, got [{obj.min()}, {obj.max()}]")
    _write_png(path, obj.astype(np.uint8))


# --------------------------------------------------------------------------------------------
# Calibration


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


# --------------------------------------------------------------------------------------------
# Poses


def _check_rigid(R: np.ndarray, where: str, tolerance: float) -> None:
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > tolerance or np.linalg.det(R) < 0:
        raise KittiFormatError(f"{where}: the rotation part is not a rotation "
                               f"(|R R^T - I| = {err:.2e}, det = {np.linalg.det(R):.3f})")


def read_odometry_poses(path: PathLike, rigid_tolerance: float | None = 1e-3) -> np.ndarray:
    """Read an odometry pose file (``poses/SS.txt``).

    Each non-empty line holds the 12 numbers of a row-major 3x4 camera-to-world pose of the left
    camera (13 numbers with a leading frame index are accepted too).

    Args:
        rigid_tolerance: the largest ``|R R^T - I|`` accepted; None skips the check.

    Returns:
        ``(N, 4, 4)`` float64 camera-to-world poses.

    Raises:
        FileNotFoundError: no file at ``path``.
        KittiFormatError: a line with another count of numbers, non-numeric or non-finite
            values, no poses, or (with ``rigid_tolerance``) a rotation part that is not a
            rotation.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    poses = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) not in (12, 13):
                raise KittiFormatError(f"{path}, line {number}: a pose needs 12 numbers "
                                       f"(or 13 with a leading index), got {len(fields)}")
            try:
                values = np.array([float(x) for x in fields[-12:]], dtype=np.float64)
            except ValueError:
                raise KittiFormatError(f"{path}, line {number}: non-numeric values") from None
            if not np.all(np.isfinite(values)):
                raise KittiFormatError(f"{path}, line {number}: non-finite values (nan or inf) "
                                       f"in the pose")
            pose = np.eye(4)
            pose[:3] = values.reshape(3, 4)
            if rigid_tolerance is not None:
                _check_rigid(pose[:3, :3], f"{path}, line {number}", rigid_tolerance)
            poses.append(pose)
    if not poses:
        raise KittiFormatError(f"{path}: no poses in the file")
    return np.stack(poses)


def write_odometry_poses(path: PathLike, poses: np.ndarray) -> None:
    """Write camera-to-world poses, ``(N, 4, 4)`` or ``(N, 3, 4)``, as KITTI ``poses/SS.txt``:
    the first 3 rows, 12 numbers per line in ``%.9e`` (relative precision 1e-10)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"poses must have shape (N, 4, 4) or (N, 3, 4), got {poses.shape}")
    buf = io.StringIO()
    np.savetxt(buf, poses[:, :3, :].reshape(-1, 12), fmt="%.9e")
    atomic_write_bytes(path, buf.getvalue().encode())


def read_pose_matrix(path: PathLike) -> np.ndarray:
    """Read a udf ``pose/NNNNNN.txt``: 16 numbers, the row-major 4x4 ``T12``.

    Returns:
        ``(4, 4)`` float64 rigid transform (camera-1 to camera-2 coordinates, ``X2 = T12 X1``).

    Raises:
        KittiFormatError: not 16 numbers, a last row other than ``(0, 0, 0, 1)``, or a rotation
            part that is not a rotation.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    with open(path, encoding="utf-8", errors="replace") as f:
        fields = f.read().split()
    if len(fields) != 16:
        raise KittiFormatError(f"{path}: a 4x4 pose needs 16 numbers, got {len(fields)}")
    try:
        T = np.array([float(x) for x in fields], dtype=np.float64).reshape(4, 4)
    except ValueError:
        raise KittiFormatError(f"{path}: non-numeric values") from None
    if not np.all(np.isfinite(T)):
        raise KittiFormatError(f"{path}: non-finite values (nan or inf) in the pose")
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise KittiFormatError(f"{path}: the last row must be 0 0 0 1, got {T[3].tolist()}")
    _check_rigid(T[:3, :3], str(path), 1e-6)
    return T


def write_pose_matrix(path: PathLike, T: np.ndarray) -> None:
    """Write a ``(4, 4)`` rigid transform as 4 lines of 4 numbers (``%.17g``, exact)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T must have shape (4, 4), got {T.shape}")
    buf = io.StringIO()
    np.savetxt(buf, T, fmt="%.17g")
    atomic_write_bytes(path, buf.getvalue().encode())


# --------------------------------------------------------------------------------------------
# Depth (udf extra)


def read_depth_npy(path: PathLike) -> np.ndarray:
    """Read a udf ``depth/NNNNNN_10.npy``: ``(H, W)`` float32 depth in metres."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        depth = np.load(path, allow_pickle=False)
    except (ValueError, EOFError, OSError) as e:
        why = "an empty file" if os.path.getsize(path) == 0 else f"{type(e).__name__}: {e}"
        raise KittiFormatError(f"{path}: not a readable .npy array ({why}); render or copy "
                               f"it again") from None
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise KittiFormatError(f"{path}: depth must be a 2-D float array, got shape "
                               f"{depth.shape} and dtype {depth.dtype}")
    return depth.astype(np.float32, copy=False)


def write_depth_npy(path: PathLike, depth: np.ndarray) -> None:
    """Write an ``(H, W)`` depth map in metres as float32 ``.npy``."""
    depth = np.asarray(depth)
    _check_hw(depth, "depth", 2)
    buf = io.BytesIO()
    np.save(buf, depth.astype(np.float32), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())
