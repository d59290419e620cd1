"""The training options beyond the paper, in one place: each is off in the ``paper`` preset, and
:func:`add_option_terms` / :func:`depth_gate` are the only places that read them.

* ``flow_both_directions`` (stage 1) and ``stage3_flow_backward`` (stage 3): stage 1's loss on the
  backward flow ``F21`` too (frames swapped, visibility ``O2`` from ``F12``).
* ``census_weight``: a census-transform photometric term on the flow's reconstructions (UnFlow),
  stages 1 and 3.
* ``stereo_census_weight``: the same census term on the two stereo reconstructions of ``l_st``,
  stages 2 and 3.
* ``lambda_move``: ``l_opt-ph^M = Psi(L1, L~1, O1 M1)``, the flow's photometric
  error on the moving region alone, stage 3.
* ``rigid_depth_gate``: the rigid terms move the depth only for the samples whose rigid flow
  reconstructs frame 1 nearly as well as the optical flow (:func:`pose_rivals_flow`),
  stages 2 and 3.

What each was measured to do is in ``benchmarks/README.md``, "Options tried and what they did".
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

from .. import losses
from ..geometry import rigid_flow
from ..models.pwc_disp import disparity_flows
from ..motion_mask import motion_mask
from ..pipeline import Figure2
from ..train_config import TrainConfig
from ..warp import backward_warp, occlusion_mask

__all__ = ["ImagePyramids", "census_term", "stereo_census_term", "POSE_GATE_MARGIN",
           "pose_rivals_flow", "gate_gradient", "depth_gate", "add_option_terms"]


@dataclass
class ImagePyramids:
    """The batch's images per loss scale, finest first, each ``(B, 3, h, w)`` in ``[0, 1]``."""

    left1: list[Tensor]
    right1: list[Tensor]
    left2: list[Tensor]

    @classmethod
    def of(cls, batch, right: bool = True) -> "ImagePyramids":
        """The pyramids of ``L1``, ``R1`` (only where ``right``: the stereo terms) and ``L2``."""
        right1 = losses.image_pyramid(batch["R1"]) if right else []
        return cls(losses.image_pyramid(batch["L1"]), right1, losses.image_pyramid(batch["L2"]))


def census_term(img1: Sequence[Tensor], img2: Sequence[Tensor], flows: Sequence[Tensor],
                visible: Sequence[Tensor]) -> Tensor:
    """Sum over the scales of :func:`~udf_lib.losses.census_loss` of ``img1`` against ``img2``
    warped by ``flows``; scales smaller than the census window (tiny test images) are left out."""
    total = torch.zeros((), device=img1[0].device)
    for a, b, f, v in zip(img1, img2, flows, visible):
        if min(a.shape[-2:]) > 2 * losses.CENSUS_RADIUS:
            total = total + losses.census_loss(a, backward_warp(b, f)[0], v)
    return total


def stereo_census_term(img: ImagePyramids, disparities: Sequence[Tensor]) -> Tensor:
    """The census term of the two stereo reconstructions of :func:`~udf_lib.losses.stereo_loss`,
    summed over scales: ``L`` against ``warp(R, (-d_L, 0))`` masked by ``O_L`` (from ``(d_R,
    0)``), and ``R`` against ``warp(L, (d_R, 0))`` masked by ``O_R``; ``disparities`` per scale
    ``(B, 2, h, w)`` pixels, left then right."""
    total = torch.zeros((), device=img.left1[0].device)
    for left, right, disp in zip(img.left1, img.right1, disparities):
        if min(left.shape[-2:]) > 2 * losses.CENSUS_RADIUS:
            flow_lr, flow_rl = disparity_flows(disp)
            total = total + losses.census_loss(left, backward_warp(right, flow_lr)[0],
                                               occlusion_mask(flow_rl))
            total = total + losses.census_loss(right, backward_warp(left, flow_rl)[0],
                                               occlusion_mask(flow_lr))
    return total


def _moving_photometric(img: ImagePyramids, out: Figure2, depth1: Sequence[Tensor],
                        cfg: losses.LossConfig) -> Tensor:
    """``l_opt-ph^M = sum_s Psi(L1, warp(L2, F12), O1 M1)`` with ``M1`` of scale ``s`` from the
    refined pose (as :func:`~udf_lib.losses.stage3_loss` computes it)."""
    total = torch.zeros((), device=img.left1[0].device)
    T_ref = out.T12_refined.detach()
    for s, (img1, img2, flow, depth, Ks, vis) in enumerate(
            zip(img.left1, img.left2, out.flow12, depth1, out.K, out.visible1)):
        moving = motion_mask(flow, rigid_flow(depth, T_ref, Ks), vis, cfg.delta, s,
                             cfg.visible_threshold)
        recon = backward_warp(img2, flow)[0]
        total = total + losses.photometric_loss(img1, recon, vis * moving, cfg.alpha,
                                                cfg.photometric)
    return total


#: The margin of the depth gate: how much worse than the optical flow the rigid flow may
#: reconstruct frame 1 (:func:`pose_rivals_flow`: at most 10 % higher photometric error).
POSE_GATE_MARGIN = 0.1


def _reconstruction_l1(left1: Tensor, left2: Tensor, flow: Tensor, visible1: Tensor) -> Tensor:
    """``(B,)`` per-sample ``mean |L1 - warp(L2, F)| O1`` (no gradient)."""
    recon = backward_warp(left2, flow)[0]
    weight = visible1.expand_as(left1)
    den = weight.sum(dim=(1, 2, 3)).clamp(min=losses.EPS)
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


def depth_gate(config: TrainConfig, img: ImagePyramids, out: Figure2, pose: Tensor
               ) -> tuple[list[Tensor], dict[str, Tensor]]:
    """``out.depth1`` for the rigid terms: unchanged (the paper), or with
    ``config.options.rigid_depth_gate`` its gradient kept only for the samples where the rigid
    flow of ``pose`` (MotionNet's in stage 2, the refined one in stage 3) rivals the optical
    flow at the finest scale (:func:`pose_rivals_flow`, no gradient). Returns the depths and
    ``{"depth_gate": open share}`` (empty without the gate)."""
    if not config.options.rigid_depth_gate:
        return out.depth1, {}
    gate = pose_rivals_flow(img.left1[0], img.left2[0], out.depth1[0].detach(),
                                   pose.detach(), out.K[0], out.flow12[0].detach(),
                                   out.visible1[0])
    return gate_gradient(out.depth1, gate), {"depth_gate": gate.float().mean()}


def _backward_flow(img: ImagePyramids, out: Figure2, cfg: losses.LossConfig
                   ) -> tuple[Tensor, dict[str, Tensor], list[Tensor]]:
    """Stage 1's loss of ``F21`` (frames swapped, ``O2`` from ``F12``): its total, its terms
    ``opt_ph_bw`` / ``opt_sm_bw`` and ``O2`` per scale."""
    visible2 = [occlusion_mask(f.detach()) for f in out.flow12]
    total, terms = losses.stage1_loss(img.left2, img.left1, out.flow21, visible2, cfg)
    return total, {"opt_ph_bw": terms["opt_ph"], "opt_sm_bw": terms["opt_sm"]}, visible2


def add_option_terms(stage: int, total: Tensor, terms: dict[str, Tensor], out: Figure2,
                     img: ImagePyramids, depth1: Sequence[Tensor] | None,
                     config: TrainConfig) -> tuple[Tensor, dict[str, Tensor]]:
    """``total`` plus the weighted terms of the options of ``config`` that apply to ``stage``;
    each unweighted term is logged in ``terms`` (``opt_ph_move``, ``opt_ph_bw``, ``opt_sm_bw``,
    ``census``, ``st_census``) and ``terms["total"]`` is the returned total."""
    opt = config.options
    backward = ((stage == 1 and opt.flow_both_directions)
                or (stage == 3 and opt.stage3_flow_backward))
    if stage == 3 and opt.lambda_move:
        terms["opt_ph_move"] = _moving_photometric(img, out, depth1, config.loss)
        total = total + opt.lambda_move * terms["opt_ph_move"]
    if backward:
        back, back_terms, visible2 = _backward_flow(img, out, config.loss)
        total = total + back
        terms.update(back_terms)
    if stage in (1, 3) and opt.census_weight:
        terms["census"] = census_term(img.left1, img.left2, out.flow12, out.visible1)
        if stage == 1 and backward:
            terms["census"] = terms["census"] + census_term(img.left2, img.left1, out.flow21,
                                                        visible2)
        total = total + opt.census_weight * terms["census"]
    if stage in (2, 3) and opt.stereo_census_weight:
        terms["st_census"] = stereo_census_term(img, out.disp1)
        total = total + opt.stereo_census_weight * terms["st_census"]
    terms["total"] = total
    return total, terms
