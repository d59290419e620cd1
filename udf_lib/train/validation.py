"""Validation during training: the KITTI 2015 metrics of a stage's networks on a held-out folder,
the score that chooses ``best.pt``, the learning diagnostics, and the picture of one pair.
"""
from __future__ import annotations

import math
import os
from typing import Any, Mapping, Union

import numpy as np
import torch

from ..models.networks import TRAINED, Networks
from ..evaluate import ModelPredictor, ZeroPredictor, evaluate_kitti2015, networks_predictor
from ..evaluate.diagnostics import disparity_diagnostics, epe_vs_zero, flow_diagnostics
from ..train_config import VAL_METRICS, TrainConfig
from ..viz import disparity_to_color, flow_to_color, mask_overlay, to_numpy_image

__all__ = ["validation_score", "stage_predictor", "DIAGNOSED_STAGES", "DISP_DIAGNOSED_STAGES", "zero_flow_metrics",
           "validate", "diagnosis_line", "validation_picture"]

PathLike = Union[str, os.PathLike]


def validation_score(stage: int, metrics: Mapping[str, float]) -> float:
    """The stage's validation score (lower is better): the sum of :data:`VAL_METRICS`; infinite
    when that sum is not a number (a diverged network must never become ``best.pt``)."""
    score = float(sum(metrics[k] for k in VAL_METRICS[stage]))
    return score if math.isfinite(score) else math.inf


def stage_predictor(nets: Networks, stage: int, config: TrainConfig,
                    device: torch.device) -> ModelPredictor:
    """The predictor that validates stage ``stage``: :func:`udf_lib.evaluate.networks_predictor`
    of the networks trained so far, with the rigid alignment in stage 3 (as evaluation runs
    it)."""
    return networks_predictor(nets, set().union(*(TRAINED[s] for s in range(1, stage + 1))),
                              config, align=stage == 3, device=device, name=f"stage {stage}")


#: Stages whose validation adds the learning diagnostics (the stages that train the flow).
DIAGNOSED_STAGES = (1, 3)
#: Stages whose validation adds ``disp.right_use`` (the stages that train the disparity).
DISP_DIAGNOSED_STAGES = (2, 3)


def zero_flow_metrics(val_root: PathLike, config: TrainConfig) -> dict[str, float]:
    """The metrics of zero flow (and zero disparity) on ``val_root`` at ``config.data.size``: the
    reference of :func:`validate`'s ``flow.epe_noc_vs_zero``."""
    return evaluate_kitti2015(ZeroPredictor(), val_root, size=config.data.size, progress=False)


def validate(nets: Networks, stage: int, config: TrainConfig, val_root: PathLike,
             device: torch.device, zero: Mapping[str, float] | None = None
             ) -> dict[str, float]:
    """Every KITTI 2015 metric of the stage's networks on ``val_root`` at ``config.data.size``
    (:func:`~udf_lib.evaluate.evaluate_kitti2015`), plus ``score``
    (:func:`validation_score`). The networks are back in training mode afterwards.

    In the stages that train the flow (:data:`DIAGNOSED_STAGES`) also the learning diagnostics
    of :mod:`udf_lib.evaluate.diagnostics`: ``flow.mag_pred``, ``flow.mag_true``,
    ``flow.grad_fraction`` and, given ``zero`` (:func:`zero_flow_metrics`),
    ``flow.epe_noc_vs_zero``."""
    predictor = stage_predictor(nets, stage, config, device)
    metrics = evaluate_kitti2015(predictor, val_root, size=config.data.size, progress=False)
    if stage in DIAGNOSED_STAGES:
        metrics.update(flow_diagnostics(predictor, val_root, config.data.size))
        if zero is not None:
            metrics["flow.epe_noc_vs_zero"] = epe_vs_zero(metrics, zero)
    if stage in DISP_DIAGNOSED_STAGES and nets.disp is not None:
        disp_only = ModelPredictor(disp_net=nets.disp, size=config.data.size, device=device,
                                   name=f"stage {stage} disparity")
        metrics.update(disparity_diagnostics(disp_only, val_root, config.data.size))
    nets.train()
    metrics["score"] = validation_score(stage, metrics)
    return metrics


def diagnosis_line(metrics: Mapping[str, float]) -> str:
    """The diagnostics of :func:`validate` in words (empty when there are none)."""
    parts = []
    if "flow.epe_noc_vs_zero" in metrics:
        parts.append(f"EPE-noc {metrics['flow.epe_noc_vs_zero']:.2f} of zero flow's")
    if "flow.mag_pred" in metrics:
        parts.append(f"|F| predicted {metrics['flow.mag_pred']:.2f} px vs true "
                     f"{metrics['flow.mag_true']:.2f} px")
    if "flow.grad_fraction" in metrics:
        parts.append(f"photometric gradient on {100 * metrics['flow.grad_fraction']:.0f}% of "
                     f"pixels")
    if "disp.right_use" in metrics:
        parts.append(f"disparity's use of the right image {metrics['disp.right_use']:.2f} "
                     f"(1: matches, 0: layout only)")
    return "; ".join(parts)


def _grey(h: int, w: int) -> np.ndarray:
    return np.full((h, w, 3), 128, np.uint8)


def validation_picture(nets: Networks, stage: int, config: TrainConfig,
                       sample: Mapping[str, Any], device: torch.device) -> np.ndarray:
    """A 2 x 2 uint8 RGB picture of validation pair ``sample`` (a collated
    :class:`Kitti2015Eval` batch of one): ``L1``, the flow, the left disparity and the motion
    mask over ``L1`` (grey where the stage predicts no such thing yet)."""
    rows = stage_predictor(nets, stage, config, device).predict(sample)
    nets.train()
    main = rows[""]
    image = to_numpy_image(sample["L1"][0])
    h, w = image.shape[:2]
    flow = flow_to_color(main.flow[0].cpu()) if main.flow is not None else _grey(h, w)
    disp = disparity_to_color(main.disp[0, 0].cpu()) if main.disp is not None else _grey(h, w)
    mask = (mask_overlay(image, main.mask[0, 0].cpu(), (255, 0, 0))
            if main.mask is not None else _grey(h, w))
    return np.concatenate([np.concatenate([image, flow], 1), np.concatenate([disp, mask], 1)], 0)
