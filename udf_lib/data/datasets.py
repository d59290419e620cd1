"""torch Datasets over folders in KITTI layouts, rendered by udf or downloaded from KITTI.

Layouts (``DATE`` like ``2011_09_26``, ``NNNN`` a drive number, frame names are numbers):

* **raw** (training, :class:`RawPairs`; the paper's split without the KITTI 2015 drives:
  ``split="paper"``, :mod:`udf_lib.data.splits`)::

      ROOT/DATE/calib_cam_to_cam.txt
      ROOT/DATE/DATE_drive_NNNN_sync/image_02/data/0000000000.png   left colour camera
      ROOT/DATE/DATE_drive_NNNN_sync/image_03/data/0000000000.png   right colour camera

* **kitti2015** (evaluation, :class:`Kitti2015Eval`); frame ``id`` = ``000000`` .. ::

      ROOT/image_2/id_10.png, id_11.png       left images at t and t+1
      ROOT/image_3/id_10.png, id_11.png       right images
      ROOT/disp_occ_0/id_10.png, disp_noc_0/  disparity ground truth of frame 10 (16-bit)
      ROOT/flow_occ/id_10.png, flow_noc/      flow ground truth 10 -> 11 (16-bit)
      ROOT/calib_cam_to_cam/id.txt
      ROOT/obj_map/id_10.png                  optional (KITTI 2012 has none)
      ROOT/depth/id_10.npy                    optional udf extra: float32 depth (m) of frame 10
      ROOT/pose/id.txt                        optional udf extra: 4x4 T12 (camera 1 -> camera 2)

* **kitti2012** (evaluation, :class:`Kitti2012Eval`; KITTI 2012 stereo/flow training)::

      ROOT/colored_0/id_10.png, id_11.png     left colour images at t and t+1
      ROOT/colored_1/id_10.png, id_11.png     right colour images
      ROOT/disp_occ/id_10.png, disp_noc/      disparity ground truth of frame 10 (16-bit)
      ROOT/flow_occ/id_10.png, flow_noc/      flow ground truth 10 -> 11 (16-bit)
      ROOT/calib/id.txt                       P0..P3 (K and baseline from P2, P3)

  KITTI 2012 has no object map, so no moving/static split. Other folders of the download
  (``image_0/``, ``image_1/``, ``disp_refl_*``) are ignored.

* **odometry** (:class:`OdometrySequence`; training on 00-08: :class:`OdometryPairs`)::

      ROOT/sequences/SS/image_2/000000.png, image_3/000000.png, calib.txt, times.txt
      ROOT/poses/SS.txt                       optional ground truth, camera-to-world

Images come out as float32 ``(3, H, W)`` RGB tensors in ``[0, 1]`` at the network size
``size = (W, H)`` (``cv2.INTER_AREA`` when shrinking, ``cv2.INTER_LINEAR`` when enlarging);
``K`` is scaled to that size as :func:`udf_lib.geometry.scale_intrinsics` does
(``fx, cx`` times ``W / W0``; ``fy, cy`` times ``H / H0``).

Construction checks the layout by listing folders (no image is read): a missing folder,
calibration file or partner frame raises :class:`DatasetError` naming it. Datasets hold only
paths and small arrays, so they work with ``DataLoader(num_workers > 0)``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence, Union

import cv2
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from udf_lib.data.augment import photometric_augment
from udf_lib.data.kitti import (
    KittiFormatError,
    StereoCalib,
    read_calib_cam_to_cam,
    read_depth_npy,
    read_disparity_png,
    read_flow_png,
    read_image,
    read_obj_map,
    read_odometry_calib,
    read_odometry_poses,
    read_odometry_times,
    read_pose_matrix,
)
from udf_lib.data.splits import ODOMETRY_TRAIN_SEQUENCES, RAW_SPLITS, excluded_by_split
from udf_lib.geometry import scale_intrinsics

__all__ = [
    "PAPER_SIZE",
    "DatasetError",
    "resize_image",
    "load_image",
    "mirror_intrinsics",
    "stereo_mirror_swap",
    "time_order_swap",
    "RawPairs",
    "OdometryPairs",
    "training_pairs",
    "Kitti2015Eval",
    "Kitti2012Eval",
    "KITTI_EVAL_LAYOUTS",
    "collate_eval",
    "OdometrySequence",
]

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
    ``c_x' = W - 1 - c_x`` (on the integer pixel grid of ``conventions.md``), the skew changes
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


def stereo_mirror_swap(sample: dict[str, Tensor], mirror_cx: bool = True) -> dict[str, Tensor]:
    """The paper's left-right flip augmentation, done so that the result is a valid stereo pair.

    Mirroring both images turns the world into its mirror image, where the right camera sits at
    ``-baseline``: the mirrored *right* image is therefore the new *left* image and the mirrored
    left image the new right one, at both time steps. Then the right camera is again at
    ``+baseline`` and disparities stay positive: a point at ``u_L = u_R + d`` lands at
    ``u_L' = W-1-u_R`` and ``u_R' = W-1-u_L = u_L' - d``.

    Args:
        sample: ``L1, R1, L2, R2`` of shape ``(..., 3, H, W)`` and ``K`` of shape ``(..., 3, 3)``;
            other entries are copied unchanged.
        mirror_cx: mirror the intrinsics with :func:`mirror_intrinsics` (correct). False keeps
            ``K`` unchanged, as the original code did: wrong by ``W - 1 - 2 c_x`` pixels in
            ``c_x`` (about 15 px at 832 px for KITTI), but reproduces its training.

    Returns:
        A new dict.
    """
    out = dict(sample)
    for t in "12":
        out[f"L{t}"] = torch.flip(sample[f"R{t}"], dims=[-1])
        out[f"R{t}"] = torch.flip(sample[f"L{t}"], dims=[-1])
    if mirror_cx:
        out["K"] = mirror_intrinsics(sample["K"], sample["L1"].shape[-1])
    return out


def time_order_swap(sample: dict[str, Tensor]) -> dict[str, Tensor]:
    """The paper's time-order switching: ``(L1, R1) <-> (L2, R2)``; other entries unchanged
    (a sample carrying a pose or flow between the frames must not be passed here)."""
    out = dict(sample)
    out["L1"], out["R1"], out["L2"], out["R2"] = (sample["L2"], sample["R2"],
                                                  sample["L1"], sample["R1"])
    return out


# --------------------------------------------------------------------------------------------
# Listing and checking folders


def _require_dir(folder: Path, what: str) -> Path:
    if not folder.is_dir():
        raise DatasetError(f"{folder}: missing folder ({what})")
    return folder


def _require_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise DatasetError(f"{path}: missing file ({what})")
    return path


def _list_names(folder: Path, suffix: str, what: str) -> list[str]:
    """Sorted names of the files in ``folder`` that end in ``suffix``."""
    _require_dir(folder, what)
    return sorted(e.name for e in os.scandir(folder) if e.is_file() and e.name.endswith(suffix))


def _require_files(folder: Path, names: Sequence[str], why: str) -> None:
    """Every name in ``names`` must exist in ``folder`` (checked with one directory listing)."""
    _require_dir(folder, why)
    present = set(os.listdir(folder))
    missing = [n for n in names if n not in present]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise DatasetError(f"{folder / missing[0]}: missing file{more}; {why}")


def _frame_number(name: str, folder: Path) -> int:
    stem = name.split(".")[0]
    if not stem.isdigit():
        raise DatasetError(f"{folder / name}: frame names must be numbers like 0000000000.png")
    return int(stem)


def _consecutive_pairs(names: Sequence[str], folder: Path) -> list[tuple[str, str]]:
    """``(frame i, frame i+1)`` name pairs of a sorted frame list; gaps break the chain."""
    by_number = {_frame_number(n, folder): n for n in names}
    return [(by_number[i], by_number[i + 1]) for i in sorted(by_number) if i + 1 in by_number]


def _check_size(size: Size | None) -> Size | None:
    if size is None:
        return None
    if len(size) != 2 or not all(isinstance(s, (int, np.integer)) and s > 0 for s in size):
        raise ValueError(f"size must be (W, H) with positive integers, got {size}")
    return int(size[0]), int(size[1])


def _load_four(paths: Sequence[str], size: Size | None) -> tuple[dict[str, Tensor], Size]:
    """The images ``L1, R1, L2, R2`` at ``size`` and their common original size (W0, H0)."""
    sample: dict[str, Tensor] = {}
    original: Size | None = None
    for key, path in zip(IMAGE_KEYS, paths):
        sample[key], this = load_image(path, size)
        if original is not None and this != original:
            raise ValueError(f"{path}: image size {this} differs from {original} of {paths[0]}")
        original = this
    assert original is not None
    return sample, original


def _stereo_tensors(calib: StereoCalib, original: Size, size: Size | None, image: str,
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


# --------------------------------------------------------------------------------------------
# Training: consecutive stereo pairs of raw drives


class RawPairs(Dataset):
    """Consecutive stereo pairs ``(t, t+1)`` of every drive of a raw-layout folder (training).

    Item (a dict of tensors; default collation works):

    * ``L1, R1, L2, R2``: float32 ``(3, H, W)`` RGB in ``[0, 1]`` at ``size = (W, H)``.
    * ``K``: float32 ``(3, 3)`` intrinsics at ``size`` (mirrored with the images, see below).
    * ``baseline``: float32 scalar, metres.
    * ``mirrored``, ``time_swapped``: bool scalars, the augmentations applied.

    Augmentation (paper, Training Details; ``augment=True``): with probability 0.5 each,
    :func:`stereo_mirror_swap` and then :func:`time_order_swap`. The two coin flips of item
    ``index`` come from a generator seeded with ``(seed, epoch, index)``: the same seed, epoch
    and index give the same item in any process, so DataLoader workers are reproducible. Call
    :meth:`set_epoch` before each epoch (with ``persistent_workers=False``, the default, the
    workers receive the new epoch).

    Real KITTI raw drives differ in image size by date (1242x375, 1241x376, 1224x370,
    1226x370, 1238x374): every image is resized to ``size`` and each drive's ``K`` (its date's
    ``calib_cam_to_cam.txt``) scaled by that drive's own ``W / W0``, ``H / H0``. Other folders of
    a KITTI download (``image_00``/``image_01``, ``velodyne_points``, ``oxts``, the other
    calibration files) are ignored.

    Args:
        root: folder in the raw layout (several dates and drives allowed).
        size: network size ``(W, H)``; None keeps each file's size.
        augment: apply the two random augmentations.
        seed: non-negative seed of the augmentations.
        mirror_cx: mirror ``c_x`` with the images (correct); False reproduces the original code,
            which left ``K`` unchanged.
        time_swap: with ``augment``, also swap the time order (the paper); False keeps only the
            mirror swap (the coin flips stay the same, so the mirrored items do not change).
        photometric: also apply :func:`~udf_lib.data.augment.photometric_augment` (the
            original code's commented-out brightness, gamma and colour, plus contrast and
            noise), drawn from the same generator after the coin flips.
        split: ``"all"`` drives of ``root``, or ``"paper"``: without the drives that hold a
            KITTI 2015 training frame (:data:`~udf_lib.data.splits.KITTI2015_TRAIN_DRIVES`;
            the ones left out are listed in :attr:`excluded`).

    Raises:
        DatasetError: missing root, calibration file, ``image_02``/``image_03`` folder or a
            right frame for a left one, or no pair of consecutive frames at all.
    """

    def __init__(self, root: PathLike, size: Size | None = PAPER_SIZE, augment: bool = False,
                 seed: int = 0, mirror_cx: bool = True, time_swap: bool = True,
                 split: str = "all", photometric: bool = False) -> None:
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        if split not in RAW_SPLITS:
            raise ValueError(f"unknown raw split {split!r}; expected one of {RAW_SPLITS}")
        self.root = Path(root)
        self.size = _check_size(size)
        self.augment = augment
        self.photometric = photometric
        self.time_swap = time_swap
        self.seed = int(seed)
        self.mirror_cx = mirror_cx
        self.epoch = 0
        self.split = split
        self.calibs: list[StereoCalib] = []
        #: ``(L1, R1, L2, R2)`` paths and the index into :attr:`calibs` of every item.
        self.pairs: list[tuple[tuple[str, str, str, str], int]] = []
        #: Drive folders of ``root`` that the split leaves out.
        self.excluded: list[str] = []
        _require_dir(self.root, "raw dataset root")
        self._find_pairs()

    def _find_pairs(self) -> None:
        """Fill :attr:`calibs` and :attr:`pairs` from the raw layout."""
        drives_found = 0
        for date in sorted(p for p in self.root.iterdir() if p.is_dir()):
            drives = sorted(p for p in date.glob("*_drive_*_sync") if p.is_dir())
            kept = [d for d in drives if not excluded_by_split(d.name, self.split)]
            self.excluded += [d.name for d in drives if d not in kept]
            if not kept:
                continue
            calib_path = _require_file(date / "calib_cam_to_cam.txt", f"calibration of {date.name}")
            self.calibs.append(read_calib_cam_to_cam(calib_path))
            for drive in kept:
                drives_found += 1
                self._add_folder(drive / "image_02" / "data", drive / "image_03" / "data",
                                 len(self.calibs) - 1)
        if not self.pairs:
            found = f"{drives_found} drive(s) but no two consecutive frames" if drives_found \
                else "no DATE/DATE_drive_NNNN_sync folders"
            if self.excluded:
                found += f" ({len(self.excluded)} left out by split={self.split!r})"
            raise DatasetError(f"{self.root}: {found}; expected "
                               "ROOT/DATE/DATE_drive_NNNN_sync/image_02/data/NNNNNNNNNN.png")

    def _add_folder(self, left: Path, right: Path, calib_index: int) -> None:
        """The consecutive pairs of one drive (or sequence): left and right image folders."""
        names = _list_names(left, ".png", "left images")
        _require_files(right, names, f"every frame of {left} needs its right frame")
        for a, b in _consecutive_pairs(names, left):
            paths = (str(left / a), str(right / a), str(left / b), str(right / b))
            self.pairs.append((paths, calib_index))

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentations of epoch ``epoch`` (a non-negative integer)."""
        if not isinstance(epoch, (int, np.integer)) or epoch < 0:
            raise ValueError(f"epoch must be a non-negative integer, got {epoch!r}")
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        index = range(len(self.pairs))[index]  # negative indices as lists do; IndexError past end
        paths, calib_index = self.pairs[index]
        sample, original = _load_four(paths, self.size)
        sample.update(_stereo_tensors(self.calibs[calib_index], original, self.size, paths[0]))
        mirrored = time_swapped = False
        rng = np.random.default_rng((self.seed, self.epoch, index))
        if self.augment:
            mirrored, time_swapped = bool(rng.random() < 0.5), bool(rng.random() < 0.5)
            time_swapped = time_swapped and self.time_swap
        if mirrored:
            sample = stereo_mirror_swap(sample, self.mirror_cx)
        if time_swapped:
            sample = time_order_swap(sample)
        if self.photometric:      # after the coin flips: they stay what they were without it
            sample = photometric_augment(sample, rng)
        sample["mirrored"] = torch.tensor(mirrored)
        sample["time_swapped"] = torch.tensor(time_swapped)
        return sample


class OdometryPairs(RawPairs):
    """:class:`RawPairs` over KITTI odometry sequences: the consecutive stereo pairs of
    ``ROOT/sequences/SS/image_2`` and ``image_3`` for each ``SS`` in ``sequences`` (the paper:
    00-08, :data:`~udf_lib.data.splits.ODOMETRY_TRAIN_SEQUENCES`), ``K`` and baseline from each
    sequence's ``calib.txt`` (``P2``, ``P3``; ``P0``, ``P1``, ``Tr`` are not needed). Items,
    augmentation and arguments as :class:`RawPairs`; ``velodyne/``, ``times.txt`` and ``poses/``
    are not read.

    Raises:
        DatasetError: a missing sequence folder, ``calib.txt``, image folder or right frame.
    """

    def __init__(self, root: PathLike, size: Size | None = PAPER_SIZE, augment: bool = False,
                 seed: int = 0, mirror_cx: bool = True, time_swap: bool = True,
                 sequences: Sequence[str | int] = ODOMETRY_TRAIN_SEQUENCES) -> None:
        self.sequences = [f"{int(s):02d}" if str(s).isdigit() else str(s) for s in sequences]
        super().__init__(root, size, augment, seed, mirror_cx, time_swap)

    def _find_pairs(self) -> None:
        for seq in self.sequences:
            folder = _require_dir(self.root / "sequences" / seq, f"odometry sequence {seq}")
            calib = _require_file(folder / "calib.txt", f"calibration of sequence {seq}")
            self.calibs.append(read_odometry_calib(calib))
            self._add_folder(folder / "image_2", folder / "image_3", len(self.calibs) - 1)
        if not self.pairs:
            raise DatasetError(f"{self.root}: sequences {', '.join(self.sequences)} hold no two "
                               f"consecutive frames")


def training_pairs(root: PathLike, split: str = "all", size: Size | None = PAPER_SIZE,
                   **kwargs: Any) -> RawPairs:
    """The training set of ``split`` (:data:`~udf_lib.data.splits.TRAIN_SPLITS`): ``"all"`` /
    ``"paper"`` (:class:`RawPairs` of a raw-layout ``root``) or ``"odometry"``
    (:class:`OdometryPairs` of sequences 00-08 of an odometry ``root``). ``kwargs`` go to the
    Dataset (``augment``, ``seed``, ``mirror_cx``, ``time_swap``, ``photometric``)."""
    if split == "odometry":
        return OdometryPairs(root, size, **kwargs)
    return RawPairs(root, size, split=split, **kwargs)


# --------------------------------------------------------------------------------------------
# Evaluation: KITTI 2015 scene flow layout


#: Required ground-truth folders of the kitti2015 layout: item key -> (folder, file suffix).
_KITTI2015_REQUIRED = {
    "disp_occ": ("disp_occ_0", "_10.png"),
    "disp_noc": ("disp_noc_0", "_10.png"),
    "flow_occ": ("flow_occ", "_10.png"),
    "flow_noc": ("flow_noc", "_10.png"),
    "calib": ("calib_cam_to_cam", ".txt"),
}
#: Optional folders: when the folder exists, every frame must have its file.
_KITTI2015_OPTIONAL = {
    "obj_map": ("obj_map", "_10.png"),
    "depth": ("depth", "_10.npy"),
    "T12": ("pose", ".txt"),
}


class Kitti2015Eval(Dataset):
    """KITTI 2015 scene-flow frames (``id_10``, ``id_11``) with every ground truth (evaluation).

    The folder names of the layout are class attributes (:attr:`LAYOUT`, :attr:`IMAGE_FOLDERS`,
    ...); :class:`Kitti2012Eval` is the same reader over KITTI 2012's folders.

    Item (a dict):

    * ``L1, R1, L2, R2``: float32 ``(3, H, W)`` tensors at ``size = (W, H)``.
    * ``K``: float32 ``(3, 3)`` tensor at ``size``; ``K_orig``: float64 ``(3, 3)`` array at the
      original resolution; ``baseline``: float32 scalar tensor (metres).
    * Ground truth at the original resolution ``(H0, W0)``, numpy arrays:
      ``flow_occ`` float32 ``(H0, W0, 2)`` px, ``flow_occ_valid``, ``flow_noc_valid`` bool;
      ``disp_occ`` float32 ``(H0, W0)`` px, ``disp_occ_valid``, ``disp_noc_valid`` bool;
      ``obj_map`` uint8 ``(H0, W0)`` or None; ``depth`` float32 ``(H0, W0)`` metres or None;
      ``T12`` float64 ``(4, 4)`` or None.
    * ``frame_id``: str, e.g. ``"000000"``.

    Real KITTI images differ in size (1242x375, 1241x376, ...), so the ground truth cannot be
    stacked: use ``DataLoader(..., collate_fn=Kitti2015Eval.collate)`` (see :func:`collate_eval`)
    or iterate the dataset directly.

    Raises:
        DatasetError: missing root, image folder, ground-truth folder or a file of any frame
            (also in an optional folder that exists), or no frame at all.
        KittiFormatError: (reading an item) a ground-truth map whose size is not its frame's,
            or images of another size than their calibration's ``S_rect_02``.
    """

    #: The layout's name (in messages and ``udf evaluate --layout``).
    LAYOUT = "kitti2015"
    #: Left and right image folders.
    IMAGE_FOLDERS = ("image_2", "image_3")
    #: Required ground truth and calibration: item key -> (folder, file suffix).
    REQUIRED = _KITTI2015_REQUIRED
    #: Optional folders: when the folder exists, every frame must have its file.
    OPTIONAL = _KITTI2015_OPTIONAL

    @staticmethod
    def read_calib(path: PathLike) -> StereoCalib:
        """The stereo calibration of one frame's calibration file."""
        return read_calib_cam_to_cam(path)

    def __init__(self, root: PathLike, size: Size | None = PAPER_SIZE) -> None:
        self.root = Path(root)
        self.size = _check_size(size)
        _require_dir(self.root, f"{self.LAYOUT} dataset root")
        left = self.root / self.IMAGE_FOLDERS[0]
        names = _list_names(left, "_10.png", "left images")
        #: Frame ids, e.g. ``"000000"``, in order.
        self.frame_ids = [n[: -len("_10.png")] for n in names]
        if not self.frame_ids:
            raise DatasetError(f"{left}: no NNNNNN_10.png frames")
        why = f"required for every frame NNNNNN_10.png of {left}"
        _require_files(left, [f"{i}_11.png" for i in self.frame_ids], why)
        _require_files(self.root / self.IMAGE_FOLDERS[1],
                       [f"{i}_{t}.png" for i in self.frame_ids for t in ("10", "11")], why)
        for folder, suffix in self.REQUIRED.values():
            _require_files(self.root / folder, [i + suffix for i in self.frame_ids], why)
        #: Optional ground truth present in this folder (item keys among obj_map, depth, T12).
        self.optional = [key for key, (folder, _) in self.OPTIONAL.items()
                         if (self.root / folder).is_dir()]
        for key in self.optional:
            folder, suffix = self.OPTIONAL[key]
            _require_files(self.root / folder, [i + suffix for i in self.frame_ids],
                           f"{folder}/ exists, so every frame of {left} needs its file")

    def __len__(self) -> int:
        return len(self.frame_ids)

    def _path(self, key: str, frame_id: str) -> Path:
        folder, suffix = {**self.REQUIRED, **self.OPTIONAL}[key]
        return self.root / folder / f"{frame_id}{suffix}"

    def __getitem__(self, index: int) -> dict[str, Any]:
        i = self.frame_ids[index]
        paths = [str(self.root / folder / f"{i}_{t}.png")
                 for t in ("10", "11") for folder in self.IMAGE_FOLDERS]
        sample: dict[str, Any] = {}
        images, original = _load_four(paths, self.size)
        sample.update(images)
        calib = self.read_calib(self._path("calib", i))
        sample.update(_stereo_tensors(calib, original, self.size, paths[0],
                                      self._path("calib", i)))
        sample["K_orig"] = np.array(calib.K)
        sample["flow_occ"], sample["flow_occ_valid"] = read_flow_png(self._path("flow_occ", i))
        sample["flow_noc_valid"] = read_flow_png(self._path("flow_noc", i))[1]
        sample["disp_occ"], sample["disp_occ_valid"] = read_disparity_png(self._path("disp_occ", i))
        sample["disp_noc_valid"] = read_disparity_png(self._path("disp_noc", i))[1]
        readers = {"obj_map": read_obj_map, "depth": read_depth_npy, "T12": read_pose_matrix}
        for key, reader in readers.items():
            sample[key] = reader(self._path(key, i)) if key in self.optional else None
        for key, item in (("flow_occ", "flow_occ"), ("flow_noc", "flow_noc_valid"),
                          ("disp_occ", "disp_occ"), ("disp_noc", "disp_noc_valid"),
                          ("obj_map", "obj_map"), ("depth", "depth")):
            array = sample[item]
            if array is not None and tuple(array.shape[:2]) != (original[1], original[0]):
                raise KittiFormatError(
                    f"{self._path(key, i)}: ground truth of {array.shape[1]}x{array.shape[0]} "
                    f"pixels for images of {original[0]}x{original[1]} ({paths[0]}); each map "
                    f"must have its frame's size")
        sample["frame_id"] = i
        return sample

    @staticmethod
    def collate(items: list[dict[str, Any]]) -> dict[str, Any]:
        """See :func:`collate_eval`."""
        return collate_eval(items)


class Kitti2012Eval(Kitti2015Eval):
    """KITTI 2012 stereo/flow frames (``id_10``, ``id_11``) with their ground truth: the same
    items as :class:`Kitti2015Eval`, with ``obj_map``, ``depth`` and ``T12`` always None.

    ``colored_0`` / ``colored_1`` are the colour cameras 2 / 3, so ``K`` and the baseline come
    from ``P2`` and ``P3`` of ``calib/id.txt`` (:func:`~udf_lib.data.kitti.read_odometry_calib`).
    KITTI's own ground truth is given in camera 0's grey images, 6 cm away; like the paper's code,
    udf scores the colour images against it (the paper's KITTI 2012 columns of Table 1).
    """

    LAYOUT = "kitti2012"
    IMAGE_FOLDERS = ("colored_0", "colored_1")
    REQUIRED = {
        "disp_occ": ("disp_occ", "_10.png"),
        "disp_noc": ("disp_noc", "_10.png"),
        "flow_occ": ("flow_occ", "_10.png"),
        "flow_noc": ("flow_noc", "_10.png"),
        "calib": ("calib", ".txt"),
    }
    OPTIONAL: dict[str, tuple[str, str]] = {}

    @staticmethod
    def read_calib(path: PathLike) -> StereoCalib:
        """``K`` and baseline of a KITTI 2012 ``calib/id.txt`` (its ``P2``, ``P3``)."""
        return read_odometry_calib(path)


#: ``udf evaluate --layout`` name -> the Dataset of that scene-flow evaluation layout.
KITTI_EVAL_LAYOUTS: dict[str, type[Kitti2015Eval]] = {"kitti2015": Kitti2015Eval,
                                                      "kitti2012": Kitti2012Eval}


def collate_eval(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Batch :class:`Kitti2015Eval` items: tensors (network-size images, ``K``, ``baseline``)
    are stacked to ``(B, ...)``; everything else (ground truth, ``K_orig``, ``frame_id``)
    becomes a list of length ``B``."""
    if not items:
        raise ValueError("collate_eval needs at least one item")
    return {key: torch.stack([it[key] for it in items]) if isinstance(items[0][key], Tensor)
            else [it[key] for it in items] for key in items[0]}


# --------------------------------------------------------------------------------------------
# Odometry sequences


class OdometrySequence(Dataset):
    """Consecutive frame pairs ``(i, i+1)`` of a KITTI odometry sequence.

    Item (a dict of tensors): ``L1, R1, L2, R2`` float32 ``(3, H, W)`` at ``size``, ``K``
    float32 ``(3, 3)`` at ``size``, ``baseline`` float32 scalar, ``index`` int64 scalar (frame
    number ``i``), and, when ``poses/SS.txt`` exists, ``T12`` float32 ``(4, 4)`` = ground-truth
    ``P_{i+1}^-1 P_i`` (camera ``i`` to camera ``i+1`` coordinates).

    Attributes:
        poses: ``(N, 4, 4)`` float64 camera-to-world ground truth, or None without a pose file.
        calib: the :class:`~udf_lib.data.kitti.StereoCalib` of ``calib.txt`` (``P0``..``P3``,
            ``Tr``; K and baseline from ``P2``, ``P3``).
        times: ``(N,)`` float64 seconds of ``times.txt``, or None without one.

    Args:
        root: the odometry root (holding ``sequences/`` and optionally ``poses/``).
        sequence: sequence number (``9`` or ``"09"``).
        size: network size ``(W, H)``; None keeps the files' size.

    Raises:
        DatasetError: missing sequence folder, ``calib.txt``, image folder, right frame, a pose
            file with fewer poses than frames, or no pair of consecutive frames.
    """

    def __init__(self, root: PathLike, sequence: int | str,
                 size: Size | None = PAPER_SIZE) -> None:
        self.root = Path(root)
        self.sequence = f"{int(sequence):02d}" if str(sequence).isdigit() else str(sequence)
        self.size = _check_size(size)
        folder = _require_dir(self.root / "sequences" / self.sequence,
                              f"odometry sequence {self.sequence}")
        self.calib = read_odometry_calib(_require_file(folder / "calib.txt", "calibration"))
        left, right = folder / "image_2", folder / "image_3"
        names = _list_names(left, ".png", "left images")
        _require_files(right, names, f"every frame of {left} needs its right frame")
        self._pairs = _consecutive_pairs(names, left)
        self._left, self._right = str(left), str(right)
        if not self._pairs:
            raise DatasetError(f"{left}: no two consecutive frames")
        pose_path = self.root / "poses" / f"{self.sequence}.txt"
        self.poses = read_odometry_poses(pose_path) if pose_path.is_file() else None
        last = max(_frame_number(b, left) for _, b in self._pairs)
        if self.poses is not None and len(self.poses) <= last:
            raise DatasetError(f"{pose_path}: {len(self.poses)} poses, but frame {last} exists")
        times_path = folder / "times.txt"
        self.times = read_odometry_times(times_path) if times_path.is_file() else None
        if self.times is not None and len(self.times) <= last:
            raise DatasetError(f"{times_path}: {len(self.times)} times, but frame {last} exists")

    def __len__(self) -> int:
        return len(self._pairs)

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        a, b = self._pairs[index]
        paths = [os.path.join(folder, name) for name in (a, b)
                 for folder in (self._left, self._right)]
        sample, original = _load_four(paths, self.size)
        sample.update(_stereo_tensors(self.calib, original, self.size, paths[0]))
        i = int(a.split(".")[0])
        sample["index"] = torch.tensor(i, dtype=torch.int64)
        if self.poses is not None:
            T12 = np.linalg.inv(self.poses[i + 1]) @ self.poses[i]
            sample["T12"] = torch.from_numpy(T12).to(torch.float32)
        return sample
