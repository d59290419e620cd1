"""The shared pieces of udf's Datasets: images and intrinsics at the network size, folder checks.

See :mod:`udf_lib.data.datasets` for the layouts.
"""
from __future__ import annotations

import math
import numbers
import os
from pathlib import Path
from typing import Sequence, Union

import cv2
import numpy as np
import torch
from torch import Tensor

from udf_lib.data.kitti import KittiFormatError, StereoCalib, read_image
from udf_lib.folders import check_complete
from udf_lib.geometry import scale_intrinsics

__all__ = ["PAPER_SIZE", "IMAGE_KEYS", "DatasetError", "resize_image", "load_image",
           "mirror_intrinsics", "PathLike", "Size", "require_dir", "require_file", "list_names",
           "require_files", "frame_number", "consecutive_pairs", "check_size", "ImageCache",
           "load_four_images", "stereo_tensors"]

PathLike = Union[str, os.PathLike]
Size = tuple[int, int]

#: Network input size ``(W, H)`` of the paper (Training Details: 832 x 256).
PAPER_SIZE: Size = (832, 256)
#: The keys of the four images of a sample: left/right at time 1 and time 2.
IMAGE_KEYS = ("L1", "R1", "L2", "R2")


class DatasetError(FileNotFoundError):
    """A folder is not a complete dataset in its KITTI layout: a folder, frame or calibration
    file that the layout requires is missing (the message names it)."""


# --------------------------------------------------------------------------------------------
# Images and intrinsics


def resize_image(image: np.ndarray, size: Size | None) -> np.ndarray:
    """Resize an ``(H0, W0[, C])`` image to ``size = (W, H)``.

    ``cv2.INTER_AREA`` (pixel-area average) when neither side grows, ``cv2.INTER_LINEAR``
    otherwise; ``size`` None or equal to the input size returns the input unchanged.
    """
    if size is None:
        return image
    width, height = size
    h0, w0 = image.shape[:2]
    if (width, height) == (w0, h0):
        return image
    shrink = width <= w0 and height <= h0
    return cv2.resize(image, (width, height),
                      interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def load_image(path: PathLike, size: Size | None) -> tuple[Tensor, Size]:
    """Read a colour PNG as a float32 ``(3, H, W)`` RGB tensor in ``[0, 1]`` at ``size``.

    The image is converted to float before resizing, so area averages are not rounded to 8 bits.

    Returns:
        ``(image, (W0, H0))``: the tensor and the size of the file's image.
    """
    rgb = read_image(path).astype(np.float32) / np.float32(255.0)
    h0, w0 = rgb.shape[:2]
    resized = resize_image(rgb, size)
    return torch.from_numpy(np.ascontiguousarray(resized.transpose(2, 0, 1))), (w0, h0)


def _scaled_K(K: np.ndarray, original: Size, size: Size | None) -> Tensor:
    """``(3, 3)`` float32 intrinsics for images resized from ``original`` to ``size`` (W, H)."""
    K = torch.tensor(np.asarray(K), dtype=torch.float64)
    if size is not None:
        K = scale_intrinsics(K[None], size[0] / original[0], size[1] / original[1])[0]
    return K.to(torch.float32)


def mirror_intrinsics(K: Tensor, width: int) -> Tensor:
    """Intrinsics of horizontally mirrored images, ``u' = W - 1 - u``.

    A mirrored image is what a camera sees of the mirrored world ``x' = -x``; its intrinsics are
    ``K' = M K F`` with ``M = [[-1, 0, W-1], [0, 1, 0], [0, 0, 1]]`` and ``F = diag(-1, 1, 1)``:
    ``c_x' = W - 1 - c_x`` (on the integer pixel grid of ``docs/conventions.md``), the skew changes
    sign, ``f_x, f_y, c_y`` are unchanged.

    Args:
        K: ``(..., 3, 3)`` intrinsics in pixels of images ``width`` pixels wide.

    Returns:
        ``(..., 3, 3)`` intrinsics of the mirrored images (a new tensor).
    """
    if K.shape[-2:] != (3, 3):
        raise ValueError(f"K must have shape (..., 3, 3), got {tuple(K.shape)}")
    M = torch.tensor([[-1.0, 0.0, width - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                     dtype=K.dtype, device=K.device)
    F = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=K.dtype, device=K.device))
    return M @ K @ F


# --------------------------------------------------------------------------------------------
# Listing and checking folders


def require_dir(folder: Path, what: str) -> Path:
    """``folder``, or a :class:`DatasetError` naming it and ``what`` it should hold; a folder
    that udf wrote must be complete (:func:`~udf_lib.folders.check_complete`: a render that was
    killed, or a file damaged since, is a :class:`~udf_lib.folders.FolderError`)."""
    if not folder.is_dir():
        raise DatasetError(f"{folder}: missing folder ({what})")
    check_complete(folder)
    return folder


def require_file(path: Path, what: str) -> Path:
    """``path``, or a :class:`DatasetError` naming it and ``what`` it should be."""
    if not path.is_file():
        raise DatasetError(f"{path}: missing file ({what})")
    return path


def list_names(folder: Path, suffix: str, what: str) -> list[str]:
    """Sorted names of the files in ``folder`` that end in ``suffix``."""
    require_dir(folder, what)
    return sorted(e.name for e in os.scandir(folder) if e.is_file() and e.name.endswith(suffix))


def require_files(folder: Path, names: Sequence[str], why: str) -> None:
    """Every name in ``names`` must exist in ``folder`` (checked with one directory listing)."""
    require_dir(folder, why)
    present = set(os.listdir(folder))
    missing = [n for n in names if n not in present]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise DatasetError(f"{folder / missing[0]}: missing file{more}; {why}")


def frame_number(name: str, folder: Path) -> int:
    """The number of a frame file ``NNNN.png`` of ``folder``, or a :class:`DatasetError`."""
    stem = name.split(".")[0]
    if not stem.isdigit():
        raise DatasetError(f"{folder / name}: frame names must be numbers like 0000000000.png")
    return int(stem)


def consecutive_pairs(names: Sequence[str], folder: Path) -> list[tuple[str, str]]:
    """``(frame i, frame i+1)`` name pairs of a sorted frame list; gaps break the chain."""
    by_number = {frame_number(n, folder): n for n in names}
    return [(by_number[i], by_number[i + 1]) for i in sorted(by_number) if i + 1 in by_number]


def check_size(size: Sequence[int] | None) -> Size | None:
    """An image size ``(W, H)`` in pixels as two ints (None stays None).

    Raises:
        ValueError: not two positive whole numbers (``416.0`` counts as one).
    """
    if size is None:
        return None
    if len(size) != 2 or not all(isinstance(s, numbers.Real) and math.isfinite(s) and s > 0
                                 and int(s) == s for s in size):
        raise ValueError(f"size must be (W, H) with positive integers, got {tuple(size)}")
    return int(size[0]), int(size[1])


class ImageCache:
    """Decoded, resized images kept in memory, least recently used dropped first, up to
    ``max_bytes``: a training run reads every frame once per epoch, and decoding and resizing a
    PNG costs as much as a fifth of a stage-1 step on a 2-core CPU (0.14 of 0.66 s for a batch of
    8 at 208 x 64, measured once). :meth:`get` returns a copy, so a caller may change it."""

    def __init__(self, max_bytes: int) -> None:
        from collections import OrderedDict

        if max_bytes < 0:
            raise ValueError(f"ImageCache: max_bytes must be >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self.bytes = 0
        self._items: "OrderedDict[tuple[str, Size | None], tuple[Tensor, Size]]" = OrderedDict()

    def get(self, path: str, size: Size | None) -> tuple[Tensor, Size]:
        """:func:`load_image` of ``(path, size)``, from memory when it was loaded before."""
        key = (str(path), size)
        hit = self._items.get(key)
        if hit is not None:
            self._items.move_to_end(key)
            return hit[0].clone(), hit[1]
        image, original = load_image(path, size)
        n = image.numel() * image.element_size()
        if n <= self.max_bytes:
            self._items[key] = (image.clone(), original)
            self.bytes += n
            while self.bytes > self.max_bytes:
                _, (old, _) = self._items.popitem(last=False)
                self.bytes -= old.numel() * old.element_size()
        return image, original


def load_four_images(paths: Sequence[str], size: Size | None, cache: ImageCache | None = None
               ) -> tuple[dict[str, Tensor], Size]:
    """The images ``L1, R1, L2, R2`` at ``size`` and their common original size (W0, H0)."""
    sample: dict[str, Tensor] = {}
    original: Size | None = None
    for key, path in zip(IMAGE_KEYS, paths):
        sample[key], this = (cache.get(path, size) if cache is not None
                             else load_image(path, size))
        if original is not None and this != original:
            raise ValueError(f"{path}: image size {this} differs from {original} of {paths[0]}")
        original = this
    assert original is not None
    return sample, original


def stereo_tensors(calib: StereoCalib, original: Size, size: Size | None, image: str,
                    calib_file: PathLike | None = None) -> dict[str, Tensor]:
    """``K`` at ``size`` and the baseline of images of the file size ``original`` (W0, H0).

    Raises:
        KittiFormatError: the calibration states another image size (``S_rect_02``): its ``K``
            is in pixels of that size, and scaling it to ``original`` would be a guess.
    """
    if calib.size is not None and calib.size != tuple(original):
        where = f"the calibration {calib_file}" if calib_file is not None else "its calibration"
        raise KittiFormatError(
            f"{image}: image size {original[0]}x{original[1]} differs from "
            f"{calib.size[0]}x{calib.size[1]} (S_rect_02) of {where}, whose K is in pixels of "
            f"that size; use the images the calibration belongs to")
    return {"K": _scaled_K(calib.K, original, size),
            "baseline": torch.tensor(calib.baseline, dtype=torch.float32)}
