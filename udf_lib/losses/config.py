"""The constants of the losses and :class:`LossConfig`, their weights and variants (the
paper's defaults; :meth:`LossConfig.original` for the original code's choices)."""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal, Union

from torch import Tensor

from ..motion_mask import PAPER_DELTA, ORIGINAL_DELTA, VISIBLE_THRESHOLD


#: Floor of every normaliser ``sum(mask)``.
EPS = 1e-8
#: SSIM stabilisers (intensities in [0, 1]).
SSIM_C1 = 0.01 ** 2
SSIM_C2 = 0.03 ** 2
#: The original code's flow smoothness equals the paper's formula times 1/40: it smooths
#: ``F / 20`` and averages (instead of sums) the x and y terms.
ORIGINAL_SMOOTH_FLOW_SCALE = 1.0 / 40.0
#: The original code's generalised Charbonnier ``(x^2 + eps^2)^a`` used by its ``l_con``.
CHARBONNIER_EXPONENT = 0.45
CHARBONNIER_EPS = 1e-3

Style = Literal["paper", "original"]
Scalar = Union[float, Tensor]


@dataclass(frozen=True)
class LossConfig:
    """Weights and variants of the losses. Defaults are the paper's
    ``[lambda_sm, lambda_st, lambda_rig, lambda_con, alpha, beta, delta] =
    [10, 1, 10, 0.01, 0.85, 10, 3]``.

    Attributes:
        lambda_sm, lambda_st, lambda_rig, lambda_con: weights of ``l_opt-sm``, ``l_st``,
            ``l_rig``, ``l_con`` in the total.
        alpha: SSIM weight in ``Psi`` (the L1 weight is ``1 - alpha``).
        beta: edge weight in the smoothness, ``exp(-beta |dI|)``.
        delta: motion threshold of ``M1`` in full-resolution pixels (original code: 4).
        visible_threshold: ``O1 >= visible_threshold`` is non-occluded in ``M1`` (code: 0.5).
        stereo_smooth_weight, stereo_lr_weight: weights of the disparity smoothness and the
            left-right consistency inside ``l_st`` (Godard et al.; the original code's 10 and 1).
        photometric: ``"paper"``: ``Psi = sum(e * mask) / sum(mask)`` with the per-pixel error
            ``e`` of SSIM (reflect-padded so every pixel has one) and L1. ``"original"``: SSIM on
            the mask-multiplied images (valid windows), and in ``l_rig`` the normaliser is
            ``mean(O1)`` although the error is multiplied by ``O1 (1 - M1)``.
        smooth_flow_scale: multiplies ``l_opt-sm``; 1 is the paper's formula,
            :data:`ORIGINAL_SMOOTH_FLOW_SCALE` (1/40) the original code.
        consistency_penalty: ``"l1"`` (paper) or ``"charbonnier"`` (code:
            ``(x^2 + 1e-6)^0.45``), both over ``1 - M1`` and averaged over all pixels.
        stereo_scale_weights: ``"paper"`` weighs the disparity smoothness of scale ``s`` by
            ``1 / 2^s``; ``"original"`` reproduces the code, which indexes its 8 terms (4 x, then
            4 y) by ``i = 0..7`` and divides each by ``2^i`` (y terms get 1/16 .. 1/128).
        rig1_depth_gradient: in stage 3, let ``l_rig^1`` (MotionNet pose) also train the depth.
            The paper says ``l_rig^1`` is there to supervise MotionNet; the code stops the depth
            gradient in it (``False``, the default). In stage 2 it always trains both.
    """

    lambda_sm: float = 10.0
    lambda_st: float = 1.0
    lambda_rig: float = 10.0
    lambda_con: float = 0.01
    alpha: float = 0.85
    beta: float = 10.0
    delta: float = PAPER_DELTA
    visible_threshold: float = VISIBLE_THRESHOLD
    stereo_smooth_weight: float = 10.0
    stereo_lr_weight: float = 1.0
    photometric: Style = "paper"
    smooth_flow_scale: float = 1.0
    consistency_penalty: Literal["l1", "charbonnier"] = "l1"
    stereo_scale_weights: Style = "paper"
    rig1_depth_gradient: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not value >= 0.0:
                raise ValueError(f"LossConfig.{f.name} must be a number >= 0, got {value}")
        if not self.alpha <= 1.0:
            raise ValueError(f"LossConfig.alpha must be in [0, 1], got {self.alpha}")
        for name, allowed in (("photometric", ("paper", "original")),
                              ("consistency_penalty", ("l1", "charbonnier")),
                              ("stereo_scale_weights", ("paper", "original"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"LossConfig.{name} must be one of {allowed}, "
                                 f"got {getattr(self, name)!r}")

    @classmethod
    def original(cls) -> "LossConfig":
        """Every choice of the original TensorFlow code (``docs/original_code_notes.md`` section 5)."""
        return cls(delta=ORIGINAL_DELTA, photometric="original",
                   smooth_flow_scale=ORIGINAL_SMOOTH_FLOW_SCALE,
                   consistency_penalty="charbonnier", stereo_scale_weights="original")
