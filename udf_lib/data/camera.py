"""The stereo camera of the user's own images: :func:`camera_for` reads a KITTI calibration file
or takes a focal length and a baseline (``udf train`` on plain folders and videos,
:class:`~udf_lib.data.datasets.FramePairs`; ``udf predict``, :mod:`udf_lib.predict`).

The camera is a :class:`~udf_lib.data.kitti.StereoCalib`: ``K`` in pixels of the images the
calibration is for, the baseline in metres.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Union

import numpy as np

from .kitti import StereoCalib, read_calib_cam_to_cam, read_odometry_calib

__all__ = ["CameraError", "camera_for", "check_camera_values", "folder_calibration"]

PathLike = Union[str, os.PathLike]


class CameraError(ValueError):
    """A calibration that cannot be used (one line naming the file or the flags and why)."""


def _calib_entries(path: Path) -> dict[str, str]:
    """``key -> values`` of a KITTI calibration file (to tell its kind and its image size)."""
    with open(path, encoding="utf-8", errors="replace") as f:
        return {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in f) if v}


def _check_calib_size(path: Path, entries: dict[str, str], size: tuple[int, int]) -> None:
    """A ``calib_cam_to_cam.txt`` states its rectified image size (``S_rect_02``): refuse
    images of another size (its K would be wrong for them)."""
    try:
        w, h = (round(float(x)) for x in entries["S_rect_02"].split())
    except (KeyError, ValueError):
        return
    if (w, h) != tuple(size):
        raise CameraError(f"{path}: a calibration of {w}x{h} images (S_rect_02), but the "
                          f"images are {size[0]}x{size[1]}; give the focal length of "
                          f"these images with --fx and --baseline instead")


#: A principal point further than this fraction of the image's width (height) from its centre
#: belongs to images of another size (a calibration of half-size images puts it near a quarter
#: of the width; KITTI's lies within 0.05).
MAX_CENTRE_OFFSET = 0.15
#: ``fx / W`` of a rectified camera lies in this range (horizontal fields of view of about 11 to
#: 136 degrees; KITTI's is 0.58).
FX_PER_WIDTH = (0.2, 5.0)


def _check_plausible(path: Path, camera: StereoCalib, size: tuple[int, int]) -> None:
    """A calibration without a size field (``S_rect_02``) must fit images of ``size = (W, H)``:
    the principal point near the image centre, ``fx`` within :data:`FX_PER_WIDTH` of the
    width; a calibration of other images would scale every depth wrongly."""
    w, h = size
    fx, cx, cy = camera.fx, float(camera.K[0, 2]), float(camera.K[1, 2])
    off_x, off_y = abs(cx - (w - 1) / 2) / w, abs(cy - (h - 1) / 2) / h
    low, high = FX_PER_WIDTH
    if max(off_x, off_y) <= MAX_CENTRE_OFFSET and low <= fx / w <= high:
        return
    if max(off_x, off_y) > MAX_CENTRE_OFFSET:
        what = (f"its principal point ({cx:.1f}, {cy:.1f}) px lies far from the centre of "
                f"these {w}x{h} images ({(w - 1) / 2:.1f}, {(h - 1) / 2:.1f}); it seems to be "
                f"for {round(2 * cx + 1)}x{round(2 * cy + 1)} images")
    else:
        what = f"fx = {fx:.1f} px is {fx / w:.2f} times the width of these {w}x{h} images " \
               f"(a camera has {low} to {high})"
    raise CameraError(f"{path}: {what}; give the calibration of images of this size (a "
                      f"calib_cam_to_cam.txt with S_rect_02 {w} {h}, or P2/P3 scaled to "
                      f"{w}x{h}), or --fx PX --baseline M")


def check_camera_values(calib: PathLike | None, fx: float | None, baseline: float | None
                        ) -> None:
    """The combinations :func:`camera_for` takes: ``calib`` alone, ``fx`` with ``baseline``
    (both finite and positive: pixels, metres), or nothing.

    Raises:
        CameraError: both forms, one of ``fx`` / ``baseline`` alone, or values that are not
            positive.
    """
    if calib is not None and (fx is not None or baseline is not None):
        raise CameraError("give --calib or --fx with --baseline, not both")
    if calib is None and (fx is None) != (baseline is None):
        raise CameraError("--fx and --baseline go together (focal length in pixels of "
                          "the images, baseline in metres)")
    if fx is not None and baseline is not None and not (
            math.isfinite(fx) and math.isfinite(baseline) and fx > 0 and baseline > 0):
        raise CameraError(f"--fx and --baseline must be positive, got fx={fx}, "
                          f"baseline={baseline}")


def folder_calibration(folder: PathLike) -> Path | None:
    """The calibration file that KITTI keeps beside a folder of its frames: a raw drive folder
    (``DATE/DATE_drive_NNNN_sync`` with ``image_02/data``) has its date's
    ``DATE/calib_cam_to_cam.txt``, an odometry sequence folder (``sequences/SS`` with
    ``image_2``) its ``calib.txt``; None for any other folder or where the file is missing."""
    folder = Path(folder)
    for images, calib in (("image_02/data", folder.parent / "calib_cam_to_cam.txt"),
                          ("image_2", folder / "calib.txt")):
        if (folder / images).is_dir() and calib.is_file():
            return calib
    return None


def _pinhole(size: tuple[int, int], fx: float, baseline: float) -> StereoCalib:
    """A rectified pair of ``size = (W, H)``: ``fy = fx`` pixels, the principal point at the
    image centre ``((W - 1) / 2, (H - 1) / 2)``, the right camera ``baseline`` metres to the
    right."""
    w, h = size
    P2 = np.array([[fx, 0.0, (w - 1) / 2, 0.0], [0.0, fx, (h - 1) / 2, 0.0],
                   [0.0, 0.0, 1.0, 0.0]])
    P3 = P2.copy()
    P3[0, 3] = -fx * baseline
    return StereoCalib.from_projections(P2, P3)


def _read_calib_file(path: Path, size: tuple[int, int]) -> StereoCalib:
    """The camera of a ``calib_cam_to_cam.txt`` (its ``S_rect_02`` must be ``size``) or an
    odometry / KITTI 2012 ``calib.txt``."""
    if not path.is_file():
        raise CameraError(f"{path}: no such calibration file")
    entries = _calib_entries(path)
    keys = set(entries)
    try:
        if keys & {"P_rect_02", "P_rect_03"}:
            _check_calib_size(path, entries, size)
            camera = read_calib_cam_to_cam(path)
        elif keys & {"P2", "P3"}:
            camera = read_odometry_calib(path)
        else:
            raise CameraError(f"{path}: not a KITTI calibration file (no P_rect_02/P_rect_03 "
                              f"as in calib_cam_to_cam.txt, no P2/P3 as in calib.txt)")
    except CameraError:
        raise
    except (ValueError, OSError) as e:      # KittiFormatError: missing key, bad numbers
        raise CameraError(" ".join(str(e).split())) from None
    if not (camera.fx > 0 and camera.baseline > 0):
        raise CameraError(f"{path}: fx = {camera.fx} px and baseline = {camera.baseline} m "
                          f"must be positive")
    if camera.size is None:
        _check_plausible(path, camera, size)
    return camera


def camera_for(size: tuple[int, int], calib: PathLike | None = None, fx: float | None = None,
               baseline: float | None = None) -> StereoCalib | None:
    """The stereo camera of images of ``size = (W, H)``, or None when none is given.

    Args:
        size: the images' size ``(W, H)`` in pixels.
        calib: a KITTI calibration file: raw / KITTI 2015 ``calib_cam_to_cam.txt``
            (``P_rect_02``, ``P_rect_03``; its ``S_rect_02`` must be ``size``) or odometry /
            KITTI 2012 ``calib.txt`` (``P2``, ``P3``), at the images' resolution (a file
            without ``S_rect_02`` must have its principal point near the images' centre and
            a focal length that fits their width).
        fx: focal length in pixels of these images (instead of ``calib``; ``fy = fx``, the
            principal point at the image centre ``((W - 1) / 2, (H - 1) / 2)``).
        baseline: the stereo baseline in metres (with ``fx``).

    Returns:
        ``K`` ``(3, 3)`` in pixels of ``size`` and the baseline in metres (``size`` is the
        file's ``S_rect_02`` for a ``calib_cam_to_cam.txt``, else None).

    Raises:
        CameraError: both or half of ``fx`` / ``baseline``, non-positive values, a
            calibration file that is missing, has neither key set, lacks a key (named) or is for
            images of another size (stated, or implausible for ``size``).
    """
    check_camera_values(calib, fx, baseline)
    if calib is None and fx is None:
        return None
    if calib is None:
        return _pinhole(size, float(fx), float(baseline))
    return _read_calib_file(Path(calib), size)
