"""The loss of one training step, one function per stage, each the paper's loss of that stage.

Each stage runs the paper's Figure 2 (:func:`udf_lib.pipeline.run_figure2`) with its plan
(:func:`stage_plan`), computes its loss (:mod:`udf_lib.losses.totals`) and adds the options
beyond the paper that the config turns on (:mod:`udf_lib.train.options`):

* **stage 1** (PWC-Flow): ``l_opt-ph + lambda_sm l_opt-sm`` on ``F12``, ``O1`` from ``F21``.
* **stage 2** (PWC-Disp, MotionNet; flow frozen): ``lambda_st l_st + lambda_rig l_rig^1`` with
  ``M1 = 0``, depth ``D1 = B fx / d``, pose ``T12``.
* **stereo** (PWC-Disp alone, one stereo pair: ``udf adapt LEFT --right RIGHT``): stage 2's
  stereo term ``lambda_st l_st`` without the rigid one, which needs a second frame.
* **stage 3** (everything): ``l_opt-ph + lambda_sm l_opt-sm + lambda_st l_st + lambda_rig l_rig +
  lambda_con l_con`` with the refined pose ``T'12`` and the motion mask ``M1``.

Also which networks each stage trains (:func:`trainable_networks`, :func:`set_trainable`) and
whether the device computes bfloat16 in hardware (:func:`native_bf16`).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable, Mapping

import torch
from torch import Tensor, nn

from .. import losses
from ..models.networks import TRAINED, Networks
from ..pipeline import STAGE_PLANS, Figure2Plan, run_figure2
from ..train_config import STAGES, TrainConfig
from .options import ImagePyramids, add_option_terms, depth_gate, stereo_census_term

__all__ = ["trainable_networks", "set_trainable", "native_bf16", "stage_plan",
           "stage1_objective", "stage2_objective", "stage3_objective", "STEREO_PLAN",
           "stereo_objective", "compute_stage_loss",
           "StageObjective"]

Batch = Mapping[str, Tensor]
Terms = dict[str, Tensor]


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


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` runs bfloat16 matrix products in hardware: CUDA with bf16 support, or
    a CPU with AVX512-BF16 or AMX tiles. Elsewhere bf16 autocast is emulated and slower than
    float32, so ``runtime.bf16_stages`` (:class:`udf_lib.train_config.RuntimeConfig`) leaves
    such devices in float32 (``--bf16`` still forces it)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        return any(getattr(torch.cpu, name, lambda: False)()
                   for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"))
    return False


def stage_plan(stage: int, config: TrainConfig, device: torch.device) -> Figure2Plan:
    """What stage ``stage`` computes of Figure 2 (:data:`udf_lib.pipeline.STAGE_PLANS`), with
    the config's alignment settings and bf16 choice; stage 2 also computes ``F12`` where the
    depth gate compares the rigid flow with it."""
    plan = replace(STAGE_PLANS[stage], selection=config.alignment.selection,
                   iterations=config.alignment.iterations,
                   bf16=config.uses_bf16(stage, native_bf16(device)))
    if stage == 2 and config.options.rigid_depth_gate:
        plan = replace(plan, flows="both")
    return plan


def stage1_objective(nets: Networks, batch: Batch, config: TrainConfig) -> tuple[Tensor, Terms]:
    """Stage 1, PWC-Flow alone: ``l_opt-ph + lambda_sm l_opt-sm`` of ``F12``, masked by ``O1``
    from ``F21`` (:func:`udf_lib.losses.stage1_loss`)."""
    out = run_figure2(nets, batch, stage_plan(1, config, batch["L1"].device))
    img = ImagePyramids.of(batch, right=False)
    total, terms = losses.stage1_loss(img.left1, img.left2, out.flow12, out.visible1,
                                      config.loss)
    return add_option_terms(1, total, terms, out, img, None, config)


def stage2_objective(nets: Networks, batch: Batch, config: TrainConfig) -> tuple[Tensor, Terms]:
    """Stage 2, PWC-Disp and MotionNet (flow frozen): ``lambda_st l_st + lambda_rig l_rig^1``
    with ``M1 = 0`` (:func:`udf_lib.losses.stage2_loss`)."""
    out = run_figure2(nets, batch, stage_plan(2, config, batch["L1"].device))
    img = ImagePyramids.of(batch)
    depth1, gate = depth_gate(config, img, out, out.T12)
    total, terms = losses.stage2_loss(img.left1, img.right1, img.left2, out.disp1, depth1,
                                      out.K, out.T12, out.visible1, config.loss)
    terms.update(gate)
    return add_option_terms(2, total, terms, out, img, depth1, config)


def stage3_objective(nets: Networks, batch: Batch, config: TrainConfig) -> tuple[Tensor, Terms]:
    """Stage 3, everything: ``l_opt-ph + lambda_sm l_opt-sm + lambda_st l_st + lambda_rig l_rig
    + lambda_con l_con`` with the refined pose ``T'12`` of the rigid alignment module and the
    motion mask ``M1`` (:func:`udf_lib.losses.stage3_loss`)."""
    out = run_figure2(nets, batch, stage_plan(3, config, batch["L1"].device))
    img = ImagePyramids.of(batch)
    depth1, gate = depth_gate(config, img, out, out.T12_refined)
    total, terms = losses.stage3_loss(img.left1, img.right1, img.left2, out.flow12, out.disp1,
                                      depth1, out.K, out.T12, out.T12_refined, out.visible1,
                                      config.loss)
    terms.update(gate)
    return add_option_terms(3, total, terms, out, img, depth1, config)


#: What :func:`stereo_objective` computes of Figure 2: both disparities of ``(L1, R1)``.
STEREO_PLAN = Figure2Plan(flows="none", disparities="both", pose=False,
                          trainable=frozenset({"disp"}))


def stereo_objective(nets: Networks, batch: Batch, config: TrainConfig) -> tuple[Tensor, Terms]:
    """PWC-Disp on one stereo pair ``(L1, R1)``: ``lambda_st l_st``, stage 2's stereo term
    (:func:`udf_lib.losses.stereo_loss`: reconstruction, smoothness, left-right consistency),
    plus ``options.stereo_census_weight`` times its census term where set. ``batch`` needs
    only ``L1`` and ``R1``."""
    plan = replace(STEREO_PLAN, bf16=config.uses_bf16(2, native_bf16(batch["L1"].device)))
    out = run_figure2(nets, batch, plan)
    img = ImagePyramids(losses.image_pyramid(batch["L1"]), losses.image_pyramid(batch["R1"]), [])
    st, terms = losses.stereo_loss(img.left1, img.right1, out.disp1, config.loss)
    total = config.loss.lambda_st * st
    terms = {"st": st, **terms}
    if config.options.stereo_census_weight > 0:
        census = stereo_census_term(img, out.disp1)
        total = total + config.options.stereo_census_weight * census
        terms["st_census"] = census
    terms["total"] = total
    return total, terms


#: Each stage's objective ``(nets, batch, config) -> (total, terms)``.
STAGE_OBJECTIVES: Mapping[int, Callable[[Networks, Batch, TrainConfig], tuple[Tensor, Terms]]] \
    = {1: stage1_objective, 2: stage2_objective, 3: stage3_objective}


def compute_stage_loss(nets: Networks, batch: Batch, stage: int, config: TrainConfig
                       ) -> tuple[Tensor, Terms]:
    """The loss of one training step of stage 1, 2 or 3 (:data:`STAGE_OBJECTIVES`).

    Args:
        nets: the three networks (a network the stage does not train runs under ``no_grad``).
        batch: ``L1, R1, L2, R2`` ``(B, 3, H, W)`` on the networks' device, ``K`` ``(B, 3, 3)``
            at ``H x W``, ``baseline`` ``(B,)`` metres; ``H, W`` divisible by 8.
        stage: 1, 2 or 3.
        config: loss weights (``config.loss``), alignment settings and options.

    Returns:
        ``(total, terms)``: the scalar loss and every unweighted term of
        :func:`~udf_lib.losses.stage1_loss` etc., plus those of the options
        (:func:`~udf_lib.train.options.add_option_terms`) and ``depth_gate`` where enabled.
    """
    if stage not in STAGES:
        raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
    return STAGE_OBJECTIVES[stage](nets, batch, config)


class StageObjective(nn.Module):
    """``forward(batch) -> (total, terms)`` = :func:`compute_stage_loss` of ``nets``: the module
    that DistributedDataParallel wraps (its forward must be the whole step's forward)."""

    def __init__(self, nets: Networks, stage: int, config: TrainConfig) -> None:
        super().__init__()
        self.nets, self.stage, self.config = nets, stage, config

    def forward(self, batch: Batch) -> tuple[Tensor, Terms]:
        return compute_stage_loss(self.nets, batch, self.stage, self.config)
