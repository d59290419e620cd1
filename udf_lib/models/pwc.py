"""The PWC machinery shared by PWC-Flow and PWC-Disp: pyramid, warping, cost volume.

Sun et al. (2018) PWC-Net, in the variant of the original UnDepthflow code
(``docs/original_code_notes.md`` §1.1-1.6):

* :class:`FeaturePyramid`: per level two 3x3 convs (stride 2, then 1), leaky ReLU 0.1;
* :class:`Decoder`: five 3x3 convs, each on the outputs of the two convs before it, then a linear
  3x3 prediction; it also returns its last hidden layer as the context feature;
* :class:`ContextNetwork`: dilated 3x3 convs refining the finest flow (residual);
* :class:`CoarseToFine`: from the coarsest level down, upsample the flow x 2 (values x 2), warp the
  second image's features with it (:func:`udf_lib.warp.backward_warp`, border padding), build the
  cost volume, predict a residual flow.

Flows are ``(B, 2, h, w)`` in pixels of their own resolution, channel 0 horizontal. Inputs of any
size are resized (bilinear) to the nearest multiple of the coarsest stride (:func:`fitted_size`)
and the outputs resized back, their values scaled to pixels of the input (as PWC-Net's own code
does, with the nearest instead of the next multiple). Padding instead moves the image's border
away from the network's: the convolutions' zero padding lets a network trained at one height
learn where the top (sky) and the bottom (road) of the image are, and 28 replicated rows below a
416 x 132 input raised the tutorial stage-1 EPE-all on data_samples/kitti2015 from 4.69 to 5.35
px (4.67 resized; 28 replicated columns right of a 420 x 128 input: 4.71). Output scale ``s`` has
size ``(H // 2**s, W // 2**s)``, the size of ``s`` rounds of 2x2 average pooling (the original's
area resize), see :func:`output_sizes`.
"""
from __future__ import annotations

from typing import Literal, Optional

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..warp import backward_warp
from .config import PWCConfig
from .cost_volume import cost_volume

__all__ = ["conv", "prediction_conv", "init_weights", "FeaturePyramid", "Decoder",
           "ContextNetwork", "CoarseToFine", "resize_flow", "normalized_features", "fitted_size",
           "fit_to_multiple", "output_sizes", "check_images", "count_parameters", "NUM_SCALES"]

#: Number of output scales (s0 .. s3), as the losses use.
NUM_SCALES = 4

Sign = Optional[Literal["negative", "positive"]]


def conv(in_channels: int, out_channels: int, stride: int = 1, dilation: int = 1,
         slope: float = 0.1, kernel: int = 3) -> nn.Sequential:
    """``kernel x kernel`` conv (same padding) followed by a leaky ReLU of slope ``slope``."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, kernel, stride, padding=dilation * (kernel // 2),
                  dilation=dilation),
        nn.LeakyReLU(slope))


def prediction_conv(in_channels: int, out_channels: int, gain: float = 1.0) -> nn.Conv2d:
    """Linear 3x3 prediction conv, Xavier-uniform with ``gain`` (weights scaled by ``gain``)."""
    layer = nn.Conv2d(in_channels, out_channels, 3, padding=1)
    nn.init.xavier_uniform_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


def init_weights(module: nn.Module, scheme: str = "xavier", slope: float = 0.1) -> None:
    """Initialise every conv of ``module`` but those marked ``_keep_init`` (the prediction
    convs): zero biases and ``scheme`` weights, ``'xavier'`` (Xavier-uniform, the original's
    TF-slim default) or ``'kaiming'`` (He-uniform for a leaky ReLU of ``slope``, which keeps the
    activations' variance from layer to layer instead of shrinking it about 3x per pyramid level)."""
    if scheme not in ("xavier", "kaiming"):
        raise ValueError(f"init_weights: scheme must be 'xavier' or 'kaiming', got {scheme!r}")
    for m in module.modules():
        if isinstance(m, nn.Conv2d) and not getattr(m, "_keep_init", False):
            if scheme == "xavier":
                nn.init.xavier_uniform_(m.weight)
            else:
                nn.init.kaiming_uniform_(m.weight, a=slope, nonlinearity="leaky_relu")
            nn.init.zeros_(m.bias)


class FeaturePyramid(nn.Module):
    """Feature pyramid: ``(B, 3, H, W)`` -> list of level ``l = 1 .. L`` features
    ``(B, channels[l-1], H / 2**l, W / 2**l)`` (``H``, ``W`` multiples of ``2**L``)."""

    def __init__(self, channels: tuple[int, ...], slope: float = 0.1, in_channels: int = 3,
                 init: str = "xavier") -> None:
        super().__init__()
        levels = []
        for c in channels:
            levels.append(nn.Sequential(conv(in_channels, c, 2, slope=slope),
                                        conv(c, c, 1, slope=slope)))
            in_channels = c
        self.levels = nn.ModuleList(levels)
        init_weights(self, init, slope)

    def forward(self, x: Tensor) -> list[Tensor]:
        features = []
        for level in self.levels:
            x = level(x)
            features.append(x)
        return features


class Decoder(nn.Module):
    """Per-level flow decoder of the original code (``optical_flow_decoder_dc``).

    ``c1 = conv(x)``, ``c2 = conv(c1)``, ``c3 = conv([c1, c2])``, ``c4 = conv([c2, c3])``,
    ``c5 = conv([c3, c4])``, ``out = linear conv([c4, c5])``. Returns ``(out, c5)``:
    ``(B, out_channels, h, w)`` and the ``(B, channels[4], h, w)`` context feature.
    """

    def __init__(self, in_channels: int, channels: tuple[int, ...], out_channels: int,
                 slope: float = 0.1, gain: float = 1.0) -> None:
        super().__init__()
        c1, c2, c3, c4, c5 = channels
        self.c1 = conv(in_channels, c1, slope=slope)
        self.c2 = conv(c1, c2, slope=slope)
        self.c3 = conv(c1 + c2, c3, slope=slope)
        self.c4 = conv(c2 + c3, c4, slope=slope)
        self.c5 = conv(c3 + c4, c5, slope=slope)
        self.out = prediction_conv(c4 + c5, out_channels, gain)
        self.out._keep_init = True

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        x1 = self.c1(x)
        x2 = self.c2(x1)
        x3 = self.c3(torch.cat([x1, x2], 1))
        x4 = self.c4(torch.cat([x2, x3], 1))
        x5 = self.c5(torch.cat([x3, x4], 1))
        return self.out(torch.cat([x4, x5], 1)), x5


class ContextNetwork(nn.Module):
    """Dilated context network (original ``context_net``): 3x3 convs with the given dilations and
    leaky ReLU, then a linear 3x3 prediction. ``(B, in, h, w)`` -> ``(B, out_channels, h, w)``
    residual added to the finest flow."""

    def __init__(self, in_channels: int, channels: tuple[int, ...], dilations: tuple[int, ...],
                 out_channels: int, slope: float = 0.1, gain: float = 1.0) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for c, d in zip(channels, dilations):
            layers.append(conv(in_channels, c, dilation=d, slope=slope))
            in_channels = c
        pred = prediction_conv(in_channels, out_channels, gain)
        pred._keep_init = True
        layers.append(pred)
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


def _resize_bilinear(x: Tensor, size: tuple[int, int], span: tuple[float, float],
                     mode: str) -> Tensor:
    """Bilinear resize of ``(..., h, w)`` to ``size = (H, W)`` where the input covers ``span``
    output pixels (``span = size`` maps the whole input onto the whole output; a larger span
    leaves the input's last part beyond the output, as 2x2 pooling of an odd size drops its last
    row). ``'half_pixel'`` samples input position ``(i + 0.5) h / span - 0.5`` (clamped at 0,
    PyTorch's ``align_corners=False``), ``'tf_legacy'`` position ``i h / span`` (TF1
    ``resize_bilinear``); both clamp at the last input pixel."""
    h, w = x.shape[-2:]

    def axis(n_in: int, n_out: int, extent: float) -> tuple[Tensor, Tensor, Tensor]:
        dtype = torch.promote_types(x.dtype, torch.float32)
        dst = torch.arange(n_out, device=x.device, dtype=dtype)
        src = dst * (n_in / extent) if mode == "tf_legacy" else \
            ((dst + 0.5) * (n_in / extent) - 0.5).clamp(min=0.0)
        i0 = src.floor().long().clamp(max=n_in - 1)
        i1 = (i0 + 1).clamp(max=n_in - 1)
        return i0, i1, (src - i0.to(dtype)).to(x.dtype)

    y0, y1, fy = axis(h, size[0], span[0])
    x0, x1, fx = axis(w, size[1], span[1])
    rows = x[..., y0, :] * (1 - fy)[:, None] + x[..., y1, :] * fy[:, None]
    return rows[..., x0] * (1 - fx) + rows[..., x1] * fx


def resize_flow(flow: Tensor, size: tuple[int, int], mode: str = "half_pixel",
                span: tuple[float, float] | None = None) -> Tensor:
    """Bilinear resize of a ``(B, 2, h, w)`` flow in pixels to ``size = (H, W)``, its values
    scaled to pixels of the new resolution (``u * W / w``, ``v * H / h``).

    ``mode``: ``'half_pixel'`` (``F.interpolate(align_corners=False)``) or ``'tf_legacy'``.
    ``span``: the ``(H', W')`` output pixels (fractional allowed) that the whole input covers,
    default ``size``; the values are then scaled by ``W' / w``, ``H' / h``.
    """
    if mode not in ("half_pixel", "tf_legacy"):
        raise ValueError(f"resize_flow: mode must be 'half_pixel' or 'tf_legacy', got {mode!r}")
    h, w = flow.shape[-2:]
    if span is None or tuple(float(s) for s in span) == tuple(float(s) for s in size):
        span = (float(size[0]), float(size[1]))
        if mode == "half_pixel":
            out = F.interpolate(flow, size=size, mode="bilinear", align_corners=False)
        else:
            out = _resize_bilinear(flow, size, span, mode)
    else:
        out = _resize_bilinear(flow, size, span, mode)
    scale = flow.new_tensor([span[1] / w, span[0] / h]).view(1, 2, 1, 1)
    return out * scale


def normalized_features(f1: Tensor, f2: Tensor, eps: float = 1e-16) -> tuple[Tensor, Tensor]:
    """``f1, f2`` ``(B, C, H, W)`` divided by one scale per sample, ``s_b = sqrt((mean(f1_b^2) +
    mean(f2_b^2)) / 2 + eps)``, the means over channels, rows and columns (UFlow's feature
    normalisation; for centred maps ``s_b`` is their standard deviation). The cost volume of
    the results is unchanged when both inputs are multiplied by a positive number."""
    var = 0.5 * (f1.pow(2).mean(dim=(1, 2, 3), keepdim=True)
                 + f2.pow(2).mean(dim=(1, 2, 3), keepdim=True))
    scale = torch.sqrt(var + eps)
    return f1 / scale, f2 / scale


def fitted_size(h: int, w: int, multiple: int) -> tuple[int, int]:
    """The network size of an ``h x w`` input: each side rounded to the nearest multiple of
    ``multiple`` (halves up), at least ``multiple``."""
    return tuple(max(multiple, (n + multiple // 2) // multiple * multiple)  # type: ignore
                 for n in (h, w))


def fit_to_multiple(x: Tensor, multiple: int) -> Tensor:
    """Resize ``(B, C, H, W)`` images (bilinear, ``align_corners=False``) to
    :func:`fitted_size`; unchanged when ``H`` and ``W`` are multiples already."""
    size = fitted_size(*x.shape[-2:], multiple)
    if size == tuple(x.shape[-2:]):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def output_sizes(h: int, w: int, num_scales: int = NUM_SCALES) -> list[tuple[int, int]]:
    """Sizes ``(h // 2**s, w // 2**s)`` of the output scales ``s = 0 .. num_scales - 1``."""
    return [(h >> s, w >> s) for s in range(num_scales)]


def check_images(a: Tensor, b: Tensor, names: tuple[str, str], min_size: int) -> None:
    """Raise ``ValueError`` unless ``a`` and ``b`` are ``(B, 3, H, W)`` of one shape, ``H, W >=
    min_size``."""
    for x, name in zip((a, b), names):
        if x.dim() != 4 or x.shape[1] != 3:
            raise ValueError(f"{name} must have shape (B, 3, H, W), got {tuple(x.shape)}")
    if a.shape != b.shape:
        raise ValueError(f"{names[0]} {tuple(a.shape)} and {names[1]} {tuple(b.shape)} differ")
    if min(a.shape[-2:]) < min_size:
        raise ValueError(f"{names[0]}: images must be at least {min_size} pixels high and wide, "
                         f"got {tuple(a.shape[-2:])}")


class CoarseToFine(nn.Module):
    """Coarse-to-fine flow estimation from two feature pyramids (original
    ``construct_model_pwc_full``).

    Level ``L = num_levels``: ``flow_L = dec_L(CV(f1_L, f2_L))``. Levels ``l = L-1 .. finest``:
    ``up = resize_flow(flow_{l+1})`` (x 2), ``f2w = backward_warp(f2_l, up)``,
    ``flow_l = up + dec_l([CV(f1_l, f2w), f1_l, up])``. At the finest level
    ``flow += context([flow, c5])``. With ``config.centre_features`` each map's per-channel mean
    over the image is subtracted before the cost volume, and with ``config.normalize_features``
    both maps are then divided by their joint per-sample scale (:func:`normalized_features`;
    neither is in the original).

    With ``out_channels = 1`` (PWC-Disp) only the horizontal component is predicted and the
    vertical one is zero; ``sign`` clamps the flow after every level (and after the context net):
    ``'negative'`` to ``<= 0``, ``'positive'`` to ``>= 0`` (clamped pixels get no gradient).
    """

    def __init__(self, config: PWCConfig, radius_x: int, radius_y: int, out_channels: int,
                 sign: Sign = None) -> None:
        super().__init__()
        if out_channels not in (1, 2) or sign not in (None, "negative", "positive"):
            raise ValueError("CoarseToFine: out_channels must be 1 or 2 and sign None, "
                             f"'negative' or 'positive', got {out_channels}, {sign!r}")
        self.config = config
        self.radius_x, self.radius_y = radius_x, radius_y
        self.out_channels, self.sign = out_channels, sign
        feat = config.channels(config.pyramid_channels)
        dec = config.channels(config.decoder_channels)
        cv = (2 * radius_x + 1) * (2 * radius_y + 1)
        slope, gain = config.leaky_slope, config.prediction_gain
        self.levels = list(range(config.num_levels, config.finest_level - 1, -1))
        self.decoders = nn.ModuleDict({
            str(l): Decoder(cv if l == config.num_levels else cv + feat[l - 1] + out_channels,
                            dec, out_channels, slope, gain)
            for l in self.levels})
        self.context = ContextNetwork(out_channels + dec[4], config.channels(config.context_channels),
                                      config.context_dilations, out_channels, slope, gain)
        init_weights(self, config.weight_init, slope)

    def _as_flow(self, x: Tensor) -> Tensor:
        if self.sign == "negative":
            x = x.clamp(max=0.0)
        elif self.sign == "positive":
            x = x.clamp(min=0.0)
        return x if self.out_channels == 2 else torch.cat([x, torch.zeros_like(x)], 1)

    def _cost(self, f1: Tensor, f2: Tensor) -> Tensor:
        if self.config.centre_features:
            f1 = f1 - f1.mean(dim=(2, 3), keepdim=True)
            f2 = f2 - f2.mean(dim=(2, 3), keepdim=True)
        if self.config.normalize_features:
            f1, f2 = normalized_features(f1, f2)
        return cost_volume(f1, f2, self.radius_x, self.radius_y)

    def forward(self, feats1: list[Tensor], feats2: list[Tensor]) -> dict[int, Tensor]:
        """Pyramid features (level ``l`` at index ``l - 1``) -> ``{level: (B, 2, h_l, w_l)}`` flow
        in pixels of level ``l``, for levels ``finest .. num_levels``."""
        flows: dict[int, Tensor] = {}
        flow: Optional[Tensor] = None
        for l in self.levels:
            f1, f2 = feats1[l - 1], feats2[l - 1]
            if flow is None:
                x = self._cost(f1, f2)
                residual, hidden = self.decoders[str(l)](x)
                flow = self._as_flow(residual)
            else:
                up = resize_flow(flow, f1.shape[-2:], self.config.resize)
                warped, _ = backward_warp(f2, up.to(f2.dtype))
                x = torch.cat([self._cost(f1, warped), f1,
                               up[:, :self.out_channels].to(f1.dtype)], 1)
                residual, hidden = self.decoders[str(l)](x)
                flow = self._as_flow(up[:, :self.out_channels] + residual)
            flows[l] = flow
        refine = self.context(torch.cat([flow[:, :self.out_channels].to(hidden.dtype), hidden], 1))
        flows[self.levels[-1]] = self._as_flow(flow[:, :self.out_channels] + refine)
        return flows

    def outputs(self, flows: dict[int, Tensor], size: tuple[int, int]) -> list[Tensor]:
        """The four loss scales of an ``(H, W) = size`` input that the network saw resized to
        :func:`fitted_size`: level ``finest + s`` resized to ``output_sizes(*size)[s]`` (values
        to pixels of that scale), finest scale first, ``(B, 2, h_s, w_s)`` each. The whole level
        covers the input's ``H / 2**s`` rows of scale ``s`` (of which 2x2 pooling keeps
        ``H // 2**s``); for a fitted input this is the original's ``2**finest`` upsampling."""
        finest = self.config.finest_level
        H, W = size
        return [resize_flow(flows[finest + s], (h, w), self.config.resize,
                            span=(H / 2 ** s, W / 2 ** s))
                for s, (h, w) in enumerate(output_sizes(H, W))]


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
