"""The stereo camera of the user's images and what can be predicted from the inputs
(:mod:`udf_lib.predict`): :func:`camera_for` reads a KITTI calibration file or takes a focal
length and a baseline (:mod:`udf_lib.data.camera`, which ``udf train`` shares);
:func:`restrict_predictor` limits a predictor to what the frames allow.
"""
from __future__ import annotations

from ..data.camera import CameraError
from ..data.camera import camera_for as _camera_for
from ..data.kitti import StereoCalib
from ..evaluate.predictors import ModelPredictor, OpenCVPredictor, Predictor
from .frames import PathLike, PredictInputError

__all__ = ["camera_for", "restrict_predictor"]


def camera_for(size: tuple[int, int], calib: PathLike | None = None, fx: float | None = None,
               baseline: float | None = None) -> StereoCalib | None:
    """:func:`udf_lib.data.camera.camera_for` (the stereo camera of images of ``size = (W, H)``
    from a KITTI calibration file or ``fx`` pixels and ``baseline`` metres; None when none is
    given), its refusals as :class:`PredictInputError`.

    Raises:
        PredictInputError: what :func:`udf_lib.data.camera.camera_for` refuses (one line).
    """
    try:
        return _camera_for(size, calib, fx, baseline)
    except CameraError as e:
        raise PredictInputError(str(e)) from None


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
                              rigid=camera, iterations=predictor.iterations,
                              variational=predictor.variational)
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
