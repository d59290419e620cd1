"""The unsupervised losses of the paper ("Unsupervised Losses") and one total per training stage.

Building blocks (each a pure function of tensors at one scale):

* :func:`ssim`, :func:`dssim`: SSIM on 3x3 mean windows, ``C1 = 0.01^2``, ``C2 = 0.03^2``.
* :func:`photometric_loss`: the paper's ``Psi(L1, L~1, O)``, SSIM/L1 mix normalised by the mask.
* :func:`smoothness_loss`: edge-aware second-order smoothness (``l_opt-sm``, and the stereo
  disparity smoothness).
* :func:`stereo_loss`: the stereo loss of Godard et al. as the original code builds it (image
  reconstruction both ways with occlusion masks, disparity smoothness, left-right consistency).
* :func:`rigid_loss`: one term ``Psi(L1, L~1^rig, O1 (1 - M1))`` of ``l_rig``.
* :func:`consistency_loss`: the one-sided ``l_con`` with a stop-gradient on the rigid flow.

Totals, summed (not averaged) over the pyramid scales as in the original code:

* :func:`stage1_loss`: ``l_opt-ph + lambda_sm l_opt-sm`` (PWC-Flow alone);
* :func:`stage2_loss`: ``lambda_st l_st + lambda_rig l_rig^1`` with ``M1 = 0`` (PWC-Disp and
  MotionNet);
* :func:`stage3_loss`: ``l_opt-ph + lambda_sm l_opt-sm + lambda_st l_st + lambda_rig l_rig +
  lambda_con l_con`` (everything).

Inputs over scales are lists, finest first: scale ``s`` has size ``(H / 2^s, W / 2^s)``; flows
and disparities are in pixels of their own scale, intrinsics are those of that scale
(:func:`intrinsics_pyramid`), depths are in metres (:func:`depth_pyramid`). Visibility masks
``O1`` are :func:`udf_lib.warp.occlusion_mask` of the backward flow ``F21`` of that scale.

Every masked mean divides by ``max(sum(mask), EPS)`` (the ``"original"`` photometric style by
``max(mean(O), EPS)``): an all-zero mask gives a zero loss and a zero gradient, never NaN (the
original code divides by ``mean(O)`` with no floor in the temporal terms). Differences between
the paper and the original code are :class:`LossConfig` options; :meth:`LossConfig.original`
selects all of the code's choices.

The package: :mod:`~udf_lib.losses.config` (weights), :mod:`~udf_lib.losses.pyramids`,
:mod:`~udf_lib.losses.photometric` (SSIM, ``Psi``, census), :mod:`~udf_lib.losses.terms`
(smoothness, stereo, rigid, consistency) and :mod:`~udf_lib.losses.totals` (the totals).
"""
from __future__ import annotations

from .config import (CHARBONNIER_EPS, CHARBONNIER_EXPONENT, EPS,
                     ORIGINAL_SMOOTH_FLOW_SCALE, SSIM_C1, SSIM_C2, LossConfig)
from .pyramids import depth_pyramid, image_pyramid, intrinsics_pyramid
from .photometric import (CENSUS_RADIUS, box_mean3, census_distance, census_loss,
                          census_transform, dssim, masked_mean, photometric_loss, ssim)
from .terms import charbonnier, consistency_loss, rigid_loss, smoothness_loss, stereo_loss
from .totals import stage1_loss, stage2_loss, stage3_loss

__all__ = [
    "EPS",
    "SSIM_C1",
    "SSIM_C2",
    "ORIGINAL_SMOOTH_FLOW_SCALE",
    "CHARBONNIER_EXPONENT",
    "CHARBONNIER_EPS",
    "LossConfig",
    "image_pyramid",
    "intrinsics_pyramid",
    "depth_pyramid",
    "masked_mean",
    "box_mean3",
    "ssim",
    "dssim",
    "photometric_loss",
    "smoothness_loss",
    "charbonnier",
    "stereo_loss",
    "rigid_loss",
    "consistency_loss",
    "stage1_loss",
    "stage2_loss",
    "stage3_loss",
    "CENSUS_RADIUS",
    "census_transform",
    "census_loss",
    "census_distance",
]
