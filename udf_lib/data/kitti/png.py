"""KITTI's PNG encodings, read and written exactly: images, 16-bit optical flow with its valid
bit, 16-bit disparity, object maps; every write atomic, every read checked."""
from __future__ import annotations

import os
from typing import Union

import cv2
import numpy as np

from ...fileio import write_png


PathLike = Union[str, os.PathLike]

#: Offset of the flow PNG encoding, ``U = 64 u + 2^15``.
FLOW_OFFSET = 32768.0
#: Flow PNG resolution: 64 codes per pixel of flow.
FLOW_SCALE = 64.0
#: Disparity PNG resolution: 256 codes per pixel of disparity.
DISP_SCALE = 256.0
#: zlib level of the PNGs written here: the slowest, smallest encoding (about half the size of
#: OpenCV's default on the rendered world); the pixels are identical at any level.
PNG_LEVEL = 9
#: Position of the colour cameras 02/03 relative to the grey cameras 00/01 along x (metres) in the
#: calibration files written here; KITTI's colour cameras sit about 6 cm left of the grey ones.
COLOUR_CAMERA_OFFSET = -0.06


class KittiFormatError(ValueError):
    """A file that exists but does not hold what its KITTI format requires."""


def _kind(bits: int, channels: int) -> str:
    return f"{bits}-bit with {channels} channel{'s' if channels != 1 else ''}"


def _read_png(path: PathLike, what: str, dtype: type, channels: tuple[int, ...]) -> np.ndarray:
    """Read an image file unchanged (bit depth and channels kept; OpenCV's BGR order): ``(H, W)``
    for one channel, ``(H, W, C)`` otherwise.

    Raises:
        FileNotFoundError: no file at ``path``.
        KittiFormatError: not a readable image, or not of ``dtype`` with one of ``channels``
            channels (the message says ``what`` must be ``dtype`` with ``channels[0]``).
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    array = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if array is None:
        raise KittiFormatError(f"{path}: not a readable image file")
    got = 1 if array.ndim == 2 else array.shape[2]
    if array.dtype != dtype or got not in channels:
        bits = np.dtype(dtype).itemsize * 8
        raise KittiFormatError(f"{path}: {what} must be {_kind(bits, channels[0])}, got "
                               f"{_kind(array.dtype.itemsize * 8, got)}")
    return array


def check_hw(array: np.ndarray, name: str, ndim: int, channels: int | None = None) -> None:
    """A ValueError unless ``array`` is ``(H, W)`` (``ndim`` 2) or ``(H, W, channels)``."""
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


def read_image(path: PathLike) -> np.ndarray:
    """Read an 8-bit colour PNG as RGB.

    Returns:
        ``(H, W, 3)`` uint8, RGB order. An alpha channel, if present, is dropped.

    Raises:
        FileNotFoundError: no file at ``path``.
        KittiFormatError: not an 8-bit image with 3 or 4 channels.
    """
    bgr = _read_png(path, "a colour image", np.uint8, (3, 4))
    return np.ascontiguousarray(bgr[:, :, 2::-1])


def write_image(path: PathLike, rgb: np.ndarray) -> None:
    """Write an RGB image as an 8-bit PNG.

    Args:
        rgb: ``(H, W, 3)`` uint8, or floating point in ``[0, 1]`` (converted to
            ``round(255 x)``; values outside ``[0, 1]`` or non-finite raise ``ValueError``).
    """
    rgb = np.asarray(rgb)
    check_hw(rgb, "rgb", 3, 3)
    if np.issubdtype(rgb.dtype, np.floating):
        if not np.all((rgb >= 0.0) & (rgb <= 1.0)):
            raise ValueError(f"{path}: a float image must lie in [0, 1] (clip it first), got "
                             f"values in [{np.nanmin(rgb)}, {np.nanmax(rgb)}]")
        rgb = np.round(rgb * 255.0).astype(np.uint8)
    elif rgb.dtype != np.uint8:
        raise ValueError(f"{path}: rgb must be uint8 or float in [0, 1], got {rgb.dtype}")
    write_png(path, np.ascontiguousarray(rgb[:, :, ::-1]), PNG_LEVEL)


def read_flow_png(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a KITTI flow PNG (devkit ``readFlowField``).

    Returns:
        ``(flow, valid)``: flow ``(H, W, 2)`` float32 ``(u, v)`` in pixels, 0 where invalid;
        valid ``(H, W)`` bool (the blue channel is > 0).

    Raises:
        KittiFormatError: not a 16-bit, 3-channel PNG.
    """
    bgr = _read_png(path, "a KITTI flow PNG", np.uint16, (3,))
    valid = bgr[:, :, 0] > 0
    uv = (bgr[:, :, 2:0:-1].astype(np.float32) - np.float32(FLOW_OFFSET)) / np.float32(FLOW_SCALE)
    uv[~valid] = 0.0
    return uv, valid


def write_flow_png(path: PathLike, flow: np.ndarray, valid: np.ndarray | None = None,
                   compression: int = PNG_LEVEL) -> None:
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
    check_hw(flow, "flow", 3, 2)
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
    write_png(path, bgr, compression)


def read_disparity_png(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a KITTI disparity PNG (devkit ``readDisparityMap``).

    Returns:
        ``(disp, valid)``: disp ``(H, W)`` float32 in pixels (``value / 256``, 0 where invalid);
        valid ``(H, W)`` bool (``value > 0``).

    Raises:
        KittiFormatError: not a 16-bit, 1-channel PNG.
    """
    raw = _read_png(path, "a KITTI disparity PNG", np.uint16, (1,))
    return raw.astype(np.float32) / np.float32(DISP_SCALE), raw > 0


def write_disparity_png(path: PathLike, disp: np.ndarray, valid: np.ndarray | None = None,
                        compression: int = PNG_LEVEL) -> None:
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
    check_hw(disp, "disp", 2)
    valid = _valid_mask(valid, disp.shape)
    # The devkit multiplies its float32 map by the double 256.0.
    d = disp.astype(np.float32).astype(np.float64)
    if not np.all(np.isfinite(d[valid])):
        raise ValueError(f"{path}: disparity is not finite at some valid pixels")
    codes = np.clip(np.maximum(d * DISP_SCALE, 1.0), 0.0, 65535.0)
    codes[~valid] = 0.0
    write_png(path, codes.astype(np.uint16), compression)


def read_obj_map(path: PathLike) -> np.ndarray:
    """Read a KITTI 2015 object map: ``(H, W)`` uint8, 0 background, > 0 object index.

    Raises:
        KittiFormatError: not an 8-bit, 1-channel PNG.
    """
    return _read_png(path, "a KITTI obj_map", np.uint8, (1,))


def write_obj_map(path: PathLike, obj: np.ndarray) -> None:
    """Write an object map, ``(H, W)`` integers in ``0..255`` (or bool), as an 8-bit PNG."""
    obj = np.asarray(obj)
    check_hw(obj, "obj", 2)
    if obj.dtype != bool and not np.issubdtype(obj.dtype, np.integer):
        raise ValueError(f"{path}: obj must hold integers, got {obj.dtype}")
    if obj.size and (obj.min() < 0 or obj.max() > 255):
        raise ValueError(f"{path}: obj values must lie in 0..255, got [{obj.min()}, {obj.max()}]")
    write_png(path, obj.astype(np.uint8), PNG_LEVEL)
