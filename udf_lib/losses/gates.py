"""The gates of stages 2 and 3 (not in the paper), measured criteria without gradient, per sample:
may the rigid terms move the depth (``TrainConfig.rigid_depth_gate``), and may the rigid flow
teach the optical flow through ``l_con`` (``TrainConfig.consistency_gate``)?"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from ..geometry import rigid_flow
from ..warp import backward_warp
from .config import EPS


#: The margin of the depth gates: how much better than standing still the pose must reconstruct
#: frame 1 (:func:`pose_beats_identity`: a 10 % lower photometric error), or how much worse
#: than the optical flow it may (:func:`pose_rivals_flow`: at most 10 % higher).
POSE_GATE_MARGIN = 0.1


def _reconstruction_l1(left1: Tensor, left2: Tensor, flow: Tensor, visible1: Tensor) -> Tensor:
    """``(B,)`` per-sample ``mean |L1 - warp(L2, F)| O1`` (no gradient)."""
    recon = backward_warp(left2, flow)[0]
    weight = visible1.expand_as(left1)
    den = weight.sum(dim=(1, 2, 3)).clamp(min=EPS)
    return ((recon - left1).abs() * weight).sum(dim=(1, 2, 3)) / den


def pose_beats_identity(left1: Tensor, left2: Tensor, depth1: Tensor, T12: Tensor, K: Tensor,
                        visible1: Tensor, margin: float = POSE_GATE_MARGIN) -> Tensor:
    """Per sample: does the rigid flow of ``(D1, T12)`` reconstruct ``L1`` from ``L2`` better
    than no motion at all? ``mean |L1 - warp(L2, F_rig)| O1 < (1 - margin) mean |L1 - L2| O1``.

    The measured criterion of ``TrainConfig.rigid_depth_gate``: while MotionNet still predicts
    a wrong pose, the rigid term ``l_rig^1`` pulls the depth towards whatever makes that pose
    fit (RESULTS.md, claim 4: Stereo-only D1 15.7 % against 24.4 % with the rigid term); once
    the pose explains the images better than standing still, its pull carries information.
    No gradient.

    Args:
        left1, left2: ``(B, 3, H, W)`` frames 1 and 2.
        depth1: ``(B, 1, H, W)`` depth of ``L1`` (metres); T12: ``(B, 4, 4)``; K: ``(B, 3, 3)``.
        visible1: ``(B, 1, H, W)`` ``O1``.
        margin: the required relative improvement.

    Returns:
        ``(B,)`` bool.
    """
    with torch.no_grad():
        pose_err = _reconstruction_l1(left1, left2, rigid_flow(depth1, T12, K), visible1)
        still_err = _reconstruction_l1(left1, left2, torch.zeros_like(left1[:, :2]), visible1)
        return pose_err < (1.0 - margin) * still_err


def pose_rivals_flow(left1: Tensor, left2: Tensor, depth1: Tensor, T12: Tensor, K: Tensor,
                     flow12: Tensor, visible1: Tensor, margin: float = POSE_GATE_MARGIN) -> Tensor:
    """Per sample: does the rigid flow of ``(D1, T12)`` reconstruct ``L1`` from ``L2`` nearly as
    well as the optical flow does? ``mean |L1 - warp(L2, F_rig)| O1 < (1 + margin) mean |L1 -
    warp(L2, F_opt)| O1``.

    A stricter criterion for ``TrainConfig.rigid_depth_gate`` than :func:`pose_beats_identity`:
    the optical flow (trained in stage 1) is the measured yardstick of how well a motion can
    explain the pair. The rigid flow reaches it only when the pose and the depth are both nearly
    right (static scenes; moving objects keep it a little above), so the rigid term moves the
    depth only to refine a solution that already fits, never to make a wrong pose fit. No
    gradient.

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


def rigid_beats_flow(left1: Tensor, left2: Tensor, flow_rig: Tensor, flow12: Tensor,
                     static1: Tensor) -> Tensor:
    """Per sample: does the refined rigid flow reconstruct ``L1`` from ``L2`` on the static
    region better than the optical flow does? ``mean |L1 - warp(L2, F_rig')| O1 (1 - M1) <
    mean |L1 - warp(L2, F_opt)| O1 (1 - M1)``.

    The criterion of ``TrainConfig.consistency_gate``: ``l_con`` pulls ``F_opt`` towards
    ``F_rig'`` on the static region, which teaches the flow only where the rigid flow is the
    better of the two; the paper's stage 3 assumes it is ("F_rig' is more accurate than F_opt in
    the static region"), which holds for networks trained long enough (RESULTS.md, claim 1) and
    not for 10-minute ones (benchmarks/README.md, "The whole tutorial schedule"). No gradient.

    Args:
        left1, left2: ``(B, 3, H, W)`` frames 1 and 2.
        flow_rig: ``(B, 2, H, W)`` ``F_rig'`` (pixels); flow12: ``(B, 2, H, W)`` ``F_opt``.
        static1: ``(B, 1, H, W)`` ``O1 (1 - M1)``, where ``l_con`` applies.

    Returns:
        ``(B,)`` bool.
    """
    with torch.no_grad():
        return (_reconstruction_l1(left1, left2, flow_rig, static1)
                < _reconstruction_l1(left1, left2, flow12, static1))


def gate_gradient(xs: Sequence[Tensor], gate: Tensor) -> list[Tensor]:
    """``xs`` with their values unchanged and their gradient kept only for the samples where
    ``gate`` ``(B,)`` is true (``g x + (1 - g) SG(x)``)."""
    g = gate.to(xs[0].dtype).view(-1, *([1] * (xs[0].dim() - 1)))
    return [g * x + (1.0 - g) * x.detach() for x in xs]
