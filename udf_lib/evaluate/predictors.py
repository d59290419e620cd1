"""Predictors: what turns a dataset batch into one :class:`Prediction` per row of the tables.

A :class:`Predictor` reads a collated batch (``L1, R1, L2, R2`` at network size, ``K``,
``baseline``) and returns ``{row: Prediction}``; the rows are the main row ``""``,
``"rigid_ego"`` (the paper's "Ego-motion" row) and ``"rigid_align"`` ("Ego+align").

Implementations: :class:`ModelPredictor` (the three networks, optional rigid alignment),
:class:`OpenCVPredictor` (DIS / Farneback flow, SGBM / BM stereo), :class:`GroundTruthPredictor`
(ground truth as the prediction: zero errors) and :class:`ZeroPredictor` (a reference row).
Predictions read from files are :class:`udf_lib.evaluate.files.FilePredictor`.
"""
from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Union

import numpy as np
import torch
from torch import Tensor, nn

from ..alignment import SELECTIONS, Selection, check_iterations
from ..baselines import (FLOW_METHODS, STEREO_METHODS, opencv_disparity, opencv_flow,
                         search_range)
from ..checkpoints import find_checkpoint, load_checkpoint, networks_from_checkpoint
from ..data.datasets import PAPER_SIZE
from ..motion_mask import PAPER_DELTA
from ..pipeline import Figure2Plan, run_figure2

__all__ = ["AUTO", "MAIN_ROW", "ROW_LABELS", "QUANTITIES", "Prediction", "Predictor",
           "ModelPredictor", "OpenCVPredictor", "GroundTruthPredictor", "ZeroPredictor",
           "PredictorNetworks", "fill_invalid_disparity", "stack_arrays", "networks_predictor",
           "load_predictor", "make_predictor", "check_input_size"]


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

    def predict_poses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """``{row: T12}``, each ``(B, 4, 4)`` (metres), of every row that predicts a pose for
        ``batch``: what odometry reads (:func:`~udf_lib.evaluate.scoring.predict_trajectories`).
        Here the poses of :meth:`predict`; a predictor may compute less to give the same."""
        return {row: p.T12 for row, p in self.predict(batch).items() if p.T12 is not None}

    def check_data(self, dataset: Any) -> None:
        """Refuse an evaluation ``dataset`` this predictor cannot be scored on, before any
        work: none here; :class:`FilePredictor` refuses one that its files were not made
        for."""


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
        selection: the alignment's region rule (:data:`~udf_lib.alignment.SELECTIONS`).
        iterations: how many times the alignment chooses its region and transform (1: the
            paper; see :func:`~udf_lib.alignment.refine_pose`).
        size: input size ``(W, H)`` (paper: 832 x 256).
        device: where the networks run (default: their parameters' device).
        name: the label in tables.
        rigid: compute the rows that need the camera (``rigid_ego``, ``rigid_align`` and the
            mask: they read ``K`` and ``baseline`` of the batch); False predicts only the main
            row's flow, disparity and MotionNet pose, for images without calibration.
        variational: refine the networks' finest flows and left disparities by the
            variational energy before the depths, the alignment and the mask
            (:mod:`udf_lib.variational`; an option beyond the paper).

    Its ``networks`` (:class:`PredictorNetworks`) are what it runs Figure 2 with
    (:func:`udf_lib.pipeline.run_figure2`).

    A batch needs ``L1``; ``L2`` only with ``flow_net`` or ``pose_net``, ``R1`` / ``R2`` only
    with ``disp_net``, and ``K`` / ``baseline`` only for the rows that need the camera.
    """

    def __init__(self, flow_net: nn.Module | None = None, disp_net: nn.Module | None = None,
                 pose_net: nn.Module | None = None, align: bool = False,
                 delta: float = PAPER_DELTA, selection: Selection = "paper",
                 size: Size | None = PAPER_SIZE, device: torch.device | str | None = None,
                 name: str = "udf", rigid: bool = True, iterations: int = 1,
                 variational: bool = False) -> None:
        if flow_net is None and disp_net is None and pose_net is None:
            raise ValueError("ModelPredictor needs at least one of flow_net, disp_net, pose_net")
        if align and (flow_net is None or disp_net is None or pose_net is None or not rigid):
            raise ValueError("align=True needs flow_net, disp_net and pose_net (the rigid "
                             "alignment uses flow, both depths and the MotionNet pose) and "
                             "rigid=True")
        self.flow_net, self.disp_net, self.pose_net = (_as_eval(flow_net), _as_eval(disp_net),
                                                       _as_eval(pose_net))
        self.networks = PredictorNetworks(self.flow_net, self.disp_net, self.pose_net)
        if selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
        self.align, self.delta, self.selection = align, float(delta), selection
        check_iterations(iterations)
        self.iterations = iterations
        self.size, self.name, self.rigid = size, name, rigid
        self.variational = bool(variational)
        if device is None:
            params = [p for n in (flow_net, disp_net, pose_net) if n is not None
                      for p in n.parameters()]
            device = params[0].device if params else torch.device("cpu")
        self.device = torch.device(device)
        main = {q for q, net in (("flow", flow_net), ("disp", disp_net), ("T12", pose_net))
                if net is not None}
        outputs: dict[str, frozenset[str]] = {}
        if flow_net is not None and disp_net is not None and pose_net is not None and rigid:
            main.add("mask")
        outputs[MAIN_ROW] = frozenset(main)
        if disp_net is not None and pose_net is not None and rigid:
            outputs["rigid_ego"] = frozenset({"flow", "T12"})
        if align:
            outputs["rigid_align"] = frozenset({"flow", "T12", "region"})
        self.outputs = outputs

    def _plan(self, batch: Mapping[str, Any]) -> Figure2Plan:
        """What this predictor computes of Figure 2 for ``batch``: every network it has, both
        flows and the camera rows only with all three networks and a camera."""
        full = (self.flow_net is not None and self.disp_net is not None
                and self.pose_net is not None and self.rigid)
        flows = "both" if full else "forward" if self.flow_net is not None else "none"
        return Figure2Plan(flows=flows, disparities="left" if self.disp_net is not None
                           else "none", depth2=self.align, pose=self.pose_net is not None,
                           align=self.align, selection=self.selection,
                           iterations=self.iterations, variational=self.variational)

    @torch.no_grad()
    def predict(self, batch: Mapping[str, Any]) -> dict[str, Prediction]:
        """The rows of :class:`ModelPredictor` from :func:`udf_lib.pipeline.run_figure2`."""
        keys = ("L1", "R1", "L2", "R2", "K", "baseline") if self.rigid else ("L1", "R1", "L2",
                                                                            "R2")
        inputs = {k: batch[k].to(self.device) for k in keys if k in batch}
        out = run_figure2(self.networks, inputs,
                          self._plan(batch))
        main = Prediction(flow=out.flow12[0] if out.flow12 is not None else None,
                          disp=out.disp1[0] if out.disp1 is not None else None, T12=out.T12)
        rows = {MAIN_ROW: main}
        if out.depth1 is None or out.T12 is None or not self.rigid:
            return rows
        rows["rigid_ego"] = Prediction(flow=out.rigid_flow(), T12=out.T12)
        if out.flow12 is None:
            return rows
        if self.align:
            rows["rigid_align"] = Prediction(flow=out.rigid_flow(refined=True),
                                             T12=out.T12_refined, region=out.region)
            main.T12 = out.T12_refined
        main.mask = out.motion_mask(self.delta)
        return rows

    @torch.no_grad()
    def predict_poses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """The poses of :meth:`predict`, computing only what they need. Without ``align`` every
        pose is MotionNet's ``T12`` from ``(L1, L2)`` (the main row, and ``rigid_ego`` where
        :meth:`predict` has it): only MotionNet runs. With ``align`` the refined pose needs
        all of Figure 2: :meth:`predict`."""
        if self.align or self.pose_net is None:
            return super().predict_poses(batch)
        inputs = {k: batch[k].to(self.device) for k in ("L1", "L2")}
        plan = Figure2Plan(flows="none", disparities="none", pose=True)
        T12 = run_figure2(self.networks, inputs, plan).T12
        rows = [MAIN_ROW] + (["rigid_ego"] if "rigid_ego" in self.outputs else [])
        return {row: T12 for row in rows}


@dataclass(frozen=True)
class PredictorNetworks:
    """A predictor's networks as :func:`udf_lib.pipeline.run_figure2` takes them (None: not
    there)."""

    flow: nn.Module | None
    disp: nn.Module | None
    pose: nn.Module | None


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
        num_disparities: stereo search range in pixels; None:
            :func:`~udf_lib.baselines.search_range` of the image width.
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
            nd = self.num_disparities or search_range(w)
            disps = [fill_invalid_disparity(opencv_disparity(
                _to_hwc_image(batch["L1"][i]), _to_hwc_image(batch["R1"][i]), self.stereo_method,
                num_disparities=nd)) for i in range(n)]
            pred.disp = torch.from_numpy(np.stack(disps))[:, None]
        return {MAIN_ROW: pred}


def stack_arrays(arrays: Sequence[np.ndarray | None], what: str) -> Tensor | None:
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
            pred.flow = stack_arrays(batch["flow_occ"], "flow_occ").permute(0, 3, 1, 2)
            pred.disp = stack_arrays(batch["disp_occ"], "disp_occ")[:, None]
            obj = batch.get("obj_map")
            if obj is not None and all(o is not None for o in obj):
                pred.mask = (stack_arrays(obj, "obj_map") > 0).float()[:, None]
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


def check_input_size(predictor: Predictor, size: Size) -> str | None:
    """Whether a :class:`ModelPredictor` can run at the input ``size = (W, H)``, before its
    :attr:`~Predictor.size` (the training size of a checkpoint's predictor) is replaced.

    Returns:
        A one-line warning where ``size`` is not the predictor's own size (its networks learnt
        flows and disparities at that scale); None where it is, or for another predictor.

    Raises:
        ValueError: a side below the networks' coarsest stride (each network resizes its input
            to a multiple of it, so a smaller image is stretched and the coarsest pyramid
            level holds less than a pixel of it).
    """
    if not isinstance(predictor, ModelPredictor):
        return None
    from ..models.motion_net import INPUT_MULTIPLE

    strides = [net.config.multiple for net in (predictor.flow_net, predictor.disp_net)
               if net is not None] + ([INPUT_MULTIPLE] if predictor.pose_net is not None else [])
    least = max(strides)
    w, h = size
    if min(w, h) < least:
        raise ValueError(f"{w}x{h}: {predictor.name} needs at least {least}x{least} (its "
                         f"networks' coarsest stride); its training size is "
                         f"{_size_text(predictor.size)}")
    if predictor.size is not None and tuple(size) != tuple(predictor.size):
        return (f"{predictor.name} was trained at {_size_text(predictor.size)}, not {w}x{h}: "
                f"its flows and disparities are learnt at that scale, expect worse numbers")
    return None


def _size_text(size: Size | None) -> str:
    return "the images' own size" if size is None else f"{size[0]}x{size[1]}"


def networks_predictor(nets: Any, trained: Collection[str], config: Any, *, align: bool = True,
                       rigid: bool = True, device: torch.device | str | None = None,
                       name: str = "udf", iterations: int | None = None,
                       selection: Selection | None = None,
                       variational: bool = False) -> ModelPredictor:
    """The :class:`ModelPredictor` of a training config's networks: the one factory of
    evaluation (:func:`load_predictor`) and validation (:func:`udf_lib.train.validation.validate`).

    Networks that flow only (``trained == {"flow"}``, stage 1) predict flow alone; otherwise all
    three, with the rigid alignment where ``align`` and ``rigid``. The motion threshold, the
    alignment's region rule and rounds and the input size are the config's (``iterations`` and
    ``selection`` replace the last two where given). ``variational`` refines the networks'
    flow and disparities before the rest (:mod:`udf_lib.variational`, beyond the paper), and
    ``name`` then ends in ``" + variational"``.

    Args:
        nets: ``flow``, ``disp``, ``pose`` networks (:class:`udf_lib.models.Networks`).
        trained: the names of the networks trained so far.
        config: the run's :class:`udf_lib.train_config.TrainConfig`.
    """
    if variational:
        name = f"{name} + variational"
    if set(trained) == {"flow"}:
        return ModelPredictor(flow_net=nets.flow, size=config.data.size,
                              delta=config.loss.delta, device=device, name=name,
                              variational=variational)
    return ModelPredictor(nets.flow, nets.disp, nets.pose, align=align and rigid,
                          delta=config.loss.delta,
                          selection=config.alignment.selection if selection is None
                          else selection, size=config.data.size, device=device, name=name,
                          rigid=rigid, iterations=config.alignment.iterations
                          if iterations is None else iterations, variational=variational)


def load_predictor(checkpoint: PathLike, align: bool = True,
                   device: torch.device | str | None = None, rigid: bool = True,
                   iterations: int | None = None,
                   selection: Selection | None = None,
                   variational: bool = False) -> ModelPredictor:
    """A :class:`ModelPredictor` from a training checkpoint (a run folder or a file).

    The networks are built from the checkpoint's config and loaded with
    ``torch.load(weights_only=True)`` (:func:`udf_lib.checkpoints.load_checkpoint`). A run folder
    gives its most advanced stage's ``best.pt`` (:func:`udf_lib.checkpoints.find_checkpoint`). A
    stage-1 checkpoint predicts flow only (its disparity and pose networks are untrained); later
    stages give all three networks, with the rigid alignment when ``align`` (and ``rigid``: see
    :class:`ModelPredictor`; ``rigid=False`` for images without calibration). The predictor is
    :func:`networks_predictor` of the checkpoint's config (``iterations`` and ``selection``
    replace its alignment settings for this evaluation; ``None``: the checkpoint's).

    Raises:
        FileNotFoundError: no checkpoint at ``checkpoint``.
        ValueError: an unknown ``selection`` or ``iterations`` below 1.
        udf_lib.checkpoints.CheckpointError: a truncated, foreign or unsafe checkpoint file.
    """
    path = Path(checkpoint)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such checkpoint file or run folder")
    ckpt = load_checkpoint(find_checkpoint(path))
    nets, config = networks_from_checkpoint(ckpt)
    if device is not None:
        nets.to(device)
    return networks_predictor(nets, ckpt["trained"], config, align=align, rigid=rigid,
                              name=f"udf {config.name} stage {ckpt['stage']}",
                              iterations=iterations, selection=selection,
                              variational=variational)


def make_predictor(method: str) -> Predictor:
    """A predictor by name, as the CLI's ``--method`` takes it.

    * ``gt``: :class:`GroundTruthPredictor`; ``zero``: :class:`ZeroPredictor`;
    * ``opencv``: DIS medium + SGBM (the baseline pair of the tables);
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
