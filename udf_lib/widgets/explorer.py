"""The explorer's cheap part (notebook 13), recomputed on every slider move: for the settings, the
rigid alignment, the refined rigid flow, the motion mask ``M1``, the stage-3 loss terms and the
errors against the ground truth."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import torch
from torch import Tensor

from ..alignment import ALIGN_FRACTION
from ..motion_mask import PAPER_DELTA, motion_mask
from ..losses import LossConfig, stage3_loss
from ..pipeline import align as pipeline_align
from ..metrics import flow_errors, moving_fraction_in_region, pose_errors, segmentation_scores
from .explorer_inputs import ExplorerInputs


#: The loss terms of stage 3 in the total, with the setting that weighs each (``None``: 1).
WEIGHTED_TERMS = (("opt_ph", None), ("opt_sm", "lambda_sm"), ("st", "lambda_st"),
                  ("rig", "lambda_rig"), ("con", "lambda_con"))
#: The flows whose errors the explorer shows, and their titles.
FLOW_TITLES = {"optical": "F_opt", "rigid": "F_rig (initial pose)",
               "rigid_refined": "F_rig' (refined pose)"}


@dataclass(frozen=True)
class ExplorerSettings:
    """The explorer's sliders; defaults are the paper's values (``LossConfig``, 25 % region).

    Attributes:
        delta: motion-mask threshold ``delta``, pixels at full resolution.
        fraction: fraction of the visible points in the alignment region ``R``, in ``(0, 1]``.
        lambda_sm, lambda_st, lambda_rig, lambda_con: weights of the stage-3 total.
        alpha: SSIM weight in ``Psi``; beta: edge weight of the smoothness terms.
    """

    delta: float = PAPER_DELTA
    fraction: float = ALIGN_FRACTION
    lambda_sm: float = LossConfig.lambda_sm
    lambda_st: float = LossConfig.lambda_st
    lambda_rig: float = LossConfig.lambda_rig
    lambda_con: float = LossConfig.lambda_con
    alpha: float = LossConfig.alpha
    beta: float = LossConfig.beta

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction <= 1.0:
            raise ValueError(f"ExplorerSettings.fraction must be in (0, 1], got {self.fraction}")
        self.loss_config()

    def loss_config(self) -> LossConfig:
        """The :class:`~udf_lib.losses.LossConfig` of these settings (other options: paper's)."""
        return LossConfig(lambda_sm=float(self.lambda_sm), lambda_st=float(self.lambda_st),
                          lambda_rig=float(self.lambda_rig), lambda_con=float(self.lambda_con),
                          alpha=float(self.alpha), beta=float(self.beta),
                          delta=float(self.delta))


@dataclass
class Alignment:
    """The part of the explorer that depends on the region fraction alone (:func:`align`).

    Attributes:
        fraction: the fraction of the visible points in ``R``.
        T12_refined: ``(1, 4, 4)`` refined pose ``T'12 = dT T12`` (Eq. 4).
        region: ``(1, 1, H, W)`` alignment region ``R``.
        flows: ``"optical"`` ``F_opt``, ``"rigid"`` ``F_rig`` (initial pose) and
            ``"rigid_refined"`` ``F_rig'``, each ``(1, 2, H, W)`` pixels.
        epe: per flow name, ``(H, W)`` end-point error against the ground truth (NaN where the
            ground truth is invalid), pixels.
        flow_metrics: per flow name, :func:`udf_lib.metrics.flow_errors` (``epe_all``,
            ``epe_noc``, ``epe_move``, ``epe_static``, ...).
        moving_in_region: fraction of the moving-car pixels inside ``R`` (NaN without cars).
        pose_errors: ``"initial"`` and ``"refined"``: ``(translation error m, rotation error
            deg)`` against the ground-truth pose.
    """

    fraction: float
    T12_refined: Tensor
    region: Tensor
    flows: dict[str, Tensor]
    epe: dict[str, np.ndarray]
    flow_metrics: dict[str, dict[str, float]]
    moving_in_region: float
    pose_errors: dict[str, tuple[float, float]]


@dataclass
class ExplorerResult:
    """What one setting of the sliders gives (:func:`explore`).

    Attributes:
        settings: the settings used.
        alignment: the rigid alignment with ``settings.fraction`` (:class:`Alignment`).
        motion: ``(1, 1, H, W)`` motion mask ``M1`` at scale 0 (``settings.delta``).
        mask_scores: :func:`udf_lib.metrics.segmentation_scores` of ``M1`` against ``obj_map``.
        terms: the unweighted stage-3 terms (:func:`udf_lib.losses.stage3_loss`), floats.
        weighted: each term of the total times its weight (``opt_ph``, ``opt_sm``, ``st``,
            ``rig``, ``con``); they sum to ``total``.
        total: the stage-3 loss.
    """

    settings: ExplorerSettings
    alignment: Alignment
    motion: Tensor
    mask_scores: dict[str, float]
    terms: dict[str, float]
    weighted: dict[str, float]
    total: float


def flow_hwc(flow: Tensor) -> np.ndarray:
    """``(1, 2, H, W)`` flow as ``(H, W, 2)`` numpy (KITTI's layout)."""
    return flow[0].permute(1, 2, 0).numpy()


@torch.no_grad()
def align(inputs: ExplorerInputs, fraction: float = ALIGN_FRACTION) -> Alignment:
    """The rigid alignment and the flows' errors for one region fraction.

    ``T'12, R`` of the rigid alignment module with that fraction (:func:`udf_lib.pipeline.align`,
    Eq. 3-4);
    ``F_rig = rigid_flow(D1, T12)``, ``F_rig' = rigid_flow(D1, T'12)`` (Eq. 5); end-point errors
    of the three flows and the moving-car pixels inside ``R`` (:mod:`udf_lib.metrics`).
    """
    aligned = pipeline_align(inputs.figure, fraction=fraction)
    T_ref, region = aligned.T12_refined, aligned.region
    flows = {"optical": aligned.flow12[0], "rigid": aligned.rigid_flow(),
             "rigid_refined": aligned.rigid_flow(refined=True)}
    epe, metrics = {}, {}
    for name, f in flows.items():
        e = np.linalg.norm(flow_hwc(f) - inputs.gt_flow, axis=2)
        epe[name] = np.where(inputs.gt_valid_occ, e, np.nan)
        metrics[name] = flow_errors(flow_hwc(f), inputs.gt_flow, inputs.gt_valid_occ,
                                    inputs.gt_valid_noc, inputs.gt_moving)
    errors = {"initial": pose_errors(inputs.figure.T12[:1], inputs.gt_T12[:1]),
              "refined": pose_errors(T_ref[:1], inputs.gt_T12[:1])}
    return Alignment(
        fraction=float(fraction), T12_refined=T_ref, region=region, flows=flows, epe=epe,
        flow_metrics=metrics,
        moving_in_region=moving_fraction_in_region(region[0, 0], inputs.gt_moving),
        pose_errors={k: (float(t[0]), math.degrees(float(r[0]))) for k, (t, r) in errors.items()})


@torch.no_grad()
def loss_terms(inputs: ExplorerInputs, alignment: Alignment, settings: ExplorerSettings
               ) -> dict[str, float]:
    """The unweighted terms of :func:`udf_lib.losses.stage3_loss` over all scales (its dict
    without ``total``), with the refined pose of ``alignment`` and ``delta``, ``alpha``, ``beta``
    of ``settings``; the loss weights do not change them."""
    f = inputs.figure
    _, terms = stage3_loss(inputs.left1, inputs.right1, inputs.left2, f.flow12, f.disp1,
                           f.depth1, f.K, f.T12, alignment.T12_refined, f.visible1,
                           settings.loss_config())
    return {k: float(v) for k, v in terms.items() if k != "total"}


@torch.no_grad()
def explore(inputs: ExplorerInputs, settings: ExplorerSettings = ExplorerSettings(),
            alignment: Alignment | None = None, terms: Mapping[str, float] | None = None
            ) -> ExplorerResult:
    """Everything that the sliders change, from the cached ``inputs``.

    :func:`align` (``settings.fraction``); ``M1 = motion_mask(F_opt, F_rig', O1, delta)`` and its
    segmentation scores against ``obj_map``; :func:`loss_terms`; the weighted total
    ``l_opt-ph + lambda_sm l_opt-sm + lambda_st l_st + lambda_rig l_rig + lambda_con l_con``.

    Args:
        inputs: the pair's cached estimates.
        settings: the sliders.
        alignment, terms: results of :func:`align` and :func:`loss_terms` for these settings,
            when already known (the widget memoises them); computed when None.
    """
    if alignment is None:
        alignment = align(inputs, settings.fraction)
    elif alignment.fraction != settings.fraction:
        raise ValueError(f"alignment was computed for fraction {alignment.fraction}, the "
                         f"settings have {settings.fraction}")
    terms = dict(loss_terms(inputs, alignment, settings) if terms is None else terms)
    motion = motion_mask(inputs.figure.flow12[0], alignment.flows["rigid_refined"],
                         inputs.figure.visible1[0], settings.delta)
    weighted = {k: terms[k] * (1.0 if w is None else float(getattr(settings, w)))
                for k, w in WEIGHTED_TERMS}
    return ExplorerResult(settings=settings, alignment=alignment, motion=motion,
                          mask_scores=segmentation_scores(motion[0, 0], inputs.gt_moving),
                          terms=terms, weighted=weighted, total=sum(weighted.values()))


def format_terms(result: ExplorerResult) -> str:
    """One line: the stage-3 total and each weighted term (``weight x value``)."""
    s = result.settings
    parts = [f"{1.0 if w is None else getattr(s, w):g} x {k} {result.terms[k]:.4f}"
             for k, w in WEIGHTED_TERMS]
    return f"stage-3 loss {result.total:.4f} = " + " + ".join(parts)
