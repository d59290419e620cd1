"""The depth gate of stages 2 and 3 (not in the paper): a measured criterion without gradient,
per sample, of whether the rigid terms may move the depth (``options.rigid_depth_gate``,
:mod:`udf_lib.train.options`), and the gradient gate that applies it."""
from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from ..geometry import rigid_flow
from ..warp import backward_warp
from .config import EPS


#: The margin of the depth gate: how much worse than the optical flow the rigid flow may
#: reconstruct frame 1 (:func:`pose_rivals_flow`: at most 10 % higher photometric error).
POSE_GATE_MARGIN = 0.1


def _reconstruction_l1(left1: Tensor, left2: Tensor, flow: Tensor, visible1: Tensor) -> Tensor:
    """``(B,)`` per-sample ``mean |L1 - warp(L2, F)| O1`` (no gradient)."""
    recon = backward_warp(left2, flow)[0]
    weight = visible1.expand_as(left1)
    den = weight.sum(dim=(1, 2, 3)).clamp(min=EPS)
    return ((recon - left1).abs() * weight).sum(dim=(1, 2, 3)) / den


def pose_rivals_flow(left1: Tensor, left2: Tensor, depth1: Tensor, T12: Tensor, K: Tensor,
                     flow12: Tensor, visible1: Tensor, margin: float = POSE_GATE_MARGIN) -> Tensor:
    """Per sample: does the rigid flow of ``(D1, T12)`` reconstruct ``L1`` from ``L2`` nearly as
    well as the optical flow does? ``mean |L1 - warp(L2, F_rig)| O1 < (1 + margin) mean |L1 -
    warp(L2, F_opt)| O1``.

    The criterion of ``options.rigid_depth_gate``: the optical flow (trained in stage 1)
    is the measured yardstick of how well a motion can explain the pair. The rigid flow reaches
    it only when the pose and the depth are both nearly right (static scenes; moving objects
    keep it a little above), so the rigid term moves the depth only to refine a solution that
    already fits, never to make a wrong pose fit. No gradient.

    Args:
        left1, left2: ``(B, 3, H, W)`` frames 1 and 2.
        depth1: ``(B, 1, H, W)`` depth of ``L1`` (metres); T12: ``(B, 4, 4)``; K: ``(B, 3, 3)``.
        flow12: ``(B, 2, H, W)`` the optical flow ``F12`` (pixels).
        visible1: ``(B, 1, H, W)`` ``O1``.
        margin: the allowed relative excess over the optical flow's error.

    Returns:
        ``(B,)`` bool.
    """
    with torch.no_grad():
        rigid_err = _reconstruction_l1(left1, left2, rigid_flow(depth1, T12, K), visible1)
        flow_err = _reconstruction_l1(left1, left2, flow12, visible1)
        return rigid_err < (1.0 + margin) * flow_err


def gate_gradient(xs: Sequence[Tensor], gate: Tensor) -> list[Tensor]:
    """``xs`` with their values unchanged and their gradient kept only for the samples where
    ``gate`` ``(B,)`` is true (``g x + (1 - g) SG(x)``)."""
    g = gate.to(xs[0].dtype).view(-1, *([1] * (xs[0].dim() - 1)))
    return [g * x + (1.0 - g) * x.detach() for x in xs]
