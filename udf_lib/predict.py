"""Predictions on your own frames: two images, two stereo pairs, or a folder of video frames.

``udf predict`` on anything a user has (:func:`frame_pairs` finds the work):

* two images ``IMG1 IMG2``: optical flow ``F12``;
* with ``--right R1 R2``: two stereo pairs, giving flow, left disparity, and with a camera
  (:func:`camera_for`) depth, the motion mask and the rigid alignment; the pose ``T12``;
* one image with ``--right R1``: one stereo pair, giving disparity (and depth with a camera);
* a folder of consecutive frames (sorted by name), optionally ``--right FOLDER`` with the same
  file names: every consecutive pair, and the chained trajectory. A KITTI raw drive folder
  (``image_02/data``, ``image_03/data``) or odometry sequence (``image_2``, ``image_3``) is
  recognised as such; its ``velodyne_points``/``oxts`` folders are ignored.

Images may be PNG or JPEG, 8-bit colour (or grey), of any size: each is resized to the network's
input size (:attr:`~udf_lib.evaluate.predictors.Predictor.size`) and every prediction back to the
image's own size (:mod:`udf_lib.evaluate.resize`), so the numbers are in pixels of the images
given. Every input is read and checked before anything is written, and everything is written
into a fresh folder beside ``OUT`` that is renamed into place at the end: a bad input, an error
or an interruption leaves no half-written output.

Written per pair, named after the first frame (``NAME``)::

    OUT/flow/NAME.png         KITTI flow PNG (16-bit, u, v, valid), pixels of the image
    OUT/flow_color/NAME.png   the flow on the Middlebury colour wheel (viz.flow_to_color)
    OUT/disp_0/NAME.png       stereo: KITTI disparity PNG (uint16, d * 256) of the left image
    OUT/disp_color/NAME.png   stereo: the disparity map (viz.disparity_to_color)
    OUT/depth/NAME.png        stereo + camera: KITTI depth PNG (uint16, metres * 256, 0 = none)
    OUT/depth_color/NAME.png  stereo + camera: inverse depth, 2-80 m (viz.depth_to_color)
    OUT/mask/NAME.png         stereo + camera + MotionNet: uint8, 255 = moving
    OUT/poses.txt             stereo + MotionNet: KITTI poses (camera-to-world, frame 0 = I)
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import cv2
import numpy as np
import torch
from tqdm.auto import tqdm

from .data.datasets import resize_image
from .data.kitti import (
    StereoCalib,
    read_calib_cam_to_cam,
    read_odometry_calib,
    write_disparity_png,
    write_flow_png,
    write_odometry_poses,
)
from .evaluate.predictors import ModelPredictor, OpenCVPredictor, Predictor
from .evaluate.resize import disparity_to_original, flow_to_original, mask_to_original
from .fileio import atomic_write_bytes
from .geometry import disparity_to_depth
from .metrics import chain_relative_poses
from .viz import depth_to_color, disparity_to_color, flow_to_color

__all__ = ["IMAGE_SUFFIXES", "OUTPUT_ENTRIES", "PredictInputError", "FramePair", "Summary",
           "frame_pairs", "read_frame", "check_frames", "camera_for", "restrict_predictor",
           "pair_batch", "predict_frames"]

PathLike = Union[str, os.PathLike]
#: File name endings read as images (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: What :func:`predict_frames` writes under ``OUT`` (and what ``overwrite`` replaces).
OUTPUT_ENTRIES = ("flow", "flow_color", "disp_0", "disp_color", "depth", "depth_color", "mask",
                  "poses.txt")
#: Depth written to ``depth/`` is capped here (uint16 / 256 reaches 255.99 m).
MAX_DEPTH_PNG = 255.0
#: PNG level of the written files: OpenCV's fast default (level 9, as the shipped data use,
#: took 3.6 s for one 1242x375 flow PNG in a one-off measurement here, level 1 0.1-0.2 s; the
#: pixels are the same).
PNG_COMPRESSION = 1


class PredictInputError(ValueError):
    """An input of ``udf predict`` that cannot be used; the message names the file and why."""


@dataclass(frozen=True)
class FramePair:
    """One prediction: frames 1 and 2 of the left camera, and of the right one for stereo.

    Attributes:
        name: output file stem (the first left frame's stem).
        left1, left2: image paths (``left2`` None: one stereo pair, no motion).
        right1, right2: image paths, or None (flow only).
    """

    name: str
    left1: Path
    left2: Path | None
    right1: Path | None = None
    right2: Path | None = None

    @property
    def stereo(self) -> bool:
        """True when the right images are given."""
        return self.right1 is not None

    @property
    def motion(self) -> bool:
        """True when there is a second frame (flow and pose)."""
        return self.left2 is not None


@dataclass
class Summary:
    """What :func:`predict_frames` did: ``pairs`` written, the ``outputs`` (folder names),
    ``seconds`` of wall time (reading, networks, writing), the image ``size`` ``(W, H)``."""

    pairs: int
    outputs: list[str]
    seconds: float
    size: tuple[int, int]
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# finding the frames


def _images_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def _kitti_subfolders(folder: Path) -> tuple[Path, Path | None] | None:
    """(left, right) image folders of a KITTI raw drive or odometry sequence folder, or None."""
    for left, right in (("image_02/data", "image_03/data"), ("image_2", "image_3")):
        if (folder / left).is_dir():
            return folder / left, (folder / right if (folder / right).is_dir() else None)
    return None


def _right_partners(left: Sequence[Path], right_folder: Path) -> list[Path]:
    out = []
    for path in left:
        partner = right_folder / path.name
        if not partner.is_file():
            raise PredictInputError(f"{partner}: missing right image for {path} (the right "
                                    f"folder needs the same file names as the left)")
        out.append(partner)
    return out


def frame_pairs(inputs: Sequence[PathLike], right: Sequence[PathLike] | None = None
                ) -> list[FramePair]:
    """The pairs to predict for ``udf predict INPUTS [--right RIGHT]``.

    Args:
        inputs: two image files (frames 1 and 2), one image (with one right image: a single
            stereo pair), or one folder of consecutive frames (images sorted by name; a KITTI
            raw drive or odometry sequence folder is read from its ``image_02/data`` or
            ``image_2`` subfolder).
        right: the right images: one file per left file, or a folder (same file names) for a
            folder; None: flow only (a KITTI folder's ``image_03/data`` / ``image_3`` is used
            when present).

    Raises:
        PredictInputError: a missing file or folder, a folder with fewer than two images, a
            right image missing for a left one, or a mix of files and folders.
    """
    paths = [Path(p) for p in inputs]
    rights = None if right is None else [Path(p) for p in right]
    for p in paths + (rights or []):
        if not p.exists():
            raise PredictInputError(f"{p}: no such file or folder")
    if len(paths) == 1 and paths[0].is_dir():
        folder = paths[0]
        kitti = _kitti_subfolders(folder)
        left_folder, auto_right = kitti if kitti is not None else (folder, None)
        left = _images_in(left_folder)
        if len(left) < 2:
            raise PredictInputError(f"{left_folder}: {len(left)} image(s) "
                                    f"({'/'.join(IMAGE_SUFFIXES)}); a folder of frames needs two "
                                    f"or more")
        if rights is not None and (len(rights) != 1 or not rights[0].is_dir()):
            raise PredictInputError(f"{rights[0]}: with a folder of left frames, --right must be "
                                    f"one folder of right frames")
        right_folder = rights[0] if rights is not None else auto_right
        partners = _right_partners(left, right_folder) if right_folder is not None else None
        return [FramePair(a.stem, a, b,
                          partners[i] if partners else None,
                          partners[i + 1] if partners else None)
                for i, (a, b) in enumerate(zip(left, left[1:]))]
    if len(paths) == 1 and paths[0].is_file():
        if rights is None or len(rights) != 1 or not rights[0].is_file():
            raise PredictInputError(f"{paths[0]}: one image needs its right image (--right R1) "
                                    f"for disparity, or a second frame for flow")
        return [FramePair(paths[0].stem, paths[0], None, rights[0])]
    if len(paths) != 2 or not all(p.is_file() for p in paths):
        raise PredictInputError("give two images (frame 1, frame 2) or one folder of frames, got "
                                + ", ".join(str(p) for p in paths))
    if rights is not None and (len(rights) != 2 or not all(p.is_file() for p in rights)):
        raise PredictInputError("--right needs two images (the right frames 1 and 2), got "
                                + ", ".join(str(p) for p in rights))
    r1, r2 = rights if rights is not None else (None, None)
    return [FramePair(paths[0].stem, paths[0], paths[1], r1, r2)]


# --------------------------------------------------------------------------------------------
# reading and checking


def read_frame(path: PathLike) -> np.ndarray:
    """An 8-bit PNG or JPEG as ``(H, W, 3)`` uint8 RGB (grey replicated, alpha dropped).

    Raises:
        PredictInputError: no such file, not a readable image (corrupt, truncated, another
            format), or not 8 bits per channel (e.g. a KITTI flow or disparity PNG).
    """
    path = Path(path)
    if not path.is_file():
        raise PredictInputError(f"{path}: no such file")
    raw = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise PredictInputError(f"{path}: not a readable PNG or JPEG image (corrupt, truncated "
                                f"or another format)")
    if raw.dtype != np.uint8:
        bits = raw.dtype.itemsize * 8
        raise PredictInputError(f"{path}: a {bits}-bit image; udf predict needs 8-bit camera "
                                f"images (KITTI's flow and disparity ground truth are 16-bit "
                                f"PNGs)")
    if raw.ndim == 2:
        return np.ascontiguousarray(np.repeat(raw[:, :, None], 3, axis=2))
    if raw.shape[2] not in (3, 4):
        raise PredictInputError(f"{path}: {raw.shape[2]} channels; expected colour or grey")
    return np.ascontiguousarray(raw[:, :, 2::-1])


def _frame_size(path: Path, cache: dict[Path, tuple[int, int]]) -> tuple[int, int]:
    if path not in cache:
        rgb = read_frame(path)
        cache[path] = (rgb.shape[1], rgb.shape[0])
    return cache[path]


def check_frames(pairs: Sequence[FramePair], progress: bool = True) -> tuple[int, int]:
    """Read every image of ``pairs`` once (so that a corrupt file stops the run before anything
    is written) and check that all have one size.

    Returns:
        The common image size ``(W, H)``.

    Raises:
        PredictInputError: an unreadable image (:func:`read_frame`), or images of different
            sizes (both named).
    """
    sizes: dict[Path, tuple[int, int]] = {}
    first: Path | None = None
    files = list(dict.fromkeys(p for pair in pairs for p in (pair.left1, pair.right1,
                                                             pair.left2, pair.right2)
                               if p is not None))
    for path in tqdm(files, desc="checking images", unit="image", disable=not progress):
        size = _frame_size(path, sizes)
        if first is None:
            first = path
        elif size != sizes[first]:
            w0, h0 = sizes[first]
            raise PredictInputError(f"{path}: {size[0]}x{size[1]}, but {first} is {w0}x{h0}; "
                                    f"all images of one run must have one size")
    assert first is not None
    return sizes[first]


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
        raise PredictInputError(f"{path}: a calibration of {w}x{h} images (S_rect_02), but the "
                                f"images are {size[0]}x{size[1]}; give the focal length of "
                                f"these images with --fx and --baseline instead")


def camera_for(size: tuple[int, int], calib: PathLike | None = None, fx: float | None = None,
               baseline: float | None = None) -> StereoCalib | None:
    """The stereo camera of images of ``size = (W, H)``, or None when none is given.

    Args:
        size: the images' size ``(W, H)``.
        calib: a KITTI calibration file: raw / KITTI 2015 ``calib_cam_to_cam.txt``
            (``P_rect_02``, ``P_rect_03``; its ``S_rect_02`` must be ``size``) or odometry /
            KITTI 2012 ``calib.txt`` (``P2``, ``P3``), at the images' resolution.
        fx: focal length in pixels of these images (instead of ``calib``; ``fy = fx``, the
            principal point at the image centre ``((W - 1) / 2, (H - 1) / 2)``).
        baseline: the stereo baseline in metres (with ``fx``).

    Raises:
        PredictInputError: both or half of ``fx`` / ``baseline``, non-positive values, a
            calibration file that is missing, has neither key set, lacks a key (named) or is for
            images of another size.
    """
    if calib is not None and (fx is not None or baseline is not None):
        raise PredictInputError("give --calib or --fx with --baseline, not both")
    if calib is None and fx is None and baseline is None:
        return None
    if calib is None:
        if fx is None or baseline is None:
            raise PredictInputError("--fx and --baseline go together (focal length in pixels of "
                                    "the images, baseline in metres)")
        if not (fx > 0 and baseline > 0 and np.isfinite(fx) and np.isfinite(baseline)):
            raise PredictInputError(f"--fx and --baseline must be positive, got fx={fx}, "
                                    f"baseline={baseline}")
        w, h = size
        P2 = np.array([[fx, 0.0, (w - 1) / 2, 0.0], [0.0, fx, (h - 1) / 2, 0.0],
                       [0.0, 0.0, 1.0, 0.0]])
        P3 = P2.copy()
        P3[0, 3] = -fx * baseline
        return StereoCalib.from_projections(P2, P3)
    path = Path(calib)
    if not path.is_file():
        raise PredictInputError(f"{path}: no such calibration file")
    entries = _calib_entries(path)
    keys = set(entries)
    try:
        if keys & {"P_rect_02", "P_rect_03"}:
            _check_calib_size(path, entries, size)
            camera = read_calib_cam_to_cam(path)
        elif keys & {"P2", "P3"}:
            camera = read_odometry_calib(path)
        else:
            raise PredictInputError(f"{path}: not a KITTI calibration file (no P_rect_02/"
                                    f"P_rect_03 as in calib_cam_to_cam.txt, no P2/P3 as in "
                                    f"calib.txt)")
    except (ValueError, OSError) as e:      # KittiFormatError: missing key, bad numbers
        raise PredictInputError(str(e)) from None
    if not (camera.fx > 0 and camera.baseline > 0):
        raise PredictInputError(f"{path}: fx = {camera.fx} px and baseline = {camera.baseline} m "
                                f"must be positive")
    return camera


def restrict_predictor(predictor: Predictor, stereo: bool, camera: bool, motion: bool = True
                       ) -> Predictor:
    """``predictor`` limited to what the inputs allow: flow only without right images,
    disparity only without a second frame (``motion=False``); no rows that need the camera
    (depth, rigid alignment, motion mask) without calibration.

    Raises:
        PredictInputError: a predictor that cannot run on plain images (ground truth, zero,
            files), or one that predicts nothing from these inputs.
    """
    if isinstance(predictor, ModelPredictor):
        flow_net = predictor.flow_net if motion else None
        disp_net = predictor.disp_net if stereo else None
        pose_net = predictor.pose_net if stereo and motion else None
        if flow_net is None and disp_net is None:
            missing = "no right images (--right)" if not stereo else "one frame only"
            raise PredictInputError(f"{predictor.name} predicts nothing from these images "
                                    f"({missing}; its networks: "
                                    f"{', '.join(sorted(predictor.outputs[''])) or 'none'})")
        return ModelPredictor(flow_net, disp_net, pose_net,
                              align=predictor.align and stereo and camera and motion,
                              delta=predictor.delta,
                              selection=predictor.selection, size=predictor.size,
                              device=predictor.device, name=predictor.name,
                              rigid=camera)
    if isinstance(predictor, OpenCVPredictor):
        flow_method = predictor.flow_method if motion else None
        stereo_method = predictor.stereo_method if stereo else None
        if flow_method is None and stereo_method is None:
            raise PredictInputError(f"{predictor.name} predicts nothing from these images (flow "
                                    f"needs two frames, disparity the right images)")
        return OpenCVPredictor(flow_method, stereo_method, predictor.num_disparities,
                               predictor.size)
    raise PredictInputError(f"{predictor.name}: udf predict on images needs a checkpoint "
                            f"(--checkpoint) or an OpenCV method (--method dis_medium+sgbm ...)")


# --------------------------------------------------------------------------------------------
# predicting and writing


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


def _write_png8(path: Path, array: np.ndarray) -> None:
    """A PNG at :data:`PNG_COMPRESSION` (``array``: BGR / grey, 8 or 16 bit)."""
    ok, buf = cv2.imencode(".png", array, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode the PNG")
    atomic_write_bytes(path, buf.tobytes())


def _write_depth_png(path: Path, depth: np.ndarray) -> None:
    """KITTI depth-benchmark PNG: uint16, ``metres * 256``, 0 = no depth."""
    ok = np.isfinite(depth) & (depth > 0)
    value = np.where(ok, np.round(np.clip(depth, 0.0, MAX_DEPTH_PNG) * 256.0), 0)
    _write_png8(path, value.astype(np.uint16))


def _write_pair(stage: Path, name: str, rows: dict, camera: StereoCalib | None,
                size: tuple[int, int]) -> None:
    """Write one pair's main-row predictions at the image size ``(W, H)``."""
    main = rows[""]
    png = f"{name}.png"
    if main.flow is not None:
        flow = flow_to_original(main.flow[0].detach().cpu().permute(1, 2, 0).numpy(), size)
        write_flow_png(stage / "flow" / png, flow, compression=PNG_COMPRESSION)
        _write_png8(stage / "flow_color" / png, flow_to_color(flow)[:, :, ::-1])
    if main.disp is not None:
        disp = np.maximum(disparity_to_original(main.disp[0, 0].detach().cpu().numpy(), size), 0)
        write_disparity_png(stage / "disp_0" / png, disp, compression=PNG_COMPRESSION)
        _write_png8(stage / "disp_color" / png, disparity_to_color(disp)[:, :, ::-1])
        if camera is not None:
            depth = disparity_to_depth(torch.from_numpy(disp)[None, None], camera.fx,
                                       camera.baseline)[0, 0].numpy()
            _write_depth_png(stage / "depth" / png, np.where(disp > 0, depth, 0.0))
            colour = depth_to_color(depth, invalid=disp <= 0)
            _write_png8(stage / "depth_color" / png, colour[:, :, ::-1])
    if main.mask is not None:
        mask = mask_to_original(main.mask[0, 0].detach().cpu().numpy(), size)
        _write_png8(stage / "mask" / png, np.where(mask, 255, 0).astype(np.uint8))


def _install(stage: Path, out: Path) -> None:
    """Move the finished ``stage`` folder to ``out``, or its entries into an existing ``out``
    (an empty one, or with ``overwrite`` one whose :data:`OUTPUT_ENTRIES` are replaced)."""
    if not out.exists():
        os.replace(stage, out)
        return
    for entry in OUTPUT_ENTRIES:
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
        raise PredictInputError(f"{out}: output folder is not empty; choose a new folder or "
                                f"empty it")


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
        poses = []
        for pair in tqdm(pairs, desc="predict", unit="pair", disable=not progress):
            rows = predictor.predict(pair_batch(pair, camera, predictor.size, size))
            _write_pair(stage, pair.name, rows, camera, size)
            if rows[""].T12 is not None:
                poses.append(rows[""].T12[0].detach().cpu().double().numpy())
        if poses:
            write_odometry_poses(stage / "poses.txt", chain_relative_poses(np.stack(poses)))
        outputs = sorted(p.name for p in stage.iterdir())
        os.chmod(stage, 0o755)
        _install(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    notes = []
    if stereo and camera is None:
        notes.append("no depth, mask or rigid alignment: they need the camera; pass --calib "
                     "FILE (calib_cam_to_cam.txt with P_rect_02/P_rect_03, or calib.txt with "
                     "P2/P3) or --fx PIXELS --baseline METRES")
    if not stereo:
        notes.append("flow only: give the right images (--right) for disparity, depth and pose")
    if not motion:
        notes.append("one stereo pair: no flow or pose (they need a second frame)")
    return Summary(len(pairs), outputs, time.perf_counter() - start, size, notes)
