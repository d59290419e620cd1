"""Training Datasets: consecutive stereo pairs of raw drives and odometry sequences, with the
paper's mirror and time-order swaps and udf's photometric augmentation.

See :mod:`udf_lib.data.datasets` for the layouts.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from udf_lib.data.augment import photometric_augment
from udf_lib.data.datasets.common import (PAPER_SIZE, DatasetError, ImageCache, PathLike, Size,
                                          check_size, consecutive_pairs, list_names,
                                          load_four_images, mirror_intrinsics, require_dir,
                                          require_file, require_files, stereo_tensors)
from udf_lib.data.kitti import StereoCalib, read_calib_cam_to_cam, read_odometry_calib
from udf_lib.data.splits import ODOMETRY_TRAIN_SEQUENCES, RAW_SPLITS, excluded_by_split

__all__ = ["CACHE_BYTES", "stereo_mirror_swap", "time_order_swap", "RawPairs", "OdometryPairs",
           "training_pairs"]

#: Memory for decoded training images per dataset (:class:`~udf_lib.data.datasets.common.
#: ImageCache`): all of ``data_samples/raw`` at 416 x 128 (256 MB), or ~200 KITTI pairs at
#: 832 x 256; 0 turns the cache off.
CACHE_BYTES = 768 * 2 ** 20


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


def standing_pair(sample: dict[str, Tensor]) -> dict[str, Tensor]:
    """A camera that stands in a static scene: ``(L2, R2)`` become copies of ``(L1, R1)``, so
    that the true flow, pose and rigid flow between the frames are zero (udf's augmentation,
    beyond the paper, against a network that paints motion where nothing moved)."""
    out = dict(sample)
    out["L2"], out["R2"] = sample["L1"].clone(), sample["R1"].clone()
    return out


# --------------------------------------------------------------------------------------------
# Training: consecutive stereo pairs of raw drives


class RawPairs(Dataset):
    """Consecutive stereo pairs ``(t, t+1)`` of every drive of a raw-layout folder (training).

    Item (a dict of tensors; default collation works):

    * ``L1, R1, L2, R2``: float32 ``(3, H, W)`` RGB in ``[0, 1]`` at ``size = (W, H)``.
    * ``K``: float32 ``(3, 3)`` intrinsics at ``size`` (mirrored with the images, see below).
    * ``baseline``: float32 scalar, metres.
    * ``mirrored``, ``time_swapped``, ``standing``: bool scalars, the augmentations applied.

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
        standing: the probability that an item is made a standing camera in a static scene
            (:func:`standing_pair`, after the swaps and before the photometric augmentation,
            so each image keeps its own noise); its coin is drawn after the swaps' coins, and
            only when ``standing > 0``.
        split: ``"all"`` drives of ``root``, or ``"paper"``: without the drives that hold a
            KITTI 2015 training frame (:data:`~udf_lib.data.splits.KITTI2015_TRAIN_DRIVES`;
            the ones left out are listed in :attr:`excluded`).
        cache_bytes: memory for decoded, resized images (:class:`~udf_lib.data.datasets.common.
            ImageCache`, least recently used dropped first; 0: read every file every time).

    Raises:
        DatasetError: missing root, calibration file, ``image_02``/``image_03`` folder or a
            right frame for a left one, or no pair of consecutive frames at all.
    """

    #: What :attr:`root` is, for the message of a missing one.
    _root_what = "raw dataset root"

    def __init__(self, root: PathLike, size: Size | None = PAPER_SIZE, augment: bool = False,
                 seed: int = 0, mirror_cx: bool = True, time_swap: bool = True,
                 split: str = "all", photometric: bool = False,
                 cache_bytes: int = CACHE_BYTES, standing: float = 0.0) -> None:
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        if not 0.0 <= standing < 1.0:
            raise ValueError(f"standing must be a probability in [0, 1), got {standing!r}")
        if split not in RAW_SPLITS:
            raise ValueError(f"unknown raw split {split!r}; expected one of {RAW_SPLITS}")
        self.root = Path(root)
        self.size = check_size(size)
        self.augment = augment
        self.photometric = photometric
        self.standing = float(standing)
        self.time_swap = time_swap
        self.seed = int(seed)
        self.mirror_cx = mirror_cx
        self.epoch = 0
        self.split = split
        self.cache = ImageCache(cache_bytes)
        self.calibs: list[StereoCalib] = []
        #: ``(L1, R1, L2, R2)`` paths and the index into :attr:`calibs` of every item.
        self.pairs: list[tuple[tuple[str, str, str, str], int]] = []
        #: Drive folders of ``root`` that the split leaves out.
        self.excluded: list[str] = []
        require_dir(self.root, self._root_what)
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
            calib_path = require_file(date / "calib_cam_to_cam.txt", f"calibration of {date.name}")
            self.calibs.append(read_calib_cam_to_cam(calib_path))
            for drive in kept:
                drives_found += 1
                require_dir(drive, "a drive")       # complete, where udf rendered it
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
        names = list_names(left, ".png", "left images")
        require_files(right, names, f"every frame of {left} needs its right frame")
        for a, b in consecutive_pairs(names, left):
            paths = (str(left / a), str(right / a), str(left / b), str(right / b))
            self.pairs.append((paths, calib_index))

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentations of epoch ``epoch`` (a non-negative integer)."""
        if not isinstance(epoch, (int, np.integer)) or epoch < 0:
            raise ValueError(f"epoch must be a non-negative integer, got {epoch!r}")
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.pairs)

    def _stereo(self, calib_index: int, original: Size, image: str) -> dict[str, Tensor]:
        """``K`` at :attr:`size` and the baseline of an item whose files are ``original``
        (W0, H0) pixels (:func:`~udf_lib.data.datasets.common.stereo_tensors`)."""
        return stereo_tensors(self.calibs[calib_index], original, self.size, image)

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        index = range(len(self.pairs))[index]  # negative indices as lists do; IndexError past end
        paths, calib_index = self.pairs[index]
        sample, original = load_four_images(paths, self.size, self.cache)
        sample.update(self._stereo(calib_index, original, paths[0]))
        mirrored = time_swapped = False
        rng = np.random.default_rng((self.seed, self.epoch, index)) \
            if self.augment or self.photometric or self.standing else None
        if self.augment:
            mirrored, time_swapped = bool(rng.random() < 0.5), bool(rng.random() < 0.5)
            time_swapped = time_swapped and self.time_swap
        standing = bool(self.standing and rng.random() < self.standing)
        if mirrored:
            sample = stereo_mirror_swap(sample, self.mirror_cx)
        if time_swapped:
            sample = time_order_swap(sample)
        if standing:
            sample = standing_pair(sample)
        if self.photometric:      # after the coin flips: they stay what they were without it
            sample = photometric_augment(sample, rng)
        sample["mirrored"] = torch.tensor(mirrored)
        sample["time_swapped"] = torch.tensor(time_swapped)
        sample["standing"] = torch.tensor(standing)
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
                 sequences: Sequence[str | int] = ODOMETRY_TRAIN_SEQUENCES,
                 photometric: bool = False, cache_bytes: int = CACHE_BYTES,
                 standing: float = 0.0) -> None:
        self.sequences = [f"{int(s):02d}" if str(s).isdigit() else str(s) for s in sequences]
        super().__init__(root, size, augment, seed, mirror_cx, time_swap,
                         photometric=photometric, cache_bytes=cache_bytes, standing=standing)

    def _find_pairs(self) -> None:
        for seq in self.sequences:
            folder = require_dir(self.root / "sequences" / seq, f"odometry sequence {seq}")
            calib = require_file(folder / "calib.txt", f"calibration of sequence {seq}")
            self.calibs.append(read_odometry_calib(calib))
            self._add_folder(folder / "image_2", folder / "image_3", len(self.calibs) - 1)
        if not self.pairs:
            raise DatasetError(f"{self.root}: sequences {', '.join(self.sequences)} hold no two "
                               f"consecutive frames")


def training_pairs(root: PathLike, split: str = "all", size: Size | None = PAPER_SIZE,
                   calib: PathLike | None = None, fx: float | None = None,
                   baseline: float | None = None, **kwargs: Any) -> RawPairs:
    """The training set of ``split`` (:data:`~udf_lib.data.splits.TRAIN_SPLITS`): ``"all"`` /
    ``"paper"`` (:class:`RawPairs` of a raw-layout ``root``), ``"odometry"``
    (:class:`OdometryPairs` of sequences 00-08 of an odometry ``root``) or ``"frames"``
    (:class:`~udf_lib.data.datasets.frames.FramePairs` of a plain folder of stereo frames, with
    the camera ``calib`` or ``fx`` pixels and ``baseline`` metres). ``kwargs`` go to the
    Dataset (``augment``, ``seed``, ``mirror_cx``, ``time_swap``, ``photometric``,
    ``standing``).

    Raises:
        DatasetError: what the Dataset refuses, or a camera given for a KITTI layout (which
            has its own calibration).
        ValueError: an unknown split.
    """
    if split == "frames":
        from udf_lib.data.datasets.frames import FramePairs

        return FramePairs(root, size, calib=calib, fx=fx, baseline=baseline, **kwargs)
    if calib is not None or fx is not None or baseline is not None:
        raise DatasetError(f"{root}: split {split!r} reads a KITTI layout, which has its own "
                           f"calibration; a camera (calib, fx, baseline) is for "
                           f"split 'frames' (a plain folder of frames or a video)")
    if split == "odometry":
        return OdometryPairs(root, size, **kwargs)
    return RawPairs(root, size, split=split, **kwargs)
