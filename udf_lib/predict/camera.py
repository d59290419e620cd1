"""The stereo camera of the user's images and what can be predicted from the inputs
(:mod:`udf_lib.predict`): :func:`camera_for` reads a KITTI calibration file or takes a focal
length and a baseline; :func:`restrict_predictor` limits a predictor to what the frames allow.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..data.kitti import StereoCalib, read_calib_cam_to_cam, read_odometry_calib
from ..evaluate.predictors import ModelPredictor, OpenCVPredictor, Predictor
from .frames import PathLike, PredictInputError

__all__ = ["camera_for", "restrict_predictor"]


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
                              rigid=camera, iterations=predictor.iterations)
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
