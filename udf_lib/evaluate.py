"""Dataset-level evaluation: the paper's five tables, for networks, OpenCV baselines and files.

The pieces, in the order one evaluation runs through them:

1. A :class:`Predictor` turns a batch of a dataset (``L1, R1, L2, R2`` at network size, ``K``,
   ``baseline``; :class:`~udf_lib.data.datasets.Kitti2015Eval` or
   :class:`~udf_lib.data.datasets.OdometrySequence`) into one :class:`Prediction` per **row**:

   * ``""`` (the main row): optical flow ``F12``, left disparity, motion mask, pose ``T12``;
   * ``"rigid_ego"``: the rigid flow of depth + MotionNet's pose (the paper's "Ego-motion" row);
   * ``"rigid_align"``: the rigid flow of depth + the refined pose (the "Ego+align" row).

   Implementations: :class:`ModelPredictor` (the three networks, optional rigid alignment),
   :class:`OpenCVPredictor` (DIS / Farneback flow, SGBM / BM stereo), :class:`GroundTruthPredictor`
   (ground truth as the prediction: zero errors), :class:`ZeroPredictor` (zero flow, zero
   disparity, no motion, identity pose: a reference row) and :class:`FilePredictor` (predictions
   written to disk by any method, in KITTI's formats).
2. Predictions go to the ground truth's resolution exactly as the original code did
   (``shared/reference/metrics.md`` §1.6): :func:`flow_to_original`,
   :func:`disparity_to_original`, :func:`mask_to_original`.
3. :func:`evaluate_kitti2015` scores every row with :mod:`udf_lib.metrics` and returns the fixed
   JSON keys (``flow.epe_all``, ..., with a row prefix such as ``rigid_align.flow.epe_static``);
   :func:`evaluate_odometry` chains the two-frame poses and returns ``odometry.*``.
4. :func:`write_kitti2015_predictions` / :func:`write_odometry_predictions` write any
   predictor's output in KITTI's formats; :class:`FilePredictor` and
   :func:`evaluate_odometry_file` score such files.
5. :func:`format_table1` ... :func:`format_table5` print Markdown tables in the paper's layout,
   with the paper's own KITTI numbers (:data:`PAPER_TABLE1` ...) as reference rows.
"""
from __future__ import annotations

import json
import math
import os
import time
from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, Union

import cv2
import numpy as np
import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from .alignment import Selection, refine_pose
from .checkpoints import find_checkpoint, load_checkpoint, networks_from_checkpoint
from .baselines import FLOW_METHODS, STEREO_METHODS, opencv_disparity, opencv_flow
from .consistency import PAPER_DELTA, motion_mask
from .data.datasets import PAPER_SIZE, DatasetError, Kitti2015Eval, OdometrySequence
from .data.kitti import (
    KittiFormatError,
    read_disparity_png,
    read_flow_png,
    read_odometry_poses,
    write_disparity_png,
    write_flow_png,
    write_odometry_poses,
)
from .fileio import atomic_write_bytes
from .geometry import disparity_to_depth, pose_vec_to_mat, rigid_flow
from .metrics import (
    KITTI_FOCAL_BY_WIDTH,
    UDF_BASELINE,
    UDF_DEPTH,
    DepthProtocol,
    Ratio,
    aggregate_images,
    ate_over_snippets,
    chain_relative_poses,
    depth_errors,
    disparity_error_ratios,
    disparity_to_depth_for_eval,
    flow_error_ratios,
    kitti_odometry_errors,
    moving_fraction_in_region_ratio,
    segmentation_scores,
)
from .warp import occlusion_mask

__all__ = [
    "MAIN_ROW",
    "ROW_LABELS",
    "Prediction",
    "Predictor",
    "ModelPredictor",
    "OpenCVPredictor",
    "GroundTruthPredictor",
    "ZeroPredictor",
    "FilePredictor",
    "load_predictor",
    "make_predictor",
    "flow_to_original",
    "disparity_to_original",
    "mask_to_original",
    "fill_invalid_disparity",
    "EvalConfig",
    "evaluate_kitti2015",
    "odometry_scores",
    "evaluate_odometry",
    "evaluate_odometry_file",
    "write_kitti2015_predictions",
    "write_odometry_predictions",
    "write_json",
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_TABLE4",
    "PAPER_TABLE5",
    "rows_from_results",
    "format_table1",
    "format_table2",
    "format_table3",
    "format_table4",
    "format_table5",
]

PathLike = Union[str, os.PathLike]
Size = tuple[int, int]
#: ``size="auto"``: use the predictor's own input size (:attr:`Predictor.size`).
AUTO = "auto"

#: The main row's prefix (no prefix: keys are ``flow.epe_all``, ...).
MAIN_ROW = ""
#: Row prefix -> the paper's name of the row.
ROW_LABELS: Mapping[str, str] = {MAIN_ROW: "", "rigid_ego": "Ego-motion",
                                 "rigid_align": "Ego+align"}
#: The quantities a :class:`Prediction` may carry.
QUANTITIES = ("flow", "disp", "mask", "T12", "region")


# --------------------------------------------------------------------------------------------
# predictions and predictors


@dataclass
class Prediction:
    """What one row predicts for a batch, at the network (input) resolution ``h x w``.

    Every field is optional (None: not predicted).

    Attributes:
        flow: ``(B, 2, h, w)`` optical flow ``F12`` in pixels of ``h x w`` (channel 0 = u).
        disp: ``(B, 1, h, w)`` left-image disparity in pixels of ``h x w`` (``d >= 0``).
        mask: ``(B, 1, h, w)`` soft motion mask in ``[0, 1]`` (1 = moving).
        T12: ``(B, 4, 4)`` pose, camera-1 to camera-2 coordinates, metres.
        region: ``(B, 1, h, w)`` the rigid-alignment region ``R`` (1 inside).
    """

    flow: Tensor | None = None
    disp: Tensor | None = None
    mask: Tensor | None = None
    T12: Tensor | None = None
    region: Tensor | None = None

    def present(self) -> frozenset[str]:
        """Names of the fields that are not None."""
        return frozenset(f.name for f in fields(self) if getattr(self, f.name) is not None)


class Predictor(ABC):
    """Something that predicts rows of the paper's tables for a batch of a dataset.

    Attributes:
        name: the label of the method in tables (e.g. ``"OpenCV DIS medium + SGBM"``).
        size: the input size ``(W, H)`` it wants (the dataset resizes the images to it), or None
            for the images' original size.
        outputs: row prefix -> the quantities (:data:`QUANTITIES`) the row may carry; a row may
            carry fewer when the data lack something (e.g. no ``obj_map``).
    """

    name: str = "predictor"
    size: Size | None = None
    outputs: Mapping[str, frozenset[str]] = {}

    @abstractmethod
    def predict(self, batch: Mapping[str, Any]) -> dict[str, Prediction]:
        """Predictions of every row for ``batch`` (a collated dataset batch: ``L1, R1, L2, R2``
        ``(B, 3, h, w)``, ``K`` ``(B, 3, 3)`` at ``h x w``, ``baseline`` ``(B,)``, plus the
        dataset's ground truth and ids, which only :class:`GroundTruthPredictor` and
        :class:`FilePredictor` read)."""


def _as_eval(net: nn.Module | None) -> nn.Module | None:
    return net.eval() if net is not None else None


class ModelPredictor(Predictor):
    """The paper's networks: PWC-Flow, PWC-Disp, MotionNet, and the rigid alignment module.

    Rows (with the networks given):

    * main: ``flow`` = PWC-Flow's ``F12`` at scale 0; ``disp`` = PWC-Disp's left disparity;
      ``T12`` = MotionNet's pose, or the refined pose ``T'12`` with ``align``; ``mask`` (all three
      networks) = ``motion_mask(F12, F_rig, O1, delta)`` with ``O1`` from the backward flow
      ``F21`` and ``F_rig`` from the refined pose (MotionNet's without ``align``).
    * ``rigid_ego`` (PWC-Disp + MotionNet): ``flow`` = ``rigid_flow(D1, T12, K)`` (Eq. 5) with
      ``D1 = baseline fx / d``; ``T12`` = MotionNet's pose.
    * ``rigid_align`` (``align``, all three): ``flow`` = the rigid flow of the refined pose
      ``T'12 = dT T12`` (Eq. 3-4, :func:`~udf_lib.alignment.refine_pose`), ``T12 = T'12``,
      ``region`` = ``R``.

    The networks are built by the caller (checkpoints: :func:`load_predictor`) and run in
    ``eval()`` mode under ``torch.no_grad``. MotionNet's output ``(B, 6)`` is read by
    :func:`~udf_lib.geometry.pose_vec_to_mat` with the translation in metres (the depth's
    unit).

    Args:
        flow_net: ``(img1, img2) -> list`` of flows, finest first, the first at input size.
        disp_net: ``(left, right) -> list`` of ``(B, 2, h, w)`` disparities, channel 0 left.
        pose_net: ``(img1, img2) -> (B, 6)`` pose vector of ``T12``.
        align: run the rigid alignment (needs all three networks).
        delta: motion-mask threshold in pixels (paper 3; the original code's default 4).
        selection: the alignment's region rule, ``"paper"`` or ``"original"``.
        size: input size ``(W, H)`` (paper: 832 x 256).
        device: where the networks run (default: their parameters' device).
        name: the label in tables.
    """

    def __init__(self, flow_net: nn.Module | None = None, disp_net: nn.Module | None = None,
                 pose_net: nn.Module | None = None, align: bool = False,
                 delta: float = PAPER_DELTA, selection: Selection = "paper",
                 size: Size | None = PAPER_SIZE, device: torch.device | str | None = None,
                 name: str = "udf") -> None:
        if flow_net is None and disp_net is None and pose_net is None:
            raise ValueError("ModelPredictor needs at least one of flow_net, disp_net, pose_net")
        if align and (flow_net is None or disp_net is None or pose_net is None):
            raise ValueError("align=True needs flow_net, disp_net and pose_net (the rigid "
                             "alignment uses flow, both depths and the MotionNet pose)")
        self.flow_net, self.disp_net, self.pose_net = (_as_eval(flow_net), _as_eval(disp_net),
                                                       _as_eval(pose_net))
        self.align, self.delta, self.selection = align, float(delta), selection
        self.size, self.name = size, name
        if device is None:
            params = [p for n in (flow_net, disp_net, pose_net) if n is not None
                      for p in n.parameters()]
            device = params[0].device if params else torch.device("cpu")
        self.device = torch.device(device)
        main = {q for q, net in (("flow", flow_net), ("disp", disp_net), ("T12", pose_net))
                if net is not None}
        outputs: dict[str, frozenset[str]] = {}
        if flow_net is not None and disp_net is not None and pose_net is not None:
            main.add("mask")
        outputs[MAIN_ROW] = frozenset(main)
        if disp_net is not None and pose_net is not None:
            outputs["rigid_ego"] = frozenset({"flow", "T12"})
        if align:
            outputs["rigid_align"] = frozenset({"flow", "T12", "region"})
        self.outputs = outputs

    def _left_disparity(self, left: Tensor, right: Tensor) -> Tensor:
        """``(B, 1, H, W)`` left disparity at full scale: ``PWCDisp.left_disparity`` where the
        network has it (skips the right-image decoder), else channel 0 of its output."""
        alone = getattr(self.disp_net, "left_disparity", None)
        return alone(left, right)[0] if alone is not None else self.disp_net(left, right)[0][:, :1]

    @torch.no_grad()
    def predict(self, batch: Mapping[str, Any]) -> dict[str, Prediction]:
        L1, R1, L2, R2 = (batch[k].to(self.device) for k in ("L1", "R1", "L2", "R2"))
        K = batch["K"].to(self.device, torch.float32)
        baseline = batch["baseline"].to(self.device, torch.float32)
        main = Prediction()
        rows = {MAIN_ROW: main}
        if self.flow_net is not None:
            main.flow = self.flow_net(L1, L2)[0]
        if self.disp_net is not None:
            main.disp = self._left_disparity(L1, R1)
        if self.pose_net is not None:
            main.T12 = pose_vec_to_mat(self.pose_net(L1, L2).float())
        if main.disp is None or main.T12 is None:
            return rows
        fx = K[:, 0, 0]
        depth1 = disparity_to_depth(main.disp, fx, baseline)
        T_ego = main.T12
        rows["rigid_ego"] = Prediction(flow=rigid_flow(depth1, T_ego, K), T12=T_ego)
        if main.flow is None:
            return rows
        visible = occlusion_mask(self.flow_net(L2, L1)[0])
        flow_rig = rows["rigid_ego"].flow
        if self.align:
            depth2 = disparity_to_depth(self._left_disparity(L2, R2), fx, baseline)
            T_ref, region = refine_pose(depth1, depth2, T_ego, K, main.flow, visible,
                                        selection=self.selection)
            flow_rig = rigid_flow(depth1, T_ref, K)
            rows["rigid_align"] = Prediction(flow=flow_rig, T12=T_ref, region=region)
            main.T12 = T_ref
        main.mask = motion_mask(main.flow, flow_rig, visible, self.delta)
        return rows


def _to_hwc_image(img: Tensor) -> np.ndarray:
    """``(3, h, w)`` float tensor in [0, 1] -> ``(h, w, 3)`` float32 numpy."""
    return img.detach().cpu().permute(1, 2, 0).numpy()


def fill_invalid_disparity(disp: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Fill the pixels without an estimate, as the KITTI devkit's ``interpolateBackground``.

    KITTI scores dense maps, so sparse stereo (SGBM marks mismatches and the left border
    invalid) must be filled. Along each row, a gap between two valid pixels gets the smaller
    (farther, "background") of the two disparities; gaps at the row ends get the nearest valid
    value. The same rule then runs along the columns for rows that had no valid pixel (the
    devkit only extrapolates at the top and bottom; an interior empty row is filled here too).

    Args:
        disp: ``(H, W)`` disparity in pixels.
        valid: ``(H, W)`` bool; None: ``disp > 0``.

    Returns:
        ``(H, W)`` float32 dense disparity (unchanged where valid; 0 if no pixel is valid).
    """
    d = np.asarray(disp, dtype=np.float32).copy()
    ok = (d > 0) if valid is None else np.asarray(valid, dtype=bool).copy()
    if d.ndim != 2 or ok.shape != d.shape:
        raise ValueError(f"disp must be (H, W) and valid the same shape, got {d.shape}, "
                         f"{ok.shape}")
    d, ok = _fill_rows(d, ok)
    d, ok = _fill_rows(d.T.copy(), ok.T.copy())
    return np.where(ok, d, 0.0).T.astype(np.float32)


def _fill_rows(d: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One pass of :func:`fill_invalid_disparity` along axis 1."""
    h, w = d.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    prev = np.maximum.accumulate(np.where(ok, cols, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(ok, cols, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    left = d[rows, np.clip(prev, 0, w - 1)]
    right = d[rows, np.clip(nxt, 0, w - 1)]
    has_l, has_r = prev >= 0, nxt < w
    fill = np.where(has_l & has_r, np.minimum(left, right), np.where(has_l, left, right))
    out = np.where(ok, d, np.where(has_l | has_r, fill, d))
    return out, ok | has_l | has_r


class OpenCVPredictor(Predictor):
    """OpenCV's classical methods: what a user would otherwise pick (the baseline rows).

    Main row only: ``flow`` from :func:`~udf_lib.baselines.opencv_flow` and/or ``disp`` from
    :func:`~udf_lib.baselines.opencv_disparity`, its invalid pixels filled by
    :func:`fill_invalid_disparity` (KITTI scores dense results).

    Args:
        flow_method: one of :data:`~udf_lib.baselines.FLOW_METHODS` or None.
        stereo_method: one of :data:`~udf_lib.baselines.STEREO_METHODS` or None.
        num_disparities: stereo search range in pixels; None: a fifth of the image width
            (rounded up to 16; KITTI's largest disparities are about 0.18 W).
        size: input size ``(W, H)``; None (default) runs at the original resolution.
    """

    def __init__(self, flow_method: str | None = "dis_medium", stereo_method: str | None = "sgbm",
                 num_disparities: int | None = None, size: Size | None = None) -> None:
        if flow_method is None and stereo_method is None:
            raise ValueError("OpenCVPredictor needs a flow_method or a stereo_method")
        if flow_method is not None and flow_method not in FLOW_METHODS:
            raise ValueError(f"unknown flow method {flow_method!r}; choose from {FLOW_METHODS}")
        if stereo_method is not None and stereo_method not in STEREO_METHODS:
            raise ValueError(f"unknown stereo method {stereo_method!r}; choose from "
                             f"{STEREO_METHODS}")
        self.flow_method, self.stereo_method = flow_method, stereo_method
        self.num_disparities, self.size = num_disparities, size
        labels = {"dis_ultrafast": "DIS ultrafast", "dis_fast": "DIS fast",
                  "dis_medium": "DIS medium", "farneback": "Farneback", "sgbm": "SGBM",
                  "sgbm_3way": "SGBM 3-way", "bm": "BM"}
        self.name = "OpenCV " + " + ".join(labels[m] for m in (flow_method, stereo_method)
                                           if m is not None)
        self.outputs = {MAIN_ROW: frozenset(
            q for q, m in (("flow", flow_method), ("disp", stereo_method)) if m is not None)}

    def predict(self, batch: Mapping[str, Any]) -> dict[str, Prediction]:
        pred = Prediction()
        n = batch["L1"].shape[0]
        if self.flow_method is not None:
            flows = [opencv_flow(_to_hwc_image(batch["L1"][i]), _to_hwc_image(batch["L2"][i]),
                                 self.flow_method) for i in range(n)]
            pred.flow = torch.from_numpy(np.stack(flows)).permute(0, 3, 1, 2)
        if self.stereo_method is not None:
            w = batch["L1"].shape[-1]
            nd = self.num_disparities or 16 * math.ceil(w / 5 / 16)
            disps = [fill_invalid_disparity(opencv_disparity(
                _to_hwc_image(batch["L1"][i]), _to_hwc_image(batch["R1"][i]), self.stereo_method,
                num_disparities=nd)) for i in range(n)]
            pred.disp = torch.from_numpy(np.stack(disps))[:, None]
        return {MAIN_ROW: pred}


def _stack(arrays: Sequence[np.ndarray | None], what: str) -> Tensor | None:
    """Stack per-image numpy arrays into a batch tensor (None if any is missing)."""
    if any(a is None for a in arrays):
        return None
    shapes = {a.shape for a in arrays}
    if len(shapes) > 1:
        raise ValueError(f"{what} of the batch differ in size {sorted(shapes)}; use batch_size=1")
    return torch.from_numpy(np.stack([np.asarray(a, dtype=np.float32) for a in arrays]))


class GroundTruthPredictor(Predictor):
    """The ground truth as the prediction (at its own resolution): every error is 0 and every
    score perfect. A test of the whole pipeline (resizing, file formats, aggregation).

    Main row: ``flow`` = ``flow_occ``, ``disp`` = ``disp_occ_0``, ``mask`` = ``obj_map > 0``
    (when present) and ``T12`` (odometry, or a kitti2015 folder with ``pose/``).
    """

    name = "ground truth"
    size = None
    outputs = {MAIN_ROW: frozenset({"flow", "disp", "mask", "T12"})}

    def predict(self, batch: Mapping[str, Any]) -> dict[str, Prediction]:
        pred = Prediction()
        if "flow_occ" in batch:
            pred.flow = _stack(batch["flow_occ"], "flow_occ").permute(0, 3, 1, 2)
            pred.disp = _stack(batch["disp_occ"], "disp_occ")[:, None]
            obj = batch.get("obj_map")
            if obj is not None and all(o is not None for o in obj):
                pred.mask = (_stack(obj, "obj_map") > 0).float()[:, None]
        T = batch.get("T12")
        if isinstance(T, Tensor):
            pred.T12 = T.to(torch.float64)
        elif T is not None and all(t is not None for t in T):
            pred.T12 = torch.from_numpy(np.stack(T))
        return {MAIN_ROW: pred}


class ZeroPredictor(Predictor):
    """The reference row "predict nothing": zero flow, zero disparity (infinite depth, capped at
    80 m), no moving pixel, identity pose. Its flow EPE is the mean GT flow magnitude."""

    name = "zero"
    size = None
    outputs = {MAIN_ROW: frozenset({"flow", "disp", "mask", "T12"})}

    def predict(self, batch: Mapping[str, Any]) -> dict[str, Prediction]:
        b, _, h, w = batch["L1"].shape
        return {MAIN_ROW: Prediction(flow=torch.zeros(b, 2, h, w), disp=torch.zeros(b, 1, h, w),
                                     mask=torch.zeros(b, 1, h, w),
                                     T12=torch.eye(4, dtype=torch.float64).expand(b, 4, 4))}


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
    ``ValueError`` names the file.
    """

    size = None

    def __init__(self, directory: PathLike) -> None:
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise DatasetError(f"{self.directory}: missing predictions folder")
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
                t = _stack(arrays, f"{q} predictions")
                setattr(pred, q, t.permute(0, 3, 1, 2) if q == "flow" else t[:, None])
            rows[row] = pred
        return rows


def load_predictor(checkpoint: PathLike, align: bool = True,
                   device: torch.device | str | None = None) -> ModelPredictor:
    """A :class:`ModelPredictor` from a training checkpoint (a run folder or a file).

    The networks are built from the checkpoint's config and loaded with
    ``torch.load(weights_only=True)`` (:func:`udf_lib.checkpoints.load_checkpoint`). A run folder
    gives its most advanced stage's ``best.pt`` (:func:`udf_lib.checkpoints.find_checkpoint`). A
    stage-1 checkpoint predicts flow only (its disparity and pose networks are untrained); later
    stages give all three networks, with the rigid alignment when ``align``. The input size is the
    config's ``size``.

    Raises:
        FileNotFoundError: no checkpoint at ``checkpoint``.
        udf_lib.checkpoints.CheckpointError: a truncated, foreign or unsafe checkpoint file.
    """
    path = Path(checkpoint)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such checkpoint file or run folder")
    ckpt = load_checkpoint(find_checkpoint(path))
    nets, config = networks_from_checkpoint(ckpt)
    if device is not None:
        nets.to(device)
    name = f"udf {config.name} stage {ckpt['stage']}"
    if set(ckpt["trained"]) == {"flow"}:
        return ModelPredictor(flow_net=nets.flow, size=config.size, delta=config.loss.delta,
                              name=name)
    return ModelPredictor(nets.flow, nets.disp, nets.pose, align=align, delta=config.loss.delta,
                          selection=config.align_selection, size=config.size, name=name)


def make_predictor(method: str) -> Predictor:
    """A predictor by name, as the CLI's ``--method`` takes it.

    * ``gt``: :class:`GroundTruthPredictor`; ``zero``: :class:`ZeroPredictor`;
    * ``opencv``: DIS medium + SGBM (the issue's baseline pair);
    * a flow method (``dis_medium``, ``dis_fast``, ``dis_ultrafast``, ``farneback``), a stereo
      method (``sgbm``, ``sgbm_3way``, ``bm``), or ``FLOW+STEREO`` such as ``dis_fast+bm``.
    """
    if method == "gt":
        return GroundTruthPredictor()
    if method == "zero":
        return ZeroPredictor()
    parts = ["dis_medium", "sgbm"] if method == "opencv" else method.split("+")
    flow = [p for p in parts if p in FLOW_METHODS]
    stereo = [p for p in parts if p in STEREO_METHODS]
    if len(flow) > 1 or len(stereo) > 1 or len(flow) + len(stereo) != len(parts):
        raise ValueError(f"unknown method {method!r}; choose gt, zero, opencv, one of "
                         f"{FLOW_METHODS + STEREO_METHODS} or FLOW+STEREO (e.g. dis_fast+bm)")
    return OpenCVPredictor(flow[0] if flow else None, stereo[0] if stereo else None)


# --------------------------------------------------------------------------------------------
# predictions at the ground truth's resolution (metrics.md §1.6)


def _check_size(size: Sequence[int]) -> Size:
    if len(size) != 2 or not all(int(s) == s and s > 0 for s in size):
        raise ValueError(f"size must be (W, H) with positive integers, got {tuple(size)}")
    return int(size[0]), int(size[1])


def flow_to_original(flow: np.ndarray, size: Size) -> np.ndarray:
    """A flow predicted at ``h x w`` at the GT size ``(W, H)``, as the original code does:
    ``u *= W / w``, ``v *= H / h``, then ``cv2.resize(..., INTER_LINEAR)`` (half-pixel centres,
    edge clamp).

    Args:
        flow: ``(h, w, 2)`` flow in pixels of ``h x w``.
        size: ``(W, H)`` of the ground truth.

    Returns:
        ``(H, W, 2)`` float32 flow in pixels of ``H x W``.
    """
    W, H = _check_size(size)
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"flow must have shape (h, w, 2), got {flow.shape}")
    h, w = flow.shape[:2]
    scaled = flow * np.array([W / w, H / h], dtype=np.float32)
    if (h, w) == (H, W):
        return scaled
    return cv2.resize(scaled, (W, H), interpolation=cv2.INTER_LINEAR)


def disparity_to_original(disp: np.ndarray, size: Size) -> np.ndarray:
    """A disparity predicted at ``h x w`` (pixels) at the GT size ``(W, H)``: ``d *= W / w``, then
    ``cv2.resize(..., INTER_LINEAR)`` (the original's ``W * resize(d / w)``).

    Returns:
        ``(H, W)`` float32 disparity in pixels of the GT resolution.
    """
    W, H = _check_size(size)
    disp = np.asarray(disp, dtype=np.float32)
    if disp.ndim != 2:
        raise ValueError(f"disp must have shape (h, w), got {disp.shape}")
    h, w = disp.shape
    scaled = disp * np.float32(W / w)
    if (h, w) == (H, W):
        return scaled
    return cv2.resize(scaled, (W, H), interpolation=cv2.INTER_LINEAR)


def mask_to_original(mask: np.ndarray, size: Size) -> np.ndarray:
    """A soft motion mask at ``h x w`` at the GT size ``(W, H)``: bilinear ``cv2.resize``, then
    ``>= 0.5`` (the original code).

    Returns:
        ``(H, W)`` bool, True = moving.
    """
    W, H = _check_size(size)
    mask = np.asarray(mask, dtype=np.float32)
    if mask.ndim != 2:
        raise ValueError(f"mask must have shape (h, w), got {mask.shape}")
    if mask.shape != (H, W):
        mask = cv2.resize(mask, (W, H), interpolation=cv2.INTER_LINEAR)
    return mask >= 0.5


def _region_to_original(region: np.ndarray, size: Size) -> np.ndarray:
    W, H = size
    region = np.asarray(region, dtype=np.uint8)
    if region.shape != (H, W):
        region = cv2.resize(region, (W, H), interpolation=cv2.INTER_NEAREST)
    return region > 0


def _image_arrays(pred: Prediction, i: int, size: Size) -> dict[str, np.ndarray]:
    """Image ``i`` of a batch prediction at the GT size ``(W, H)`` (numpy, HWC)."""
    out: dict[str, np.ndarray] = {}
    if pred.flow is not None:
        out["flow"] = flow_to_original(pred.flow[i].detach().cpu().permute(1, 2, 0).numpy(), size)
    if pred.disp is not None:
        out["disp"] = disparity_to_original(pred.disp[i, 0].detach().cpu().numpy(), size)
    if pred.mask is not None:
        out["mask"] = mask_to_original(pred.mask[i, 0].detach().cpu().numpy(), size)
    if pred.region is not None:
        out["region"] = _region_to_original(pred.region[i, 0].detach().cpu().numpy(), size)
    return out


# --------------------------------------------------------------------------------------------
# KITTI 2015 evaluation (Tables 1, 2, 5)


@dataclass(frozen=True)
class EvalConfig:
    """Choices of the KITTI 2015 evaluation; the defaults are the paper's (the original code's).

    Attributes:
        pooled: False (paper): flow and disparity metrics are the mean of per-image values;
            True (KITTI devkit): errors and pixel counts are summed over all images first.
            Depth and segmentation are always per-image means (as every reference does).
        strict_d1: D1 outliers with the devkit's ``>`` instead of UDF's ``>=``.
        depth_protocol: cap / mask / crop / scaling of depth (:data:`~udf_lib.metrics.UDF_DEPTH`).
        depth_camera: how disparity becomes depth, for GT and prediction alike. ``"udf"``:
            UDF's focal length from the image width (KITTI widths only) and a 0.54 m baseline;
            ``"calib"``: ``fx`` and baseline of the frame's calibration file; ``"auto"``
            (default): ``"udf"`` for KITTI widths, ``"calib"`` otherwise (rendered sets).
    """

    pooled: bool = False
    strict_d1: bool = False
    depth_protocol: DepthProtocol = field(default=UDF_DEPTH)
    depth_camera: Literal["auto", "udf", "calib"] = "auto"

    def __post_init__(self) -> None:
        if self.depth_camera not in ("auto", "udf", "calib"):
            raise ValueError(f"depth_camera must be 'auto', 'udf' or 'calib', got "
                             f"{self.depth_camera!r}")


def _depth_camera(width: int, K: np.ndarray, baseline: float, config: EvalConfig
                  ) -> tuple[float, float]:
    use_udf = config.depth_camera == "udf" or (config.depth_camera == "auto"
                                               and width in KITTI_FOCAL_BY_WIDTH)
    if use_udf:
        if width not in KITTI_FOCAL_BY_WIDTH:
            raise ValueError(f"depth_camera='udf' needs a KITTI image width "
                             f"{sorted(KITTI_FOCAL_BY_WIDTH)}, got {width}; use 'calib'")
        return KITTI_FOCAL_BY_WIDTH[width], UDF_BASELINE
    return float(K[0, 0]), float(baseline)


def _score_image(arrays: Mapping[str, np.ndarray], gt: Mapping[str, Any], config: EvalConfig
                 ) -> dict[str, Ratio | float]:
    """Every metric of one image of one row: ``{"flow.epe_all": Ratio, "depth.rmse": float}``."""
    moving = gt["obj_map"]
    out: dict[str, Ratio | float] = {}
    if "flow" in arrays:
        ratios = flow_error_ratios(arrays["flow"], gt["flow_occ"], gt["flow_occ_valid"],
                                   gt["flow_noc_valid"], moving)
        out.update({f"flow.{k}": v for k, v in ratios.items()})
    if "disp" in arrays:
        ratios = disparity_error_ratios(arrays["disp"], gt["disp_occ"], gt["disp_noc_valid"],
                                        moving, strict=config.strict_d1)
        out.update({f"disp.{k}": v for k, v in ratios.items()})
        h, w = gt["disp_occ"].shape
        fx, b = _depth_camera(w, gt["K_orig"], gt["baseline"], config)
        valid = gt["disp_occ_valid"]
        depth_gt = disparity_to_depth_for_eval(gt["disp_occ"], fx, b, valid=valid)
        depth_pred = disparity_to_depth_for_eval(arrays["disp"], fx, b)
        errors = depth_errors(depth_pred, depth_gt, valid, config.depth_protocol)
        out.update({f"depth.{k}": v for k, v in errors.items()})
    if "mask" in arrays and moving is not None:
        scores = segmentation_scores(arrays["mask"], moving)
        out.update({f"mask.{k}": v for k, v in scores.items()})
    if "region" in arrays and moving is not None:
        out["region.moving_fraction"] = moving_fraction_in_region_ratio(arrays["region"], moving)
    return out


def _aggregate(per_image: Sequence[Mapping[str, Ratio | float]], pooled: bool
               ) -> dict[str, float]:
    """Ratio metrics pooled or averaged as asked; floats always averaged; region R pooled (the
    paper's "1.4% of the moving object pixels" counts pixels over all images)."""
    keys = list(per_image[0])
    groups = {"pooled": [k for k in keys if k.startswith("region.")
                         or (pooled and isinstance(per_image[0][k], Ratio))]}
    groups["mean"] = [k for k in keys if k not in groups["pooled"]]
    out: dict[str, float] = {}
    for how, ks in groups.items():
        if ks:
            out.update(aggregate_images([{k: d[k] for k in ks} for d in per_image],
                                        pooled=how == "pooled"))
    return {k: out[k] for k in keys}


def _resolve_size(size: Size | None | str, predictor: Predictor) -> Size | None:
    if size == AUTO:
        return predictor.size
    return None if size is None else _check_size(size)  # type: ignore[arg-type]


def _check_rows(rows: Mapping[str, Prediction], predictor: Predictor) -> None:
    for row, pred in rows.items():
        allowed = predictor.outputs.get(row)
        if allowed is None or not pred.present() <= allowed:
            raise ValueError(f"{predictor.name}: row {row!r} carries {sorted(pred.present())}, "
                             f"but the predictor declares {dict(predictor.outputs)}")


def _batches(dataset: Any, batch_size: int, collate: Any, progress: bool, what: str
             ) -> Iterable[Mapping[str, Any]]:
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=collate)
    return tqdm(loader, desc=what, unit="batch", disable=not progress)


def _kitti_gt(batch: Mapping[str, Any], i: int) -> dict[str, Any]:
    keys = ("flow_occ", "flow_occ_valid", "flow_noc_valid", "disp_occ", "disp_occ_valid",
            "disp_noc_valid", "obj_map", "K_orig")
    gt = {k: batch[k][i] for k in keys}
    gt["baseline"] = float(batch["baseline"][i])
    return gt


def evaluate_kitti2015(predictor: Predictor, root: PathLike, size: Size | None | str = AUTO,
                       config: EvalConfig = EvalConfig(), batch_size: int = 1,
                       progress: bool = True) -> dict[str, float]:
    """Tables 1, 2 and 5 on a folder in the kitti2015 layout (KITTI 2015 or a rendered set).

    Every row of the predictor is scored on every image at the ground truth's resolution
    (predictions resized by :func:`flow_to_original` etc.), then aggregated over images (per-image
    mean, or pooled with ``config.pooled``).

    Keys (a row prefix ``rigid_ego.`` / ``rigid_align.`` before each for the rigid rows):

    * ``flow.epe_all, epe_noc, epe_occ`` (occluded pixels only), ``epe_move, epe_static``,
      ``fl_all`` (fraction), ``fl_move, fl_static``;
    * ``disp.d1_all`` (fraction), ``disp.epe, d1_noc, d1_occ, d1_move, d1_static``;
    * ``depth.abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3``;
    * ``mask.pixel_acc, mean_acc, mean_iou, fw_iou`` (with ``obj_map``);
    * ``region.moving_fraction`` (alignment row): moving pixels inside ``R`` / moving pixels;
    * ``time.per_frame_s``: the predictor's wall time per image (main row only).

    Move / static splits and mask scores need ``obj_map/``.

    Args:
        predictor: any :class:`Predictor`.
        root: the dataset folder (:class:`~udf_lib.data.datasets.Kitti2015Eval`).
        size: network input size ``(W, H)``; ``"auto"``: the predictor's; None: original.
        config: :class:`EvalConfig`.
        batch_size: images per predictor call (1 for real KITTI at original size, whose
            image sizes differ).
        progress: show a tqdm progress bar.

    Returns:
        ``{key: float}`` (NaN where a metric has no pixel, e.g. ``epe_move`` without movers).
    """
    dataset = Kitti2015Eval(root, _resolve_size(size, predictor))
    per_row: dict[str, list[dict[str, Ratio | float]]] = {}
    seconds, n_images = 0.0, 0
    for batch in _batches(dataset, batch_size, Kitti2015Eval.collate, progress, "kitti2015"):
        start = time.perf_counter()
        rows = predictor.predict(batch)
        seconds += time.perf_counter() - start
        _check_rows(rows, predictor)
        for i, frame_id in enumerate(batch["frame_id"]):
            gt = _kitti_gt(batch, i)
            h, w = gt["flow_occ"].shape[:2]
            for row, pred in rows.items():
                scores = _score_image(_image_arrays(pred, i, (w, h)), gt, config)
                per_row.setdefault(row, []).append(scores)
            n_images += 1
    results: dict[str, float] = {}
    for row, per_image in per_row.items():
        if per_image and per_image[0]:
            prefix = f"{row}." if row else ""
            results.update({prefix + k: v for k, v in _aggregate(per_image, config.pooled).items()})
    results["time.per_frame_s"] = seconds / max(n_images, 1)
    return results


# --------------------------------------------------------------------------------------------
# odometry (Tables 3, 4)


def odometry_scores(gt_poses: np.ndarray, pred_poses: np.ndarray, first: int = 9
                    ) -> dict[str, float]:
    """Tables 3 and 4 of one trajectory: ``odometry.ate_mean``, ``odometry.ate_std`` (metres, 5-
    frame snippets, least-squares scale per snippet) and ``odometry.t_err`` (%),
    ``odometry.r_err`` (degrees per 100 m) over 100-800 m segments starting at frame ``first``
    (UDF: 9; devkit: 0). NaN for t_err / r_err when the trajectory is shorter than 100 m.

    Args:
        gt_poses, pred_poses: ``(N, 4, 4)`` camera-to-world poses of the same frames.
    """
    out = ate_over_snippets(gt_poses, pred_poses)
    out.update(kitti_odometry_errors(gt_poses, pred_poses, first=first))
    return {f"odometry.{k}": v for k, v in out.items()}


def _sequence_name(sequence: int | str) -> str:
    return f"{int(sequence):02d}" if str(sequence).isdigit() else str(sequence)


def _predict_trajectories(predictor: Predictor, root: PathLike, sequence: int | str,
                          size: Size | None | str, progress: bool
                          ) -> tuple[OdometrySequence, int, dict[str, np.ndarray]]:
    """Chained camera-to-world trajectories of every row with a pose, from the first frame."""
    dataset = OdometrySequence(root, sequence, _resolve_size(size, predictor))
    rel: dict[str, list[np.ndarray]] = {}
    indices: list[int] = []
    for batch in _batches(dataset, 1, None, progress, f"odometry {dataset.sequence}"):
        rows = predictor.predict(batch)
        _check_rows(rows, predictor)
        indices += [int(i) for i in batch["index"]]
        for row, pred in rows.items():
            if pred.T12 is not None:
                rel.setdefault(row, []).append(pred.T12.detach().cpu().double().numpy())
    if not rel:
        raise ValueError(f"{predictor.name} predicts no pose (T12) for odometry")
    first = indices[0]
    if indices != list(range(first, first + len(indices))):
        gap = next(a for a, b in zip(indices, indices[1:]) if b != a + 1)
        raise DatasetError(f"{root}: sequence {dataset.sequence} has a gap after frame {gap}; "
                           f"the trajectory needs consecutive frames")
    trajectories = {row: chain_relative_poses(_nearest_rigid(np.concatenate(T)))
                    for row, T in rel.items()}
    return dataset, first, trajectories


def _nearest_rigid(T: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` poses with each rotation replaced by the nearest rotation matrix (SVD,
    float64). A float32 rotation is orthonormal only to ~1e-7, and ``arccos((tr R - 1) / 2)``
    of r_err turns that into ~3e-4 rad (its derivative is unbounded at 0): the ground-truth
    poses read through float32 would score r_err ~ 0.03 deg / 100 m instead of 0."""
    U, _, Vt = np.linalg.svd(T[:, :3, :3])
    fix = np.ones((T.shape[0], 3))
    fix[:, 2] = np.sign(np.linalg.det(U @ Vt))
    out = T.copy()
    out[:, :3, :3] = (U * fix[:, None, :]) @ Vt
    return out


def evaluate_odometry(predictor: Predictor, root: PathLike, sequence: int | str,
                      size: Size | None | str = AUTO, progress: bool = True,
                      first: int = 9) -> dict[str, float]:
    """Tables 3 and 4 for a KITTI odometry sequence (or a rendered one).

    The predictor's two-frame poses ``T_{i,i+1}`` are chained into a camera-to-world trajectory
    (:func:`~udf_lib.metrics.chain_relative_poses`) and scored against ``poses/SS.txt`` by
    :func:`odometry_scores`, for every row that predicts a pose (``odometry.*``,
    ``rigid_ego.odometry.*``, ...).

    Raises:
        DatasetError: no ground-truth pose file, or a gap in the frames.
    """
    dataset, start, trajectories = _predict_trajectories(predictor, root, sequence, size,
                                                         progress)
    if dataset.poses is None:
        raise DatasetError(f"{Path(root) / 'poses' / (dataset.sequence + '.txt')}: missing "
                           f"ground-truth poses")
    results: dict[str, float] = {}
    for row, trajectory in trajectories.items():
        gt = dataset.poses[start:start + len(trajectory)]
        prefix = f"{row}." if row else ""
        results.update({prefix + k: v for k, v in
                        odometry_scores(gt, trajectory, first).items()})
    return results


def evaluate_odometry_file(root: PathLike, sequence: int | str, predictions: PathLike,
                           first: int = 9) -> dict[str, float]:
    """Tables 3 and 4 of a predicted trajectory file (KITTI poses format, camera-to-world, one
    line per frame, as ``udf predict`` or any other codebase writes it) against
    ``ROOT/poses/SS.txt``.

    Raises:
        FileNotFoundError: a missing file (named).
        ValueError: the two files hold different numbers of poses (both named).
    """
    seq = _sequence_name(sequence)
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
# predictions on disk


def write_kitti2015_predictions(predictor: Predictor, root: PathLike, out: PathLike,
                                size: Size | None | str = AUTO, progress: bool = True) -> int:
    """Write every row's predictions for a kitti2015-layout folder in KITTI's formats, at the
    ground truth's resolution (what the KITTI server accepts; :class:`FilePredictor` reads it):
    ``OUT/flow/NNNNNN_10.png`` (flow PNG, every pixel valid), ``OUT/disp_0/NNNNNN_10.png``
    (disparity PNG, devkit writer), ``OUT/mask/NNNNNN_10.png`` (uint8, 255 = moving); further
    rows under ``OUT/rigid_ego/``, ``OUT/rigid_align/``. Files are written atomically.

    Returns:
        The number of frames written.
    """
    out = Path(out)
    dataset = Kitti2015Eval(root, _resolve_size(size, predictor))
    n = 0
    for batch in _batches(dataset, 1, Kitti2015Eval.collate, progress, "predict"):
        rows = predictor.predict(batch)
        _check_rows(rows, predictor)
        for i, frame_id in enumerate(batch["frame_id"]):
            h, w = batch["flow_occ"][i].shape[:2]
            for row, pred in rows.items():
                base = out / row if row else out
                arrays = _image_arrays(pred, i, (w, h))
                name = f"{frame_id}_10.png"
                if "flow" in arrays:
                    write_flow_png(base / "flow" / name, arrays["flow"])
                if "disp" in arrays:
                    write_disparity_png(base / "disp_0" / name, arrays["disp"])
                if "mask" in arrays:
                    _write_mask_png(base / "mask" / name, arrays["mask"])
            n += 1
    return n


def _write_mask_png(path: Path, mask: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", np.where(mask, 255, 0).astype(np.uint8))
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode the mask")
    atomic_write_bytes(path, buf.tobytes())


def write_odometry_predictions(predictor: Predictor, root: PathLike, sequence: int | str,
                               out: PathLike, size: Size | None | str = AUTO,
                               progress: bool = True) -> Path:
    """Write the chained trajectory of every row with a pose as ``OUT/SS.txt`` (main row) and
    ``OUT/<row>/SS.txt``, in the KITTI poses format (camera-to-world, first frame identity).

    Returns:
        The path of the main row's file (or of the first row's when the main row has no pose).
    """
    out = Path(out)
    _, _, trajectories = _predict_trajectories(predictor, root, sequence, size, progress)
    seq = _sequence_name(sequence)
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
    atomic_write_bytes(Path(path), (text + "\n").encode())


# --------------------------------------------------------------------------------------------
# the paper's tables


#: Table 1 of the paper (optical flow EPE; Fl-all a fraction). Noc / Occ / All are the paper's
#: KITTI 2012 training columns (Occ = occluded pixels only), Move / Static / All its KITTI 2015
#: training columns, Fl-all the KITTI 2015 test set.
PAPER_TABLE1: Mapping[str, Mapping[str, float]] = {
    "Ours (PWC-only)": {"flow.epe_noc": 1.15, "flow.epe_occ": 11.2, "flow.epe_all_2012": 2.68,
                        "flow.epe_move": 5.92, "flow.epe_static": 7.68, "flow.epe_all": 7.88},
    "Ours (Ego-motion)": {"flow.epe_noc": 2.27, "flow.epe_occ": 6.67, "flow.epe_all_2012": 2.86,
                          "flow.epe_move": 35.9, "flow.epe_static": 4.53, "flow.epe_all": 11.9},
    "Ours (Ego+align)": {"flow.epe_noc": 1.46, "flow.epe_occ": 4.88, "flow.epe_all_2012": 1.93,
                         "flow.epe_move": 36.5, "flow.epe_static": 2.99, "flow.epe_all": 10.69},
    "Ours (Full)": {"flow.epe_noc": 1.04, "flow.epe_occ": 5.18, "flow.epe_all_2012": 1.64,
                    "flow.epe_move": 5.30, "flow.epe_static": 5.39, "flow.epe_all": 5.58,
                    "flow.fl_all": 0.1800},
}
#: Table 2 of the paper (depth on KITTI 2015 training, D1-all a fraction).
PAPER_TABLE2: Mapping[str, Mapping[str, float]] = {
    "Godard et al. 2017 (stereo)": {
        "depth.abs_rel": 0.068, "depth.sq_rel": 0.835, "depth.rmse": 4.392,
        "depth.rmse_log": 0.146, "disp.d1_all": 0.09194, "depth.a1": 0.942, "depth.a2": 0.978,
        "depth.a3": 0.989},
    "Ours (Stereo-only)": {
        "depth.abs_rel": 0.060, "depth.sq_rel": 0.833, "depth.rmse": 4.187,
        "depth.rmse_log": 0.135, "disp.d1_all": 0.07073, "depth.a1": 0.955, "depth.a2": 0.981,
        "depth.a3": 0.990},
    "Ours (Ego-motion)": {
        "depth.abs_rel": 0.052, "depth.sq_rel": 0.593, "depth.rmse": 3.488,
        "depth.rmse_log": 0.121, "disp.d1_all": 0.06431, "depth.a1": 0.964, "depth.a2": 0.985,
        "depth.a3": 0.992},
    "Ours (Full)": {
        "depth.abs_rel": 0.049, "depth.sq_rel": 0.515, "depth.rmse": 3.404,
        "depth.rmse_log": 0.121, "disp.d1_all": 0.05943, "depth.a1": 0.965, "depth.a2": 0.984,
        "depth.a3": 0.992},
}
#: Table 3 of the paper (ATE in metres on 5-frame snippets), by sequence.
PAPER_TABLE3: Mapping[str, Mapping[str, Mapping[str, float]]] = {
    "ORB-SLAM (full)": {"09": {"odometry.ate_mean": 0.014, "odometry.ate_std": 0.008},
                        "10": {"odometry.ate_mean": 0.012, "odometry.ate_std": 0.011}},
    "Ours (Ego-motion)": {"09": {"odometry.ate_mean": 0.023, "odometry.ate_std": 0.010},
                          "10": {"odometry.ate_mean": 0.022, "odometry.ate_std": 0.016}},
    "Ours (Ego+align)": {"09": {"odometry.ate_mean": 0.013, "odometry.ate_std": 0.006},
                         "10": {"odometry.ate_mean": 0.015, "odometry.ate_std": 0.010}},
    "Ours (Full)": {"09": {"odometry.ate_mean": 0.012, "odometry.ate_std": 0.006},
                    "10": {"odometry.ate_mean": 0.013, "odometry.ate_std": 0.008}},
}
#: Table 4 of the paper (t_err in %, r_err in degrees per 100 m), by sequence.
PAPER_TABLE4: Mapping[str, Mapping[str, Mapping[str, float]]] = {
    "ORB-SLAM (full)": {"09": {"odometry.t_err": 15.30, "odometry.r_err": 0.26},
                        "10": {"odometry.t_err": 3.68, "odometry.r_err": 0.48}},
    "Ours (Ego-motion)": {"09": {"odometry.t_err": 13.98, "odometry.r_err": 5.36},
                          "10": {"odometry.t_err": 19.67, "odometry.r_err": 9.13}},
    "Ours (Ego+align)": {"09": {"odometry.t_err": 8.15, "odometry.r_err": 3.02},
                         "10": {"odometry.t_err": 9.54, "odometry.r_err": 4.80}},
    "Ours (Full)": {"09": {"odometry.t_err": 5.21, "odometry.r_err": 1.80},
                    "10": {"odometry.t_err": 5.20, "odometry.r_err": 2.18}},
}
#: Table 5 of the paper (motion segmentation on KITTI 2015 training).
PAPER_TABLE5: Mapping[str, Mapping[str, float]] = {
    "Yang et al. 2018 (EPC)": {"mask.pixel_acc": 0.89, "mask.mean_acc": 0.75,
                               "mask.mean_iou": 0.52, "mask.fw_iou": 0.87},
    "Ours (Full)": {"mask.pixel_acc": 0.90, "mask.mean_acc": 0.82, "mask.mean_iou": 0.56,
                    "mask.fw_iou": 0.88},
}

#: The label suffix of the paper's reference rows.
PAPER_LABEL = "paper, KITTI"


def rows_from_results(results: Mapping[str, float], label: str) -> dict[str, dict[str, float]]:
    """Split prefixed results into table rows: ``{label: main row, "label (Ego-motion)": the
    rigid_ego row, "label (Ego+align)": the rigid_align row}``, keys without the prefix."""
    rows: dict[str, dict[str, float]] = {}
    for key, value in results.items():
        head, _, rest = key.partition(".")
        row, metric = (head, rest) if head in ROW_LABELS and head else (MAIN_ROW, key)
        name = f"{label} ({ROW_LABELS[row]})" if row else label
        rows.setdefault(name, {})[metric] = value
    return rows


def _cell(values: Mapping[str, float], key: str, kind: str) -> str:
    v = values.get(key)
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "--"
    if kind == "percent":
        return f"{100.0 * v:.2f}%"
    return f"{v:.3f}" if kind == "3" else f"{v:.2f}"


def _table(title: str, columns: Sequence[tuple[str, str, str]],
           ours: Mapping[str, Mapping[str, float]], paper: Mapping[str, Mapping[str, float]],
           note: str) -> str:
    """A Markdown table: ``columns`` = (header, key, format) with format ``"2"``, ``"3"`` or
    ``"percent"``; our rows first, then the paper's, labelled ``(paper, KITTI)``."""
    lines = [f"**{title}**", "", "| Method | " + " | ".join(c[0] for c in columns) + " |",
             "|---|" + "---:|" * len(columns)]
    for label, values in list(ours.items()) + [(f"{k} ({PAPER_LABEL})", v)
                                               for k, v in paper.items()]:
        lines.append(f"| {label} | " + " | ".join(_cell(values, key, kind)
                                                  for _, key, kind in columns) + " |")
    return "\n".join(lines + ["", note, ""])


def format_table1(ours: Mapping[str, Mapping[str, float]]) -> str:
    """Table 1 (optical flow) as Markdown: EPE Noc, Occ (occluded pixels only), All, then EPE
    on moving / static pixels, All, and Fl-all. ``ours``: ``{label: results}`` (e.g. from
    :func:`rows_from_results`)."""
    columns = [("Noc", "flow.epe_noc", "2"), ("Occ", "flow.epe_occ", "2"),
               ("All", "flow.epe_all_2012", "2"), ("Move", "flow.epe_move", "2"),
               ("Static", "flow.epe_static", "2"), ("All", "flow.epe_all", "2"),
               ("Fl-all", "flow.fl_all", "percent")]
    # The paper's first "All" is its KITTI 2012 column; ours are both the same data set's.
    mine = {k: {**v, "flow.epe_all_2012": v.get("flow.epe_all", math.nan)}
            for k, v in ours.items()}
    note = ("Ours: one data set (Noc/Occ/All and Move/Static/All on the same images). Paper: "
            "Noc/Occ/All on KITTI 2012 train, Move/Static/All on KITTI 2015 train, Fl-all on the "
            "KITTI 2015 test set. Occ = occluded pixels only.")
    return _table("Table 1: optical flow (EPE in px; Fl-all: outliers > 3 px and > 5%)", columns,
                  mine, PAPER_TABLE1, note)


def format_table2(ours: Mapping[str, Mapping[str, float]]) -> str:
    """Table 2 (depth and disparity) as Markdown: Abs Rel, Sq Rel, RMSE, RMSE log, D1-all,
    δ < 1.25, δ < 1.25², δ < 1.25³."""
    columns = [("Abs Rel", "depth.abs_rel", "3"), ("Sq Rel", "depth.sq_rel", "3"),
               ("RMSE", "depth.rmse", "3"), ("RMSE log", "depth.rmse_log", "3"),
               ("D1-all", "disp.d1_all", "percent"), ("δ < 1.25", "depth.a1", "3"),
               ("δ < 1.25²", "depth.a2", "3"), ("δ < 1.25³", "depth.a3", "3")]
    return _table("Table 2: depth (capped to [1e-3, 80] m) and disparity", columns, ours,
                  PAPER_TABLE2, "Paper: KITTI 2015 training set (200 images).")


def _by_sequence(rows: Mapping[str, Mapping[str, Mapping[str, float]]], sequences: Sequence[str]
                 ) -> dict[str, dict[str, float]]:
    """``{label: {seq: {key: v}}}`` -> ``{label: {"seq/key": v}}``."""
    return {label: {f"{s}/{k}": v for s in sequences for k, v in per_seq.get(s, {}).items()}
            for label, per_seq in rows.items()}


def format_table3(ours: Mapping[str, Mapping[str, Mapping[str, float]]],
                  sequences: Sequence[str] = ("09", "10")) -> str:
    """Table 3 (ATE on 5-frame snippets, ``mean ± std`` metres) as Markdown; ``ours``:
    ``{label: {sequence: results}}``."""
    def cell(values: Mapping[str, float], s: str) -> str:
        m, sd = values.get(f"{s}/odometry.ate_mean"), values.get(f"{s}/odometry.ate_std")
        if m is None or sd is None or math.isnan(m):
            return "--"
        return f"{m:.3f} ± {sd:.3f}"
    lines = ["**Table 3: absolute trajectory error on 5-frame snippets (m)**", "",
             "| Method | " + " | ".join(f"Sequence {s}" for s in sequences) + " |",
             "|---|" + "---:|" * len(sequences)]
    mine = _by_sequence(ours, sequences)
    paper = {f"{k} ({PAPER_LABEL})": v for k, v in _by_sequence(PAPER_TABLE3, sequences).items()}
    for label, values in list(mine.items()) + list(paper.items()):
        lines.append(f"| {label} | " + " | ".join(cell(values, s) for s in sequences) + " |")
    return "\n".join(lines + ["", "Paper: KITTI odometry sequences 09 and 10.", ""])


def format_table4(ours: Mapping[str, Mapping[str, Mapping[str, float]]],
                  sequences: Sequence[str] = ("09", "10")) -> str:
    """Table 4 (KITTI odometry t_err %, r_err °/100 m per sequence) as Markdown."""
    columns = [(f"Seq {s} {name}", f"{s}/odometry.{key}", "2") for s in sequences
               for name, key in (("t_err (%)", "t_err"), ("r_err (°/100 m)", "r_err"))]
    return _table("Table 4: KITTI odometry errors over 100-800 m segments", columns,
                  _by_sequence(ours, sequences), _by_sequence(PAPER_TABLE4, sequences),
                  "Paper: KITTI odometry sequences 09 and 10.")


def format_table5(ours: Mapping[str, Mapping[str, float]]) -> str:
    """Table 5 (motion segmentation) as Markdown: Pixel Acc., Mean Acc., Mean IoU, f.w. IoU."""
    columns = [("Pixel Acc.", "mask.pixel_acc", "2"), ("Mean Acc.", "mask.mean_acc", "2"),
               ("Mean IoU", "mask.mean_iou", "2"), ("f.w. IoU", "mask.fw_iou", "2")]
    return _table("Table 5: motion segmentation", columns, ours, PAPER_TABLE5,
                  "Paper: KITTI 2015 training set (200 images), GT = obj_map > 0.")
