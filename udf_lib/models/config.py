"""Configurations of the three networks, with the presets ``paper`` and ``tutorial``.

``paper`` is exactly the original code's network (``docs/original_code_notes.md`` §1; the paper itself
only says "follows PWC-Net"). ``tutorial`` keeps the same architecture but is small enough to train
on a 2-core laptop CPU at 416 x 128 (half the paper's resolution):

* ``width = 0.375`` on every layer;
* five pyramid levels instead of six, so that the coarsest level is 13 x 4 at 416 x 128, as the
  paper's is at 832 x 256 (decoders at levels 5..2, context net at level 2, outputs x 4 as the
  original);
* two changes that make it start learning within a few hundred steps instead of thousands:
  He initialisation (``weight_init='kaiming'``) and centred features in the cost volume
  (``centre_features``). Each alone was not enough: in the supervised smoke test of
  ``tests/models/test_models.py`` neither learned anything in 300 steps, both together did.

The measured sizes and speeds are in :mod:`udf_lib.models`.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Literal, TypeVar, Union

__all__ = ["PWCConfig", "PWCFlowConfig", "PWCDispConfig", "MotionNetConfig", "PRESETS",
           "resolve_config", "scaled"]

#: The preset names every network accepts.
PRESETS = ("paper", "tutorial")

Resize = Literal["half_pixel", "tf_legacy"]


def scaled(channels: int, width: float) -> int:
    """Channel count ``channels`` times the width multiplier, rounded, at least 4."""
    return max(4, int(round(channels * width)))


@dataclass(frozen=True)
class PWCConfig:
    """Size of a PWC network (shared by PWC-Flow and PWC-Disp). Defaults are the original code's.

    Attributes:
        pyramid_channels: output channels of feature-pyramid levels 1, 2, ... (stride 2, 4, ...).
        num_levels: pyramid levels built; the coarsest decoder runs at level ``num_levels``
            (stride ``2 ** num_levels``), so inputs are resized to a multiple of that.
        finest_level: last level decoded (original: 2, stride 4). The context network refines the
            flow there, and the four outputs come from levels ``finest_level .. finest_level + 3``,
            each upsampled by ``2 ** finest_level`` (so output ``s`` is at stride ``2 ** s``).
        decoder_channels: the five 3x3 convs of every decoder (original layout, each conv sees
            the outputs of the two before it).
        context_channels, context_dilations: the dilated context network's 3x3 convs.
        width: multiplier on every channel count above.
        search_radius: cost-volume radius ``d`` in pixels of the level (original: 4).
        leaky_slope: negative slope of the leaky ReLU after every conv but the predictions (0.1).
        weight_init: initialisation of the hidden convs (biases zero): ``'xavier'`` (uniform, the
            original's) or ``'kaiming'`` (He-uniform for the leaky ReLU). With Xavier the features
            shrink about 3x per pyramid level, so the (quadratic) cost volume at level 3 is about
            1e-5 of its level-1 size at the start and the network takes many thousand steps to
            start using it; He keeps it at the scale of the features.
        centre_features: subtract from each feature map its per-channel spatial mean before the
            cost volume (not in the original). The rectified features share a large constant
            part, which dominates the raw dot products: the cost volume of a random network then
            hardly changes with the offset, and supervised training on shifted textures makes no
            progress in 500 steps; centred, it learns within a few hundred.
        normalize_features: then divide both maps by one scale per sample, the root mean square
            of the two (centred: their standard deviation) over channels, rows and columns
            (UFlow, Jonschkowski et al. 2020; not in the original): the cost volume becomes a
            correlation of unit-scale features and no longer grows or shrinks with the
            features' magnitude as they train.
        prediction_gain: gain of the Xavier-uniform initialisation of the flow-prediction convs.
            1.0 is the original's; a small value starts the network near zero flow.
        resize: bilinear upsampling of flows. ``'half_pixel'`` is PyTorch's
            ``align_corners=False``; ``'tf_legacy'`` is TF1 ``resize_bilinear`` (``src = dst *
            in / out``), as the original code; they differ by a sub-pixel shift.
    """

    pyramid_channels: tuple[int, ...] = (16, 32, 64, 96, 128, 192)
    num_levels: int = 6
    finest_level: int = 2
    decoder_channels: tuple[int, int, int, int, int] = (128, 128, 96, 64, 32)
    context_channels: tuple[int, ...] = (128, 128, 128, 96, 64, 32)
    context_dilations: tuple[int, ...] = (1, 2, 4, 8, 16, 1)
    width: float = 1.0
    search_radius: int = 4
    leaky_slope: float = 0.1
    weight_init: Literal["xavier", "kaiming"] = "xavier"
    centre_features: bool = False
    normalize_features: bool = False
    prediction_gain: float = 1.0
    resize: Resize = "half_pixel"

    def __post_init__(self) -> None:
        name = type(self).__name__
        if len(self.pyramid_channels) < self.num_levels:
            raise ValueError(f"{name}: num_levels={self.num_levels} needs that many "
                             f"pyramid_channels, got {len(self.pyramid_channels)}")
        if not 1 <= self.finest_level or self.finest_level + 3 > self.num_levels:
            raise ValueError(f"{name}: the four outputs need levels finest_level .. "
                             f"finest_level + 3 <= num_levels, got finest_level="
                             f"{self.finest_level}, num_levels={self.num_levels}")
        if len(self.decoder_channels) != 5:
            raise ValueError(f"{name}: decoder_channels must have 5 entries, got "
                             f"{self.decoder_channels}")
        if len(self.context_channels) != len(self.context_dilations):
            raise ValueError(f"{name}: context_channels and context_dilations differ in length")
        if self.width <= 0 or self.search_radius < 1 or self.prediction_gain <= 0:
            raise ValueError(f"{name}: width, search_radius and prediction_gain must be > 0")
        if self.weight_init not in ("xavier", "kaiming"):
            raise ValueError(f"{name}: weight_init must be 'xavier' or 'kaiming', got "
                             f"{self.weight_init!r}")
        if self.resize not in ("half_pixel", "tf_legacy"):
            raise ValueError(f"{name}: resize must be 'half_pixel' or 'tf_legacy', got "
                             f"{self.resize!r}")

    @property
    def multiple(self) -> int:
        """Inputs are resized to the nearest multiple of this (the coarsest level's stride,
        :func:`~udf_lib.models.pwc.fitted_size`)."""
        return 2 ** self.num_levels

    def channels(self, values: tuple[int, ...]) -> tuple[int, ...]:
        """``values`` scaled by :attr:`width`."""
        return tuple(scaled(c, self.width) for c in values)


@dataclass(frozen=True)
class PWCFlowConfig(PWCConfig):
    """PWC-Flow size. ``paper`` = the defaults; ``tutorial``: see the module docstring."""

    @classmethod
    def preset(cls, name: str) -> "PWCFlowConfig":
        if name == "paper":
            return cls()
        if name == "tutorial":
            # prediction_gain 0.1: flows start near zero (a random start is worse than zero
            # flow: EPE-noc 8.10 vs 6.77 on data_samples/kitti2015, benchmarks/convergence.py).
            return cls(width=0.375, num_levels=5, weight_init="kaiming", centre_features=True,
                       prediction_gain=0.1)
        raise ValueError(f"PWCFlowConfig: unknown preset {name!r}, expected one of {PRESETS}")


@dataclass(frozen=True)
class PWCDispConfig(PWCConfig):
    """PWC-Disp size (horizontal search only). Same presets as :class:`PWCFlowConfig`."""

    @classmethod
    def preset(cls, name: str) -> "PWCDispConfig":
        flow = PWCFlowConfig.preset(name)
        return cls(**{f.name: getattr(flow, f.name) for f in fields(flow)})


@dataclass(frozen=True)
class MotionNetConfig:
    """MotionNet size (original ``nets/pose_net.py``): seven blocks of a stride-2 and a stride-1
    conv with ReLU, a linear 1x1 conv to 6 channels and a spatial mean.

    Attributes:
        channels: output channels of the seven blocks.
        kernels: kernel size of each block's two convs.
        width: multiplier on ``channels``.
        rotation_scale: factor on the three rotation outputs (original: 0.01; SfMLearner scales
            all six).
    """

    channels: tuple[int, ...] = (16, 32, 64, 128, 256, 256, 256)
    kernels: tuple[int, ...] = (7, 5, 3, 3, 3, 3, 3)
    width: float = 1.0
    rotation_scale: float = 0.01

    def __post_init__(self) -> None:
        if len(self.channels) != len(self.kernels) or not self.channels:
            raise ValueError("MotionNetConfig: channels and kernels must be non-empty and of "
                             "equal length")
        if self.width <= 0 or any(k % 2 == 0 for k in self.kernels):
            raise ValueError("MotionNetConfig: width must be > 0 and kernels odd")

    @classmethod
    def preset(cls, name: str) -> "MotionNetConfig":
        if name == "paper":
            return cls()
        if name == "tutorial":
            return cls(width=0.5)
        raise ValueError(f"MotionNetConfig: unknown preset {name!r}, expected one of {PRESETS}")

    @property
    def stride(self) -> int:
        return 2 ** len(self.channels)


C = TypeVar("C", PWCFlowConfig, PWCDispConfig, MotionNetConfig)


def resolve_config(preset: Union[str, C, None], config_type: type[C], **overrides: object) -> C:
    """A config from a preset name or a config object, with optional field overrides.

    Raises ``TypeError`` when ``preset`` is a config of another network.
    """
    if preset is None:
        preset = "tutorial"
    if isinstance(preset, str):
        config = config_type.preset(preset)
    elif isinstance(preset, config_type):
        config = preset
    else:
        raise TypeError(f"preset must be one of {PRESETS} or a {config_type.__name__}, got "
                        f"{type(preset).__name__}")
    return replace(config, **overrides) if overrides else config
