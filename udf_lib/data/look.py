"""How a set of images looks: how flat, how detailed, how much gradient at coarse scales.

The figures a matcher cares about, computed as the maintainers' ``world_stats.py`` does (each
image resized to 416 x 128 with area interpolation, grey as OpenCV's ``IMREAD_GRAYSCALE``
weights, values in [0, 1]):

* ``flat``: share of pixels whose 5 x 5 neighbourhood has a standard deviation below 2/255 --
  nothing to match there (the aperture problem in its worst form);
* ``grad``: mean gradient magnitude, Sobel 3 x 3 divided by 8;
* ``detail``: mean ``|g - GaussianBlur(g, sigma = 1)|``, the energy at the pixel scale;
* ``grad208``, ``grad104``: the mean gradient after area-downsampling to 208 x 64 and 104 x 32
  -- texture at coarse scales, which sensor noise cannot provide (it averages away);
* ``sat``: mean HSV saturation of the colour image at 416 x 128, on OpenCV's 0-255 scale (grey
  cameras give 0) -- how colourful the world is.

:data:`REAL_KITTI` holds these figures for nine real KITTI frames (measured with that script;
the frames themselves are not part of udf).
"""
from __future__ import annotations

from typing import Iterable

import cv2
import numpy as np

__all__ = ["REAL_KITTI", "FIGURES", "look_statistics"]

#: the figures of nine real KITTI frames (``world_stats.py`` on them)
REAL_KITTI = {"flat": 0.102, "grad": 0.0523, "detail": 0.0332, "grad208": 0.0632,
              "grad104": 0.0758, "sat": 55.3}
#: the figures :func:`look_statistics` returns, in order
FIGURES = ("flat", "grad", "detail", "grad208", "grad104", "sat")


def _uint8(image: np.ndarray) -> np.ndarray:
    """``(H, W[, 3])`` float in [0, 1] or uint8 -> uint8."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = np.round(np.clip(img, 0, 1) * 255).astype(np.uint8)
    return img


def _grey(image: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` RGB float in [0, 1] or uint8 -> ``(128, 416)`` grey float32 in [0, 1]."""
    img = _uint8(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.shape != (128, 416):
        img = cv2.resize(img, (416, 128), interpolation=cv2.INTER_AREA)
    return img.astype(np.float32) / 255


def _saturation(image: np.ndarray) -> float:
    """Mean HSV saturation (0-255) of an ``(H, W, 3)`` RGB image resized to 416 x 128 (area);
    0 for a grey image ``(H, W)``."""
    img = _uint8(image)
    if img.ndim == 2:
        return 0.0
    if img.shape[:2] != (128, 416):
        img = cv2.resize(img, (416, 128), interpolation=cv2.INTER_AREA)
    return float(cv2.cvtColor(img, cv2.COLOR_RGB2HSV)[..., 1].mean())


def _gradient(g: np.ndarray) -> float:
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0) / 8
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1) / 8
    return float(np.hypot(gx, gy).mean())


def look_statistics(images: Iterable[np.ndarray]) -> dict[str, float]:
    """The module's figures, averaged over ``images`` (each ``(H, W, 3)`` RGB, float in [0, 1]
    or uint8, any size): ``{"flat", "grad", "detail", "grad208", "grad104", "sat"}``
    (:data:`FIGURES`)."""
    rows = []
    for image in images:
        g = _grey(image)
        m = cv2.blur(g, (5, 5))
        s = np.sqrt(np.maximum(cv2.blur(g * g, (5, 5)) - m * m, 0))
        coarse = [_gradient(cv2.resize(g, (w, w * 128 // 416), interpolation=cv2.INTER_AREA))
                  for w in (208, 104)]
        rows.append([float((s < 2 / 255).mean()), _gradient(g),
                     float(np.abs(g - cv2.GaussianBlur(g, (0, 0), 1.0)).mean()), *coarse,
                     _saturation(image)])
    if not rows:
        raise ValueError("look_statistics: no images")
    mean = np.mean(rows, axis=0)
    return dict(zip(FIGURES, mean.tolist()))
