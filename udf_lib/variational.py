"""Variational refinement of a flow or a disparity: an option beyond the paper, at prediction.

The networks place a match within about a pixel but not precisely: on real frames most of the
photometric gap to OpenCV lies where the network and OpenCV agree within 1 px (RESULTS.md, "Real
frames"). A classical variational refinement, the last step of DIS (Kroeger et al. 2016, after
Brox et al. 2004), polishes a given flow ``F`` by minimising, over every pixel ``x`` of image 1,

    E(F) = sum_x  delta * Psi(|I2(x + F) - I1(x)|^2)              brightness constancy
                + gamma * Psi(|grad I2(x + F) - grad I1(x)|^2)    gradient constancy
                + alpha * Psi(|grad u|^2 + |grad v|^2)           smoothness

with ``Psi(s^2) = sqrt(s^2 + eps^2)``, linearised around the current flow (fixed-point
iterations, each solved by successive over-relaxation). It needs no training and no labels:
like the paper's losses, it asks only that image 2 warped by the flow reconstruct image 1. Here
it starts from the networks' finest output (:func:`refine_flow`, :func:`refine_disparity`);
:func:`udf_lib.pipeline.run_figure2` applies it where ``Figure2Plan.variational`` asks, before
the rigid alignment, so the depth, the region ``R`` and the motion mask all see the refined
outputs. It runs under no gradient: training never sees it.

The weights are OpenCV's defaults, which are DIS's (``alpha`` 20, ``delta`` 5, ``gamma`` 10,
5 fixed-point and 5 SOR iterations); they were not tuned here. Images are taken as 8-bit grey
(the luma of RGB in ``[0, 1]``), as :func:`udf_lib.baselines.opencv_flow` takes them.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor

__all__ = ["VariationalWeights", "refine_flow", "refine_disparity"]


@dataclass(frozen=True)
class VariationalWeights:
    """The energy's weights and the solver's iterations (module docstring; OpenCV's defaults).

    Attributes:
        alpha: smoothness weight.
        delta: brightness-constancy weight.
        gamma: gradient-constancy weight.
        fixed_point_iterations: outer linearisations.
        sor_iterations: inner successive over-relaxation sweeps per linearisation.
    """

    alpha: float = 20.0
    delta: float = 5.0
    gamma: float = 10.0
    fixed_point_iterations: int = 5
    sor_iterations: int = 5

    def __post_init__(self) -> None:
        for name in ("alpha", "delta", "gamma"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"VariationalWeights.{name} must be >= 0, got "
                                 f"{getattr(self, name)}")
        for name in ("fixed_point_iterations", "sor_iterations"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"VariationalWeights.{name} must be a whole number >= 1, got "
                                 f"{value}")


def _grey(img: Tensor) -> np.ndarray:
    """``(3, H, W)`` or ``(1, H, W)`` image in ``[0, 1]`` -> ``(H, W)`` uint8 grey."""
    a = img.detach().float().cpu().clamp(0.0, 1.0).numpy()
    a = (a.transpose(1, 2, 0) * 255.0 + 0.5).astype(np.uint8)
    if a.shape[2] == 3:
        return cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(a[:, :, 0])


def _solver(weights: VariationalWeights) -> "cv2.VariationalRefinement":
    solver = cv2.VariationalRefinement_create()
    solver.setAlpha(float(weights.alpha))
    solver.setDelta(float(weights.delta))
    solver.setGamma(float(weights.gamma))
    solver.setFixedPointIterations(int(weights.fixed_point_iterations))
    solver.setSorIterations(int(weights.sor_iterations))
    return solver


def _check(img1: Tensor, img2: Tensor, field: Tensor, channels: int, what: str) -> None:
    if img1.dim() != 4 or img1.shape != img2.shape or img1.shape[1] not in (1, 3):
        raise ValueError(f"{what}: images must be two (B, 3, H, W) or (B, 1, H, W) tensors of "
                         f"one shape, got {tuple(img1.shape)} and {tuple(img2.shape)}")
    expected = (img1.shape[0], channels, *img1.shape[-2:])
    if tuple(field.shape) != expected:
        raise ValueError(f"{what}: expected a {expected} field for images "
                         f"{tuple(img1.shape)}, got {tuple(field.shape)}")


def refine_flow(img1: Tensor, img2: Tensor, flow: Tensor,
                weights: VariationalWeights = VariationalWeights()) -> Tensor:
    """The flow ``F12`` refined by the variational energy of the module docstring.

    Args:
        img1, img2: ``(B, 3, H, W)`` (or grey ``(B, 1, H, W)``) images in ``[0, 1]``.
        flow: ``(B, 2, H, W)`` flow from ``img1`` to ``img2``, pixels (the start).
        weights: the energy's weights (:class:`VariationalWeights`).

    Returns:
        ``(B, 2, H, W)`` refined flow, pixels, on ``flow``'s device and dtype; no gradient.

    Raises:
        ValueError: shapes that do not fit together.
    """
    _check(img1, img2, flow, 2, "refine_flow")
    solver = _solver(weights)
    out = []
    for b in range(flow.shape[0]):
        f = np.ascontiguousarray(flow[b].detach().float().cpu().numpy().transpose(1, 2, 0))
        solver.calc(_grey(img1[b]), _grey(img2[b]), f)
        out.append(torch.from_numpy(f.transpose(2, 0, 1).copy()))
    return torch.stack(out).to(device=flow.device, dtype=flow.dtype)


def refine_disparity(left: Tensor, right: Tensor, disp: Tensor,
                     weights: VariationalWeights = VariationalWeights()) -> Tensor:
    """The left disparity refined as the flow ``(-d, 0)`` from the left image to the right one.

    The energy is the flow's (:func:`refine_flow`); the vertical part of the refined flow is
    dropped (rectified images match along rows) and the disparity kept non-negative.

    Args:
        left, right: ``(B, 3, H, W)`` (or ``(B, 1, H, W)``) rectified images in ``[0, 1]``.
        disp: ``(B, 1, H, W)`` left disparity, pixels, ``d >= 0`` (the start).

    Returns:
        ``(B, 1, H, W)`` refined left disparity, pixels, ``>= 0``; no gradient.
    """
    _check(left, right, disp, 1, "refine_disparity")
    flow = torch.cat([-disp, torch.zeros_like(disp)], dim=1)
    return (-refine_flow(left, right, flow, weights)[:, :1]).clamp_min(0.0)
