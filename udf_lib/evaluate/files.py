"""Predictions on disk, in KITTI's submission formats: written for any predictor, read back by
:class:`FilePredictor` (any method's files, scored like a network) and
:func:`evaluate_odometry_file` (a trajectory file); results as JSON (:func:`write_json`)."""
from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..data.datasets import DatasetError, collate_eval
from ..data.kitti import (
    KittiFormatError,
    read_disparity_png,
    read_flow_png,
    read_odometry_poses,
    write_disparity_png,
    write_flow_png,
    write_odometry_poses,
)
from ..fileio import atomic_write_text, write_png
from ..folders import check_complete
from .predictors import (AUTO, ROW_LABELS, PathLike, Prediction, Predictor, Size,
                         stack_arrays)
from .resize import prediction_to_original
from .scoring import (
    check_rows,
    eval_batches,
    kitti_dataset,
    odometry_scores,
    predict_trajectories,
    resolve_size,
    sequence_name,
)

__all__ = ["FilePredictor", "data_identity", "prediction_source", "evaluate_odometry_file",
           "write_kitti_predictions",
           "write_kitti2015_predictions",
           "write_odometry_predictions", "write_json"]


#: Folders of a prediction directory (per row): quantity -> (folder, file suffix).
_PREDICTION_FOLDERS = {"flow": ("flow", "_10.png"), "disp": ("disp_0", "_10.png"),
                       "mask": ("mask", "_10.png")}


def _read_mask_png(path: Path) -> np.ndarray:
    """``OUT/mask/NNNNNN_10.png`` (uint8, 255 = moving) -> ``(H, W)`` float32 in [0, 1]."""
    if not path.is_file():
        raise DatasetError(f"{path}: missing prediction file")
    raw = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 2:
        raise KittiFormatError(f"{path}: a mask must be an 8-bit, 1-channel PNG (255 = moving)")
    return raw.astype(np.float32) / 255.0


class FilePredictor(Predictor):
    """Predictions read from a directory written by any method (udf's ``udf predict`` or
    another codebase), in KITTI's submission formats, at the ground truth's resolution::

        DIR/flow/NNNNNN_10.png     KITTI flow PNG (16-bit, u, v, valid)
        DIR/disp_0/NNNNNN_10.png   KITTI disparity PNG (uint16, d * 256)
        DIR/mask/NNNNNN_10.png     uint8, 255 = moving
        DIR/rigid_ego/flow/..., DIR/rigid_align/flow/...   further rows, same layout

    Each folder is optional, but a folder that exists must hold a file for every frame, and
    every file must have the ground truth's size: otherwise a :class:`DatasetError` /
    ``ValueError`` names the file. A folder ``udf predict`` wrote must be complete
    (:func:`~udf_lib.folders.check_complete`), and is scored only on the data set it was made
    for (:meth:`check_data`, :func:`prediction_source`).
    """

    size = None

    def __init__(self, directory: PathLike) -> None:
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise DatasetError(f"{self.directory}: missing predictions folder")
        self.marker = check_complete(self.directory)
        self.name = f"files in {self.directory.name}"
        outputs = {}
        for row in ROW_LABELS:
            base = self.directory / row if row else self.directory
            present = frozenset(q for q, (folder, _) in _PREDICTION_FOLDERS.items()
                                if (base / folder).is_dir())
            if present:
                outputs[row] = present
        if not outputs:
            raise DatasetError(f"{self.directory}: no prediction folder; expected at least one "
                               f"of {', '.join(f for f, _ in _PREDICTION_FOLDERS.values())}")
        self.outputs = outputs

    def check_data(self, dataset: Any) -> None:
        """Refuse ``dataset`` where ``udf predict`` recorded another source: predictions of
        other images with the same frame names would be scored silently."""
        source = (self.marker or {}).get("source")
        if source is None:
            return
        if source.get("identity") != data_identity(dataset):
            raise ValueError(f"{self.directory}: predictions of {source.get('data')} "
                             f"({source.get('layout')}), whose images differ from those of "
                             f"{dataset.root}; predict this data set (udf predict --data "
                             f"{dataset.root}) or score these against their own")

    def _read(self, row: str, quantity: str, frame_id: str, shape: tuple[int, int]) -> np.ndarray:
        folder, suffix = _PREDICTION_FOLDERS[quantity]
        path = (self.directory / row if row else self.directory) / folder / f"{frame_id}{suffix}"
        if not path.is_file():
            raise DatasetError(f"{path}: missing prediction file (frame {frame_id} of the "
                               f"ground truth)")
        if quantity == "flow":
            array = read_flow_png(path)[0]
        elif quantity == "disp":
            array = read_disparity_png(path)[0]
        else:
            array = _read_mask_png(path)
        if array.shape[:2] != shape:
            raise ValueError(f"{path}: size {array.shape[1]}x{array.shape[0]} differs from the "
                             f"ground truth's {shape[1]}x{shape[0]} (predictions on disk must "
                             f"be at the ground truth's resolution)")
        return array

    def predict(self, batch: Mapping[str, Any]) -> dict[str, Prediction]:
        if "frame_id" not in batch:
            raise ValueError("FilePredictor reads kitti2015 predictions; for odometry use "
                             "evaluate_odometry_file")
        shapes = [f.shape[:2] for f in batch["flow_occ"]]
        rows = {}
        for row, quantities in self.outputs.items():
            pred = Prediction()
            for q in quantities:
                arrays = [self._read(row, q, i, s) for i, s in zip(batch["frame_id"], shapes)]
                t = stack_arrays(arrays, f"{q} predictions")
                setattr(pred, q, t.permute(0, 3, 1, 2) if q == "flow" else t[:, None])
            rows[row] = pred
        return rows


def evaluate_odometry_file(root: PathLike, sequence: int | str, predictions: PathLike,
                           first: int = 9) -> dict[str, float]:
    """Tables 3 and 4 of a predicted trajectory file (KITTI poses format, camera-to-world, one
    line per frame, as ``udf predict`` or any other codebase writes it) against
    ``ROOT/poses/SS.txt``.

    Raises:
        FileNotFoundError: a missing file (named).
        ValueError: the two files hold different numbers of poses (both named).
    """
    seq = sequence_name(sequence)
    gt_path = Path(root) / "poses" / f"{seq}.txt"
    if not gt_path.is_file():
        raise DatasetError(f"{gt_path}: missing ground-truth poses")
    gt = read_odometry_poses(gt_path)
    pred = read_odometry_poses(predictions)
    if len(pred) != len(gt):
        raise ValueError(f"{predictions}: {len(pred)} poses, but the ground truth {gt_path} has "
                         f"{len(gt)}")
    return odometry_scores(gt, pred, first)


# --------------------------------------------------------------------------------------------
# writing predictions


def data_identity(dataset: Any) -> str:
    """What a scene-flow evaluation ``dataset`` (:class:`~udf_lib.data.datasets.Kitti2015Eval`)
    is: the SHA-256 of the names and bytes of its left frame-1 images, which every prediction
    depends on. A data set rendered with another seed, or KITTI's own, differs though its frame
    names are the same."""
    digest = hashlib.sha256()
    left = Path(dataset.root) / dataset.IMAGE_FOLDERS[0]
    for frame_id in dataset.frame_ids:
        digest.update(f"{frame_id}\n".encode())
        digest.update(hashlib.sha256((left / f"{frame_id}_10.png").read_bytes()).digest())
    return digest.hexdigest()


def prediction_source(root: PathLike, layout: str) -> dict[str, str]:
    """The ``source`` entry of a predictions folder's marker: the data folder ``root``
    (resolved), its ``layout`` and :func:`data_identity`."""
    dataset = kitti_dataset(root, layout, None)
    return {"data": str(Path(root).resolve()), "layout": layout,
            "identity": data_identity(dataset)}


def write_kitti_predictions(predictor: Predictor, root: PathLike, out: PathLike,
                            layout: str = "kitti2015", size: Size | None | str = AUTO,
                            progress: bool = True) -> int:
    """Write every row's predictions for a kitti2015- or kitti2012-layout folder in KITTI's
    formats (the same for both), at the ground truth's resolution (what the KITTI server
    accepts; :class:`FilePredictor` reads it):
    ``OUT/flow/NNNNNN_10.png`` (flow PNG, every pixel valid), ``OUT/disp_0/NNNNNN_10.png``
    (disparity PNG, devkit writer), ``OUT/mask/NNNNNN_10.png`` (uint8, 255 = moving); further
    rows under ``OUT/rigid_ego/``, ``OUT/rigid_align/``. Files are written atomically.

    Returns:
        The number of frames written.
    """
    out = Path(out)
    dataset = kitti_dataset(root, layout, resolve_size(size, predictor))
    n = 0
    for batch in eval_batches(dataset, 1, collate_eval, progress, "predict"):
        rows = predictor.predict(batch)
        check_rows(rows, predictor)
        for i, frame_id in enumerate(batch["frame_id"]):
            h, w = batch["flow_occ"][i].shape[:2]
            for row, pred in rows.items():
                base = out / row if row else out
                arrays = prediction_to_original(pred, i, (w, h))
                name = f"{frame_id}_10.png"
                if "flow" in arrays:
                    write_flow_png(base / "flow" / name, arrays["flow"])
                if "disp" in arrays:
                    write_disparity_png(base / "disp_0" / name, arrays["disp"])
                if "mask" in arrays:
                    write_png(base / "mask" / name,
                              np.where(arrays["mask"], 255, 0).astype(np.uint8))
            n += 1
    return n


def write_kitti2015_predictions(predictor: Predictor, root: PathLike, out: PathLike,
                                size: Size | None | str = AUTO, progress: bool = True) -> int:
    """:func:`write_kitti_predictions` for a kitti2015-layout folder."""
    return write_kitti_predictions(predictor, root, out, "kitti2015", size, progress)


def write_odometry_predictions(predictor: Predictor, root: PathLike, sequence: int | str,
                               out: PathLike, size: Size | None | str = AUTO,
                               progress: bool = True) -> Path:
    """Write the chained trajectory of every row with a pose as ``OUT/SS.txt`` (main row) and
    ``OUT/<row>/SS.txt``, in the KITTI poses format (camera-to-world, first frame identity).

    Returns:
        The path of the main row's file (or of the first row's when the main row has no pose).
    """
    out = Path(out)
    _, _, trajectories = predict_trajectories(predictor, root, sequence, size, progress)
    seq = sequence_name(sequence)
    paths = []
    for row, trajectory in trajectories.items():
        path = (out / row if row else out) / f"{seq}.txt"
        write_odometry_poses(path, trajectory)
        paths.append(path)
    return paths[0]


def write_json(path: PathLike, results: Mapping[str, Any]) -> None:
    """Write results as JSON atomically, keys sorted; NaN becomes ``null`` (valid JSON)."""
    def clean(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v
    text = json.dumps(clean(results), indent=2, sort_keys=True, allow_nan=False)
    atomic_write_text(path, text + "\n")
