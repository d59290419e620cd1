"""Predicting and writing (:mod:`udf_lib.predict`): :func:`pair_batch` builds a predictor's
batch for one pair, :func:`predict_frames` predicts every pair and writes the results into a
fresh folder that is renamed into place at the end (the file list is in the package docstring).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..data.datasets import resize_image
from ..data.kitti import (StereoCalib, read_flow_png, write_disparity_png, write_flow_png,
                          write_odometry_poses)
from ..evaluate.predictors import Predictor
from ..evaluate.resize import disparity_to_original, flow_to_original, mask_to_original
from ..fileio import write_png
from ..geometry import disparity_to_depth
from ..metrics import chain_relative_poses
from ..viz import depth_to_color, disparity_to_color, flow_scale, flow_to_color, flow_wheel
from .camera import restrict_predictor
from .frames import FramePair, PathLike, PredictInputError, check_frames, read_frame

__all__ = ["OUTPUT_ENTRIES", "Summary", "pair_batch", "predict_frames", "install_folder"]

#: What :func:`predict_frames` writes under ``OUT`` (and what ``overwrite`` replaces).
OUTPUT_ENTRIES = ("flow", "flow_color", "flow_legend.png", "disp_0", "disp_color", "depth",
                  "depth_color", "mask", "poses.txt")
#: every how many pixels of a flow its length enters the folder's one colour scale
SCALE_STRIDE = 17
#: Depth written to ``depth/`` is capped here (uint16 / 256 reaches 255.99 m).
MAX_DEPTH_PNG = 255.0
#: PNG level of the written files: OpenCV's fast default (level 9, as the shipped data use,
#: took 3.6 s for one 1242x375 flow PNG in a one-off measurement here, level 1 0.1-0.2 s; the
#: pixels are the same).
PNG_COMPRESSION = 1


@dataclass
class Summary:
    """What :func:`predict_frames` did: ``pairs`` written, the ``outputs`` (folder names),
    ``seconds`` of wall time (reading, networks, writing), the image ``size`` ``(W, H)``."""

    pairs: int
    outputs: list[str]
    seconds: float
    size: tuple[int, int]
    notes: list[str] = field(default_factory=list)


def _tensor(rgb: np.ndarray, size: tuple[int, int] | None) -> torch.Tensor:
    """``(H0, W0, 3)`` uint8 -> ``(1, 3, H, W)`` float32 in [0, 1] at ``size``."""
    image = resize_image(rgb.astype(np.float32) / np.float32(255.0), size)
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None]


def pair_batch(pair: FramePair, camera: StereoCalib | None, size: tuple[int, int] | None,
               original: tuple[int, int]) -> dict[str, torch.Tensor]:
    """The batch a :class:`~udf_lib.evaluate.predictors.Predictor` takes for one pair.

    Args:
        pair: the frames (:func:`frame_pairs`).
        camera: the stereo camera at the images' own size (:func:`camera_for`), or None.
        size: the network's input size ``(W, H)`` (None: the images' own).
        original: the images' own size ``(W0, H0)``.

    Returns:
        ``L1`` and, where the pair has them, ``L2, R1, R2``: ``(1, 3, H, W)`` float32 RGB in
        [0, 1]; with a camera ``K`` ``(1, 3, 3)`` scaled to ``size`` and ``baseline`` ``(1,)``.
    """
    batch = {"L1": _tensor(read_frame(pair.left1), size)}
    if pair.motion:
        batch["L2"] = _tensor(read_frame(pair.left2), size)
    if pair.stereo:
        batch["R1"] = _tensor(read_frame(pair.right1), size)
    if pair.stereo and pair.motion:
        batch["R2"] = _tensor(read_frame(pair.right2), size)
    if camera is not None:
        w, h = size or original
        scale = np.diag([w / original[0], h / original[1], 1.0])
        batch["K"] = torch.from_numpy(scale @ camera.K).float()[None]
        batch["baseline"] = torch.tensor([camera.baseline], dtype=torch.float32)
    return batch


def _write_depth_png(path: Path, depth: np.ndarray) -> None:
    """KITTI depth-benchmark PNG: uint16, ``metres * 256``, 0 = no depth."""
    ok = np.isfinite(depth) & (depth > 0)
    value = np.where(ok, np.round(np.clip(depth, 0.0, MAX_DEPTH_PNG) * 256.0), 0)
    write_png(path, value.astype(np.uint16), PNG_COMPRESSION)


def _write_pair(stage: Path, name: str, rows: dict, camera: StereoCalib | None,
                size: tuple[int, int]) -> np.ndarray | None:
    """Write one pair's main-row predictions at the image size ``(W, H)`` (the flow's colour
    picture later, :func:`_write_flow_colors`); returns every :data:`SCALE_STRIDE`-th flow
    vector ``(N, 2)`` px, or None without a flow."""
    main = rows[""]
    png = f"{name}.png"
    some = None
    if main.flow is not None:
        flow = flow_to_original(main.flow[0].detach().cpu().permute(1, 2, 0).numpy(), size)
        write_flow_png(stage / "flow" / png, flow, compression=PNG_COMPRESSION)
        some = flow.reshape(-1, 2)[::SCALE_STRIDE]
    if main.disp is not None:
        disp = np.maximum(disparity_to_original(main.disp[0, 0].detach().cpu().numpy(), size), 0)
        write_disparity_png(stage / "disp_0" / png, disp, compression=PNG_COMPRESSION)
        write_png(stage / "disp_color" / png, disparity_to_color(disp)[:, :, ::-1], PNG_COMPRESSION)
        if camera is not None:
            depth = disparity_to_depth(torch.from_numpy(disp)[None, None], camera.fx,
                                       camera.baseline)[0, 0].numpy()
            _write_depth_png(stage / "depth" / png, np.where(disp > 0, depth, 0.0))
            colour = depth_to_color(depth, invalid=disp <= 0)
            write_png(stage / "depth_color" / png, colour[:, :, ::-1], PNG_COMPRESSION)
    if main.mask is not None:
        mask = mask_to_original(main.mask[0, 0].detach().cpu().numpy(), size)
        write_png(stage / "mask" / png, np.where(mask, 255, 0).astype(np.uint8), PNG_COMPRESSION)
    return some


def _write_flow_colors(stage: Path, names: Sequence[str], samples: Sequence[np.ndarray]
                       ) -> float:
    """Write ``flow_color/NAME.png`` of every written flow on one colour scale, the
    :func:`~udf_lib.viz.flow_scale` of all of them (``samples``: their vectors, ``(N, 2)``), and
    its legend ``flow_legend.png`` (the colour wheel, rim = that maximum). Returns the maximum."""
    scale = flow_scale([s[:, None, :] for s in samples])
    for name in names:
        flow, _ = read_flow_png(stage / "flow" / f"{name}.png")
        write_png(stage / "flow_color" / f"{name}.png", flow_to_color(flow, scale)[:, :, ::-1],
                  PNG_COMPRESSION)
    write_png(stage / "flow_legend.png", flow_wheel(scale, 129)[:, :, ::-1], PNG_COMPRESSION)
    return scale


def install_folder(stage: Path, out: Path) -> None:
    """Move the finished ``stage`` folder to ``out``, or its entries into an existing ``out``
    (an empty one, or with ``overwrite`` one whose entries of the same names -- and every one of
    :data:`OUTPUT_ENTRIES` -- are replaced)."""
    if not out.exists():
        os.replace(stage, out)
        return
    for entry in sorted(set(OUTPUT_ENTRIES) | {p.name for p in stage.iterdir()}):
        old = out / entry
        if old.is_dir():
            shutil.rmtree(old)
        elif old.exists():
            old.unlink()
    for entry in sorted(stage.iterdir()):
        os.replace(entry, out / entry.name)
    stage.rmdir()


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise PredictInputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise PredictInputError(f"{out}: output folder is not empty; choose a new folder, "
                                f"empty it, or pass --overwrite to replace udf predict's "
                                f"outputs in it")


def predict_frames(predictor: Predictor, pairs: Sequence[FramePair], out: PathLike,
                   camera: StereoCalib | None = None, overwrite: bool = False,
                   progress: bool = True) -> Summary:
    """Predict every pair and write the results under ``out`` (module docstring).

    ``predictor`` is first limited to what the inputs allow (:func:`restrict_predictor`). The
    pose of each pair is MotionNet's, or the refined one with calibration and alignment; the
    pair poses of a folder are chained into ``poses.txt`` (frame ``i`` to ``i + 1``).

    Args:
        predictor: a :class:`~udf_lib.evaluate.predictors.ModelPredictor` or
            :class:`~udf_lib.evaluate.predictors.OpenCVPredictor`.
        pairs: from :func:`frame_pairs`; all stereo or all not.
        out: output folder; must be new or empty unless ``overwrite``.
        camera: :func:`camera_for` (None: no depth, mask or alignment).
        overwrite: replace a previous run's outputs in ``out`` (the entries of
            :data:`OUTPUT_ENTRIES`; other files stay).
        progress: tqdm progress bars.

    Raises:
        PredictInputError: a bad input (named) -- found before anything is written.
    """
    start = time.perf_counter()
    out = Path(out)
    if not pairs:
        raise PredictInputError("no frame pairs to predict")
    _check_out(out, overwrite)
    stereo, motion = pairs[0].stereo, pairs[0].motion
    predictor = restrict_predictor(predictor, stereo, camera is not None, motion)
    size = check_frames(pairs, progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    try:
        poses, flows = [], []
        for pair in tqdm(pairs, desc="predict", unit="pair", disable=not progress):
            rows = predictor.predict(pair_batch(pair, camera, predictor.size, size))
            some = _write_pair(stage, pair.name, rows, camera, size)
            if some is not None:
                flows.append(some)
            if rows[""].T12 is not None:
                poses.append(rows[""].T12[0].detach().cpu().double().numpy())
        scale = _write_flow_colors(stage, [p.name for p in pairs], flows) if flows else None
        if poses:
            write_odometry_poses(stage / "poses.txt", chain_relative_poses(np.stack(poses)))
        outputs = sorted(p.name for p in stage.iterdir())
        os.chmod(stage, 0o755)
        install_folder(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    notes = []
    if scale is not None:
        notes.append(f"flow_color/: one colour scale for all {len(pairs)} pair(s), full colour at "
                     f"{scale:.1f} px (the 99th percentile of the flow's length; legend "
                     f"flow_legend.png)")
    if poses and not getattr(predictor, "align", False):
        why = "it needs the camera: --calib or --fx/--baseline" if camera is None else \
            "--no-align"
        notes.append(f"poses.txt: MotionNet's poses, not refined by the rigid alignment ({why})")
    if stereo and camera is None:
        notes.append("no depth, mask or rigid alignment: they need the camera; pass --calib "
                     "FILE (calib_cam_to_cam.txt with P_rect_02/P_rect_03, or calib.txt with "
                     "P2/P3) or --fx PIXELS --baseline METRES")
    if not stereo:
        notes.append("flow only: give the right images (--right) for disparity, depth and pose")
    if not motion:
        notes.append("one stereo pair: no flow or pose (they need a second frame)")
    return Summary(len(pairs), outputs, time.perf_counter() - start, size, notes)
