"""Evaluation Datasets: KITTI 2015 and 2012 pairs with their ground truth, odometry sequences.

See :mod:`udf_lib.data.datasets` for the layouts.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from udf_lib.data.datasets.common import (PAPER_SIZE, DatasetError, PathLike, Size, check_size,
                                          consecutive_pairs, frame_number, list_names,
                                          load_four_images, require_dir, require_file,
                                          require_files, stereo_tensors)
from udf_lib.data.kitti import (KittiFormatError, StereoCalib, read_calib_cam_to_cam,
                                read_depth_npy, read_disparity_png, read_flow_png, read_obj_map,
                                read_odometry_calib, read_odometry_poses, read_odometry_times,
                                read_pose_matrix)

__all__ = ["Kitti2015Eval", "Kitti2012Eval", "KITTI_EVAL_LAYOUTS", "collate_eval",
           "OdometrySequence"]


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
        self.size = check_size(size)
        require_dir(self.root, f"{self.LAYOUT} dataset root")
        left = self.root / self.IMAGE_FOLDERS[0]
        names = list_names(left, "_10.png", "left images")
        #: Frame ids, e.g. ``"000000"``, in order.
        self.frame_ids = [n[: -len("_10.png")] for n in names]
        if not self.frame_ids:
            raise DatasetError(f"{left}: no NNNNNN_10.png frames")
        why = f"required for every frame NNNNNN_10.png of {left}"
        require_files(left, [f"{i}_11.png" for i in self.frame_ids], why)
        require_files(self.root / self.IMAGE_FOLDERS[1],
                       [f"{i}_{t}.png" for i in self.frame_ids for t in ("10", "11")], why)
        for folder, suffix in self.REQUIRED.values():
            require_files(self.root / folder, [i + suffix for i in self.frame_ids], why)
        #: Optional ground truth present in this folder (item keys among obj_map, depth, T12).
        self.optional = [key for key, (folder, _) in self.OPTIONAL.items()
                         if (self.root / folder).is_dir()]
        for key in self.optional:
            folder, suffix = self.OPTIONAL[key]
            require_files(self.root / folder, [i + suffix for i in self.frame_ids],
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
        images, original = load_four_images(paths, self.size)
        sample.update(images)
        calib = self.read_calib(self._path("calib", i))
        sample.update(stereo_tensors(calib, original, self.size, paths[0],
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
        self.size = check_size(size)
        folder = require_dir(self.root / "sequences" / self.sequence,
                              f"odometry sequence {self.sequence}")
        self.calib = read_odometry_calib(require_file(folder / "calib.txt", "calibration"))
        left, right = folder / "image_2", folder / "image_3"
        names = list_names(left, ".png", "left images")
        require_files(right, names, f"every frame of {left} needs its right frame")
        self._pairs = consecutive_pairs(names, left)
        self._left, self._right = str(left), str(right)
        if not self._pairs:
            raise DatasetError(f"{left}: no two consecutive frames")
        pose_path = self.root / "poses" / f"{self.sequence}.txt"
        self.poses = read_odometry_poses(pose_path) if pose_path.is_file() else None
        last = max(frame_number(b, left) for _, b in self._pairs)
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
        sample, original = load_four_images(paths, self.size)
        sample.update(stereo_tensors(self.calib, original, self.size, paths[0]))
        i = int(a.split(".")[0])
        sample["index"] = torch.tensor(i, dtype=torch.int64)
        if self.poses is not None:
            T12 = np.linalg.inv(self.poses[i + 1]) @ self.poses[i]
            sample["T12"] = torch.from_numpy(T12).to(torch.float32)
        return sample
