"""The loss of one training step, as the paper's Figure 2 draws it (:func:`compute_stage_loss`).

* **stage 1** (PWC-Flow): ``F12, F21 = PWC-Flow(L1, L2)`` in one bidirectional pass; ``O1`` from
  ``F21`` (no gradient); loss ``l_opt-ph + lambda_sm l_opt-sm``
  (:func:`~udf_lib.losses.stage1_loss`).
* **stage 2** (PWC-Disp, MotionNet; flow frozen): ``O1`` from the frozen flow network's ``F21``;
  disparities of ``(L1, R1)`` -> depth ``D1 = B fx / d``; pose ``T12``; loss ``lambda_st l_st +
  lambda_rig l_rig^1`` with ``M1 = 0`` (:func:`~udf_lib.losses.stage2_loss`).
* **stage 3** (everything): flows, both frames' depths, ``T12``; the rigid alignment module
  refines the pose at scale 0 (:func:`~udf_lib.alignment.refine_pose`, no gradient); loss
  :func:`~udf_lib.losses.stage3_loss` (motion mask, rigid, consistency terms inside), plus
  stage 1's loss on ``F21`` where ``TrainConfig.stage3_flow_backward``.

Also which networks each stage trains (:func:`trainable_networks`, :func:`set_trainable`) and
whether the device computes bfloat16 in hardware (:func:`native_bf16`).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import torch
from torch import Tensor, nn

from .. import losses
from ..alignment import refine_pose
from ..checkpoints import TRAINED, Networks
from ..geometry import disparity_to_depth, pose_vec_to_mat
from ..models.pwc_disp import disparity_flows
from ..train_config import STAGES, TrainConfig
from ..warp import backward_warp, occlusion_mask

__all__ = ["trainable_networks", "set_trainable", "native_bf16", "compute_stage_loss",
           "StageObjective"]


def trainable_networks(stage: int) -> tuple[str, ...]:
    """Names of the networks stage ``stage`` trains: 1 ``flow``; 2 ``disp, pose``; 3 all."""
    if stage not in STAGES:
        raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
    return TRAINED[stage]


def set_trainable(nets: Networks, stage: int) -> list[nn.Parameter]:
    """Freeze every network that stage ``stage`` does not train; return the trainable
    parameters (flow, disp, pose order)."""
    names = trainable_networks(stage)
    params: list[nn.Parameter] = []
    for name in ("flow", "disp", "pose"):
        for p in getattr(nets, name).parameters():
            p.requires_grad_(name in names)
            if name in names:
                params.append(p)
    return params



# census photometric term (UnFlow; an option of the tutorial preset, not in the paper)


def _census_term(img1: Sequence[Tensor], img2: Sequence[Tensor], flows: Sequence[Tensor],
                 visible: Sequence[Tensor]) -> Tensor:
    """Sum over the scales of :func:`~udf_lib.losses.census_loss`; scales smaller than the
    census window (tiny test images) are left out."""
    total = torch.zeros((), device=img1[0].device)
    for a, b, f, v in zip(img1, img2, flows, visible):
        if min(a.shape[-2:]) > 2 * losses.CENSUS_RADIUS:
            total = total + losses.census_loss(a, backward_warp(b, f)[0], v)
    return total


def _stereo_census_term(left: Sequence[Tensor], right: Sequence[Tensor],
                        disparities: Sequence[Tensor]) -> Tensor:
    """Sum over the scales of :func:`~udf_lib.losses.census_loss` of the two stereo
    reconstructions of :func:`~udf_lib.losses.stereo_loss`: ``L`` against ``warp(R, (-d_L, 0))``
    masked by ``O_L`` (from ``(d_R, 0)``), and ``R`` against ``warp(L, (d_R, 0))`` masked by
    ``O_R``; ``disparities`` per scale ``(B, 2, h, w)`` in pixels, left then right."""
    total = torch.zeros((), device=left[0].device)
    for img_l, img_r, disp in zip(left, right, disparities):
        if min(img_l.shape[-2:]) > 2 * losses.CENSUS_RADIUS:
            flow_lr, flow_rl = disparity_flows(disp)
            total = total + losses.census_loss(img_l, backward_warp(img_r, flow_lr)[0],
                                               occlusion_mask(flow_rl))
            total = total + losses.census_loss(img_r, backward_warp(img_l, flow_rl)[0],
                                               occlusion_mask(flow_lr))
    return total


def _add_stereo_census(total: Tensor, terms: dict[str, Tensor], config: TrainConfig,
                       left: Sequence[Tensor], right: Sequence[Tensor],
                       disparities: Sequence[Tensor]) -> Tensor:
    if not config.stereo_census_weight:
        return total
    terms["st_census"] = _stereo_census_term(left, right, disparities)
    total = total + config.stereo_census_weight * terms["st_census"]
    terms["total"] = total
    return total


def _add_backward_flow(total: Tensor, terms: dict[str, Tensor], p1: Sequence[Tensor],
                       p2: Sequence[Tensor], f12: Sequence[Tensor], f21: Sequence[Tensor],
                       cfg: losses.LossConfig) -> tuple[Tensor, list[Tensor]]:
    """``total`` plus stage 1's loss of the backward flow ``F21`` (frames swapped, visibility
    ``O2`` from ``F12``), logged in ``terms`` as ``opt_ph_bw`` / ``opt_sm_bw``; returns the new
    total and ``O2`` per scale (``TrainConfig.flow_both_directions`` in stage 1,
    ``stage3_flow_backward`` in stage 3)."""
    visible2 = [occlusion_mask(f.detach()) for f in f12]
    back, back_terms = losses.stage1_loss(p2, p1, f21, visible2, cfg)
    terms.update(opt_ph_bw=back_terms["opt_ph"], opt_sm_bw=back_terms["opt_sm"])
    return total + back, visible2


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` runs bfloat16 matrix products in hardware: CUDA with bf16 support, or
    a CPU with AVX512-BF16 or AMX tiles. Elsewhere bf16 autocast is emulated and slower than
    float32, so :attr:`TrainConfig.bf16_stages <udf_lib.train_config.TrainConfig>` leaves
    such devices in float32 (``--bf16`` still forces it)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        return any(getattr(torch.cpu, name, lambda: False)()
                   for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"))
    return False


def _autocast(device: torch.device, enabled: bool):
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=enabled)


def _as_float(xs: Sequence[Tensor]) -> list[Tensor]:
    return [x.float() for x in xs]


def _depth_gate(config: TrainConfig, left1: Tensor, left2: Tensor, depth1: Tensor, T12: Tensor,
                K: Tensor, flow12: Sequence[Tensor] | None, visible1: Tensor) -> Tensor:
    """``(B,)`` bool: the samples whose rigid terms may move the depth (``config.rigid_depth_gate``,
    finest scale, no gradient)."""
    if config.rigid_depth_gate == "closed":
        return torch.zeros(depth1.shape[0], dtype=torch.bool, device=depth1.device)
    if config.rigid_depth_gate == "pose_rivals_flow":
        return losses.pose_rivals_flow(left1, left2, depth1.detach(), T12.detach(), K,
                                       flow12[0].detach().float(), visible1)
    return losses.pose_beats_identity(left1, left2, depth1.detach(), T12.detach(), K, visible1)


def compute_stage_loss(nets: Networks, batch: Mapping[str, Tensor], stage: int,
                       config: TrainConfig) -> tuple[Tensor, dict[str, Tensor]]:
    """The loss of one training step of stage 1, 2 or 3 (see the module docstring).

    The networks run under bfloat16 autocast when ``config.uses_bf16(stage,
    native_bf16(device))``; their outputs are cast to float32 and the losses computed in float32.

    Args:
        nets: the three networks (a frozen network is run under ``no_grad``).
        batch: ``L1, R1, L2, R2`` ``(B, 3, H, W)`` on the networks' device, ``K`` ``(B, 3, 3)``
            at ``H x W``, ``baseline`` ``(B,)`` metres; ``H, W`` divisible by 8.
        stage: 1, 2 or 3.
        config: loss weights (``config.loss``) and the flow options of the preset.

    Returns:
        ``(total, terms)``: the scalar loss and every unweighted term of
        :func:`~udf_lib.losses.stage1_loss` etc. (plus ``census``, ``st_census``, ``opt_ph_bw``,
        ``opt_sm_bw`` where enabled; ``census`` is :func:`~udf_lib.losses.census_loss` of the
        flow's reconstructions, ``st_census`` of the stereo ones, summed over scales).
    """
    if stage not in STAGES:
        raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
    L1, R1, L2, R2 = (batch[k] for k in ("L1", "R1", "L2", "R2"))
    device = L1.device
    cfg = config.loss
    p1, p2 = losses.image_pyramid(L1), losses.image_pyramid(L2)
    bf16 = config.uses_bf16(stage, native_bf16(device))
    with _autocast(device, bf16):
        if stage == 2:
            with torch.no_grad():
                if config.rigid_depth_gate == "pose_rivals_flow":
                    f12, f21 = nets.flow.bidirectional(L1, L2)
                else:
                    f12, f21 = None, nets.flow(L2, L1)
        else:
            f12, f21 = nets.flow.bidirectional(L1, L2)
    f21 = _as_float(f21)
    visible = [occlusion_mask(f.detach()) for f in f21]
    if stage == 1:
        f12 = _as_float(f12)
        total, terms = losses.stage1_loss(p1, p2, f12, visible, cfg)
        if config.flow_both_directions:
            total, visible2 = _add_backward_flow(total, terms, p1, p2, f12, f21, cfg)
        if config.census_weight:
            terms["census"] = _census_term(p1, p2, f12, visible)
            if config.flow_both_directions:
                terms["census"] = terms["census"] + _census_term(p2, p1, f21, visible2)
            total = total + config.census_weight * terms["census"]
        terms["total"] = total
        return total, terms
    K = losses.intrinsics_pyramid(batch["K"].float())
    baseline = batch["baseline"].float()
    with _autocast(device, bf16):
        disp1 = nets.disp(L1, R1)
        pose = nets.pose(L1, L2)
    disp1 = _as_float(disp1)
    T12 = pose_vec_to_mat(pose.float())
    depth1 = losses.depth_pyramid(disp1, K, baseline)
    pr1 = losses.image_pyramid(R1)
    if stage == 2:
        if config.rigid_depth_gate == "none":
            total, terms = losses.stage2_loss(p1, pr1, p2, disp1, depth1, K, T12, visible, cfg)
        else:
            gate = _depth_gate(config, p1[0], p2[0], depth1[0], T12, K[0], f12, visible[0])
            total, terms = losses.stage2_loss(p1, pr1, p2, disp1,
                                              losses.gate_gradient(depth1, gate),
                                              K, T12, visible, cfg)
            terms["depth_gate"] = gate.float().mean()
        total = _add_stereo_census(total, terms, config, p1, pr1, disp1)
        return total, terms
    f12 = _as_float(f12)
    with torch.no_grad(), _autocast(device, bf16):
        disp2 = nets.disp.left_disparity(L2, R2)[0].float()   # no right decoder needed
    depth2 = disparity_to_depth(disp2, K[0][:, 0, 0], baseline)
    T_refined, _ = refine_pose(depth1[0], depth2, T12, K[0], f12[0], visible[0],
                               selection=config.align_selection,
                               iterations=config.align_iterations)
    gate = None
    if config.rigid_depth_gate != "none":
        gate = _depth_gate(config, p1[0], p2[0], depth1[0], T_refined, K[0], f12, visible[0])
        depth1 = losses.gate_gradient(depth1, gate)
    total, terms = losses.stage3_loss(p1, pr1, p2, f12, disp1, depth1, K, T12, T_refined,
                                      visible, cfg, consistency_gate=config.consistency_gate)
    if gate is not None:
        terms["depth_gate"] = gate.float().mean()
    if config.stage3_flow_backward:
        total, _ = _add_backward_flow(total, terms, p1, p2, f12, f21, cfg)
        terms["total"] = total
    if config.census_weight:
        terms["census"] = _census_term(p1, p2, f12, visible)
        total = total + config.census_weight * terms["census"]
        terms["total"] = total
    total = _add_stereo_census(total, terms, config, p1, pr1, disp1)
    return total, terms


class StageObjective(nn.Module):
    """``forward(batch) -> (total, terms)`` = :func:`compute_stage_loss` of ``nets``: the module
    that DistributedDataParallel wraps (its forward must be the whole step's forward)."""

    def __init__(self, nets: Networks, stage: int, config: TrainConfig) -> None:
        super().__init__()
        self.nets, self.stage, self.config = nets, stage, config

    def forward(self, batch: Mapping[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        return compute_stage_loss(self.nets, batch, self.stage, self.config)
