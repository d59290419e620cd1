"""Classical baselines that a user would otherwise pick: OpenCV's optical flow and stereo.

They are the rows "OpenCV DIS", "OpenCV Farneback", "OpenCV SGBM" and "OpenCV BM" beside the
learned models in the evaluation tables. Inputs are uint8 RGB images ``(H, W, 3)`` (or float in
[0, 1]); outputs follow udf's conventions: flow ``(H, W, 2)`` float32 in pixels (u, v), disparity
``(H, W)`` float32 in pixels of the left image (``d = u_left - u_right >= 0``), 0 where the
method has no estimate.
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["FLOW_METHODS", "STEREO_METHODS", "search_range", "opencv_flow", "opencv_disparity",
           "opencv_right_disparity"]

FLOW_METHODS = ("dis_ultrafast", "dis_fast", "dis_medium", "farneback")
STEREO_METHODS = ("sgbm", "sgbm_3way", "bm")


def search_range(width: int) -> int:
    """The stereo search range used for images ``width`` pixels wide: a fifth of the width,
    rounded up to a multiple of 16 (KITTI's largest disparities are about 0.18 W)."""
    return 16 * int(np.ceil(width / 5 / 16))


def _gray(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.dtype != np.uint8:
        a = (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if a.ndim == 3:
        a = cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2GRAY)
    return a


def opencv_flow(img1: np.ndarray, img2: np.ndarray, method: str = "dis_medium") -> np.ndarray:
    """Optical flow ``F12`` (frame 1 -> frame 2) by an OpenCV method.

    Args:
        img1, img2: ``(H, W, 3)`` RGB (uint8, or float in [0, 1]) or grey ``(H, W)``.
        method: ``'dis_ultrafast' | 'dis_fast' | 'dis_medium'`` (Kroeger et al. 2016, dense
            inverse search, OpenCV presets) or ``'farneback'``.

    Returns:
        ``(H, W, 2)`` float32 flow in pixels; pixel p of frame 1 moves to p + F(p).
    """
    g1, g2 = _gray(img1), _gray(img2)
    if g1.shape != g2.shape:
        raise ValueError(f"images differ in size: {g1.shape} vs {g2.shape}")
    if method.startswith("dis_"):
        presets = {"dis_ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
                   "dis_fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
                   "dis_medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}
        if method not in presets:
            raise ValueError(f"unknown flow method {method!r}; choose from {FLOW_METHODS}")
        flow = cv2.DISOpticalFlow_create(presets[method]).calc(g1, g2, None)
    elif method == "farneback":
        flow = cv2.calcOpticalFlowFarneback(g1, g2, None, pyr_scale=0.5, levels=5, winsize=15,
                                            iterations=3, poly_n=5, poly_sigma=1.2, flags=0)
    else:
        raise ValueError(f"unknown flow method {method!r}; choose from {FLOW_METHODS}")
    return flow.astype(np.float32)


def opencv_disparity(left: np.ndarray, right: np.ndarray, method: str = "sgbm",
                     num_disparities: int = 64, block_size: int = 5) -> np.ndarray:
    """Left-image disparity by OpenCV's semi-global (Hirschmueller 2008) or block matching.

    Args:
        left, right: rectified ``(H, W, 3)`` RGB or ``(H, W)`` grey images.
        method: ``'sgbm'`` (5-path), ``'sgbm_3way'`` (faster 3-way mode) or ``'bm'``.
        num_disparities: search range in pixels (rounded up to a multiple of 16).
        block_size: matching window (odd).

    Returns:
        ``(H, W)`` float32 disparity in pixels; 0 where OpenCV found no valid match.
    """
    gl, gr = _gray(left), _gray(right)
    if gl.shape != gr.shape:
        raise ValueError(f"images differ in size: {gl.shape} vs {gr.shape}")
    nd = int(np.ceil(num_disparities / 16.0) * 16)
    if method in ("sgbm", "sgbm_3way"):
        mode = cv2.STEREO_SGBM_MODE_SGBM_3WAY if method == "sgbm_3way" else cv2.STEREO_SGBM_MODE_SGBM
        channels = 1
        matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=block_size,
                                        P1=8 * channels * block_size ** 2,
                                        P2=32 * channels * block_size ** 2, disp12MaxDiff=1,
                                        uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                                        mode=mode)
    elif method == "bm":
        matcher = cv2.StereoBM_create(numDisparities=nd, blockSize=max(5, block_size | 1))
    else:
        raise ValueError(f"unknown stereo method {method!r}; choose from {STEREO_METHODS}")
    raw = matcher.compute(gl, gr).astype(np.float32) / 16.0   # fixed point, 4 fractional bits
    raw[raw <= 0] = 0.0
    return raw


def opencv_right_disparity(left: np.ndarray, right: np.ndarray, method: str = "sgbm",
                           num_disparities: int = 64, block_size: int = 5) -> np.ndarray:
    """The right image's disparity by the same matcher: :func:`opencv_disparity` of the mirrored
    pair (the mirrored right image is the left view of the mirrored scene), mirrored back.

    Returns:
        ``(H, W)`` float32 ``d_R >= 0`` in pixels: the right pixel ``x`` matches the left pixel
        ``x + d_R(x)``; 0 where OpenCV found no valid match.
    """
    mirrored = opencv_disparity(np.ascontiguousarray(np.asarray(right)[:, ::-1]),
                                np.ascontiguousarray(np.asarray(left)[:, ::-1]), method,
                                num_disparities, block_size)
    return np.ascontiguousarray(mirrored[:, ::-1])
