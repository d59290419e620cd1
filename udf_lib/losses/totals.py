"""One loss total per training stage, summed (not averaged) over the pyramid scales as in the
original code."""
from __future__ import annotations

from typing import Sequence

from torch import Tensor

from ..motion_mask import motion_mask
from ..geometry import rigid_flow
from ..warp import backward_warp
from .config import LossConfig
from .photometric import photometric_loss
from .pyramids import check_scales
from .terms import consistency_loss, rigid_loss, smoothness_loss, stereo_loss


def _flow_photometric(left1: Tensor, left2: Tensor, flow: Tensor, visible: Tensor,
                      config: LossConfig) -> Tensor:
    recon = backward_warp(left2, flow)[0]
    return photometric_loss(left1, recon, visible, config.alpha, config.photometric)


def stage1_loss(left1: Sequence[Tensor], left2: Sequence[Tensor], flow12: Sequence[Tensor],
                visible1: Sequence[Tensor], config: LossConfig = LossConfig()
                ) -> tuple[Tensor, dict[str, Tensor]]:
    """Stage 1 (PWC-Flow alone): ``l_opt-ph + lambda_sm l_opt-sm``, summed over scales.

    No motion mask exists yet: the smoothness covers the whole image (``M1 = 1``), as the original
    code's flow mode, which applies it unmasked.

    Args:
        left1, left2: per scale ``(B, 3, h, w)`` frames 1 and 2 (:func:`image_pyramid`).
        flow12: per scale ``(B, 2, h, w)`` flow 1 -> 2 in pixels of that scale (PWC-Flow).
        visible1: per scale ``(B, 1, h, w)`` ``O1`` (``occlusion_mask`` of ``F21``).
        config: weights and variants.

    Returns:
        ``(total, {"opt_ph", "opt_sm", "total"})``, terms unweighted.
    """
    check_scales(left1=left1, left2=left2, flow12=flow12, visible1=visible1)
    opt_ph = opt_sm = 0.0
    for img1, img2, flow, vis in zip(left1, left2, flow12, visible1):
        opt_ph = opt_ph + _flow_photometric(img1, img2, flow, vis, config)
        opt_sm = opt_sm + config.smooth_flow_scale * smoothness_loss(flow, img1, None, config.beta)
    total = opt_ph + config.lambda_sm * opt_sm
    return total, {"opt_ph": opt_ph, "opt_sm": opt_sm, "total": total}


def stage2_loss(left1: Sequence[Tensor], right1: Sequence[Tensor], left2: Sequence[Tensor],
                disp1: Sequence[Tensor], depth1: Sequence[Tensor], K: Sequence[Tensor],
                T12: Tensor, visible1: Sequence[Tensor], config: LossConfig = LossConfig()
                ) -> tuple[Tensor, dict[str, Tensor]]:
    """Stage 2 (PWC-Disp and MotionNet, flow frozen): ``lambda_st l_st + lambda_rig l_rig^1`` with
    ``M1 = 0``: no rigid alignment and no motion mask, ``l_rig^1 = sum_s Psi(L1, warp(L2,
    F_rig(D1, T12)), O1)``. Gradient reaches the depth and the pose.

    Args:
        left1, right1, left2: per scale ``(B, 3, h, w)`` images.
        disp1: per scale ``(B, 2, h, w)`` disparities of ``(L1, R1)`` in pixels (PWC-Disp).
        depth1: per scale ``(B, 1, h, w)`` depth of ``L1`` in metres (:func:`depth_pyramid`).
        K: per scale ``(B, 3, 3)`` intrinsics (:func:`intrinsics_pyramid`).
        T12: ``(B, 4, 4)`` MotionNet pose.
        visible1: per scale ``O1`` from the frozen flow network's ``F21``.
        config: weights and variants.

    Returns:
        ``(total, {"st", "st_image", "st_smooth", "st_lr", "rig1", "total"})``, terms unweighted.
    """
    check_scales(left1=left1, right1=right1, left2=left2, disp1=disp1, depth1=depth1, K=K,
                 visible1=visible1)
    st, st_terms = stereo_loss(left1, right1, disp1, config)
    rig1 = 0.0
    for img1, img2, depth, Ks, vis in zip(left1, left2, depth1, K, visible1):
        rig1 = rig1 + rigid_loss(img1, img2, rigid_flow(depth, T12, Ks), vis, None,
                                 config.alpha, config.photometric)
    total = config.lambda_st * st + config.lambda_rig * rig1
    return total, {"st": st, **st_terms, "rig1": rig1, "total": total}


def stage3_loss(left1: Sequence[Tensor], right1: Sequence[Tensor], left2: Sequence[Tensor],
                flow12: Sequence[Tensor], disp1: Sequence[Tensor], depth1: Sequence[Tensor],
                K: Sequence[Tensor], T12: Tensor, T12_refined: Tensor,
                visible1: Sequence[Tensor], config: LossConfig = LossConfig()
                ) -> tuple[Tensor, dict[str, Tensor]]:
    """Stage 3 (everything): ``l_opt-ph + lambda_sm l_opt-sm + lambda_st l_st + lambda_rig l_rig +
    lambda_con l_con``, summed over scales.

    At scale ``s``: ``F_rig' = F_rig(D1, SG(T'12))`` (gradient to the depth only), ``F_rig =
    F_rig(D1, T12)`` (to the pose; the depth is detached unless
    ``config.rig1_depth_gradient``), ``M1 = motion_mask(F_opt, F_rig', O1, delta, s)``;
    ``l_opt-sm`` is masked by ``M1`` (the moving region), ``l_rig = Psi(.., F_rig, O1 (1 - M1)) +
    Psi(.., F_rig', O1 (1 - M1))`` and ``l_con`` pulls ``F_opt`` towards ``SG(F_rig')`` on
    ``1 - M1``.

    Args:
        left1, right1, left2: per scale ``(B, 3, h, w)`` images.
        flow12: per scale ``(B, 2, h, w)`` optical flow in pixels of that scale.
        disp1: per scale ``(B, 2, h, w)`` disparities of ``(L1, R1)``, pixels.
        depth1: per scale ``(B, 1, h, w)`` depth of ``L1``, metres.
        K: per scale ``(B, 3, 3)`` intrinsics.
        T12: ``(B, 4, 4)`` MotionNet pose; T12_refined: ``(B, 4, 4)`` :func:`refine_pose` output.
        visible1: per scale ``O1``.
        config: weights and variants.

    Returns:
        ``(total, {"opt_ph", "opt_sm", "st", "st_image", "st_smooth", "st_lr", "rig1", "rig2",
        "rig", "con", "total"})``, terms unweighted.
    """
    check_scales(left1=left1, right1=right1, left2=left2, flow12=flow12, disp1=disp1,
                 depth1=depth1, K=K, visible1=visible1)
    st, st_terms = stereo_loss(left1, right1, disp1, config)
    T_ref = T12_refined.detach()
    opt_ph = opt_sm = rig1 = rig2 = con = 0.0
    for s, (img1, img2, flow, depth, Ks, vis) in enumerate(
            zip(left1, left2, flow12, depth1, K, visible1)):
        flow_rig_ref = rigid_flow(depth, T_ref, Ks)
        depth_pose = depth if config.rig1_depth_gradient else depth.detach()
        flow_rig = rigid_flow(depth_pose, T12, Ks)
        moving = motion_mask(flow, flow_rig_ref, vis, config.delta, s, config.visible_threshold)
        opt_ph = opt_ph + _flow_photometric(img1, img2, flow, vis, config)
        opt_sm = opt_sm + config.smooth_flow_scale * smoothness_loss(flow, img1, moving,
                                                                     config.beta)
        rig1 = rig1 + rigid_loss(img1, img2, flow_rig, vis, moving, config.alpha,
                                 config.photometric)
        rig2 = rig2 + rigid_loss(img1, img2, flow_rig_ref, vis, moving, config.alpha,
                                 config.photometric)
        con = con + consistency_loss(flow, flow_rig_ref, moving, config.consistency_penalty)
    rig = rig1 + rig2
    total = (opt_ph + config.lambda_sm * opt_sm + config.lambda_st * st
             + config.lambda_rig * rig + config.lambda_con * con)
    return total, {"opt_ph": opt_ph, "opt_sm": opt_sm, "st": st, **st_terms, "rig1": rig1,
                   "rig2": rig2, "rig": rig, "con": con, "total": total}
