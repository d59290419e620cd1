"""PWC-Disp: stereo disparity from a rectified pair (paper "PWC-Disp"; original
``nets/pwc_disp.py``, ``docs/original_code_notes.md`` §1.7).

The PWC machinery of :mod:`.pwc` with three changes (paper §"Network Architecture"): the cost
volume searches horizontally only (radius 4, 9 channels); only the horizontal flow is predicted
(the vertical component is zero); and the flow's sign is forced by clamping after every level and
after the context net. Two decoder stacks share one feature pyramid: left -> right (flow ``<= 0``:
a left pixel's match lies to its left in the right image) and right -> left (flow ``>= 0``).

Units: disparities are returned in **pixels of their scale**, ``d_L = -flow_x(L -> R)`` and
``d_R = flow_x(R -> L)``, both ``>= 0`` (docs/conventions.md: ``d = u_left - u_right``). The paper's
normalised disparity is ``d / W`` with ``W`` the width of the same scale
(:func:`normalised_disparity`); it is resolution independent, and the original adds ``1e-6`` to it.

One difference from the original: its level-5 decoder also receives the (identically zero)
vertical channel of the up-sampled flow (139 input channels instead of 138); here every decoder
gets the horizontal channel only, which changes nothing but 1152 unused weights.
"""
from __future__ import annotations

from typing import Union

import torch
from torch import Tensor, nn

from .config import PWCDispConfig, resolve_config
from .pwc import CoarseToFine, FeaturePyramid, check_images, fit_to_multiple

__all__ = ["PWCDisp", "normalised_disparity", "disparity_flows"]


def normalised_disparity(disp: Tensor) -> Tensor:
    """Disparity in pixels ``(B, C, h, w)`` -> the paper's normalised disparity ``d / w``
    (a fraction of the image width at that scale)."""
    return disp / disp.shape[-1]


def disparity_flows(disp: Tensor) -> tuple[Tensor, Tensor]:
    """``(B, 2, h, w)`` [left, right] disparities in pixels -> the flows ``(flow_LR, flow_RL)``,
    each ``(B, 2, h, w)``: ``(-d_L, 0)`` takes the left image to the right one and ``(d_R, 0)``
    the right image to the left one (``backward_warp(right, flow_LR)`` reconstructs the left)."""
    if disp.dim() != 4 or disp.shape[1] != 2:
        raise ValueError(f"disp must have shape (B, 2, H, W), got {tuple(disp.shape)}")
    zero = torch.zeros_like(disp[:, :1])
    return torch.cat([-disp[:, :1], zero], 1), torch.cat([disp[:, 1:], zero], 1)


class PWCDisp(nn.Module):
    """Stereo network. ``PWCDisp(preset='tutorial' | 'paper' | PWCDispConfig, **overrides)``.

    ``forward(left, right)`` takes ``(B, 3, H, W)`` rectified RGB images in ``[0, 1]`` of any size
    and returns four disparity maps, finest first: ``(B, 2, H // 2**s, W // 2**s)`` for
    ``s = 0 .. 3``; channel 0 is the left image's disparity, channel 1 the right image's, both
    ``>= 0`` in pixels of that scale.

    Example:
        >>> net = PWCDisp("tutorial")
        >>> disps = net(torch.rand(1, 3, 128, 416), torch.rand(1, 3, 128, 416))
        >>> tuple(disps[0].shape), bool((disps[0] >= 0).all())
        ((1, 2, 128, 416), True)
    """

    def __init__(self, preset: Union[str, PWCDispConfig, None] = "tutorial",
                 **overrides: object) -> None:
        super().__init__()
        self.config: PWCDispConfig = resolve_config(preset, PWCDispConfig, **overrides)
        cfg = self.config
        self.pyramid = FeaturePyramid(cfg.channels(cfg.pyramid_channels[:cfg.num_levels]),
                                      cfg.leaky_slope, init=cfg.weight_init)
        self.left = CoarseToFine(cfg, cfg.search_radius, 0, out_channels=1, sign="negative")
        self.right = CoarseToFine(cfg, cfg.search_radius, 0, out_channels=1, sign="positive")

    def flows(self, left: Tensor, right: Tensor) -> tuple[list[Tensor], list[Tensor]]:
        """The raw horizontal flows ``(flow_LR, flow_RL)``, four ``(B, 2, h_s, w_s)`` scales each,
        vertical channel zero, ``flow_LR <= 0 <= flow_RL``, in pixels of their scale."""
        check_images(left, right, ("left", "right"), 8)
        feats = self.pyramid(fit_to_multiple(torch.cat([left, right], 0), self.config.multiple))
        b = left.shape[0]
        fl, fr = [f[:b] for f in feats], [f[b:] for f in feats]
        size = left.shape[-2:]
        return (self.left.outputs(self.left(fl, fr), size),
                self.right.outputs(self.right(fr, fl), size))

    def left_disparity(self, left: Tensor, right: Tensor) -> list[Tensor]:
        """The left image's disparity alone (what inference needs): four ``(B, 1, h_s, w_s)``
        maps, finest first, ``>= 0`` in pixels of their scale; equal to channel 0 of
        :meth:`forward` at about 60% of its cost (the right-image decoder is skipped)."""
        check_images(left, right, ("left", "right"), 8)
        feats = self.pyramid(fit_to_multiple(torch.cat([left, right], 0), self.config.multiple))
        b = left.shape[0]
        fl, fr = [f[:b] for f in feats], [f[b:] for f in feats]
        flow_lr = self.left.outputs(self.left(fl, fr), left.shape[-2:])
        return [-f[:, :1] for f in flow_lr]

    def forward(self, left: Tensor, right: Tensor) -> list[Tensor]:
        flow_lr, flow_rl = self.flows(left, right)
        return [torch.cat([-lr[:, :1], rl[:, :1]], 1) for lr, rl in zip(flow_lr, flow_rl)]


def _copy_decoder(dst: nn.Module, src: nn.Module, cv_rows: slice, feat: int, first: bool) -> None:
    """One :class:`~.pwc.Decoder` of a 2-D flow (``src``) into one of a 1-D disparity (``dst``).

    ``c1``'s input is ``[cost volume, f1 (feat channels), up-sampled flow]`` (the coarsest level:
    the cost volume only); its weights on the cost-volume channels ``cv_rows`` (``dy = 0``), on
    the features and on the flow's horizontal channel are kept. The prediction keeps its
    horizontal output; every other layer is copied as it is."""
    state = {k: v.clone() for k, v in src.state_dict().items()}
    w = state["c1.0.weight"]                       # (out, in, 3, 3)
    n_cv = w.shape[1] - (0 if first else feat + 2)
    keep = list(range(cv_rows.start, cv_rows.stop))
    if not first:
        keep += list(range(n_cv, n_cv + feat + 1))     # the features, then flow_x (not flow_y)
    state["c1.0.weight"] = w[:, keep]
    state["out.weight"], state["out.bias"] = state["out.weight"][:1], state["out.bias"][:1]
    dst.load_state_dict(state)


def init_from_flow(disp_net: "PWCDisp", flow_net: nn.Module) -> None:
    """Start ``disp_net`` as the stereo restriction of a trained PWC-Flow ``flow_net`` of the
    same preset (udf's ``options.disp_from_flow = true``; not in the paper or the
    original code): the feature pyramid is copied; every decoder and the context network of
    both directions are copied too, keeping only the weights that PWC-Disp's inputs and outputs
    have: the cost volume's middle row (the ``dy = 0`` offsets of the flow's ``(2r+1)^2``), the
    features, and the horizontal flow channel (the context network's input is ``[flow,
    hidden]``: its ``flow_y`` weights are dropped). The result is a horizontal flow network that
    already matches: left -> right flow clamped ``<= 0`` and right -> left ``>= 0`` as PWC-Disp
    clamps them. A network trained from scratch by the stereo loss alone learns the scene's
    layout from the left image and ignores the right one (benchmarks/README.md, "PWC-Disp
    ignores the right image"); one started as a matcher stays one.

    Raises ``ValueError`` if the two networks' sizes differ."""
    fc, dc = flow_net.config, disp_net.config
    same = ("pyramid_channels", "num_levels", "finest_level", "decoder_channels",
            "context_channels", "context_dilations", "width", "search_radius")
    diff = [n for n in same if getattr(fc, n) != getattr(dc, n)]
    if diff:
        raise ValueError(f"init_from_flow: PWC-Flow and PWC-Disp differ in {', '.join(diff)}")
    r = dc.search_radius
    rows = slice(r * (2 * r + 1), (r + 1) * (2 * r + 1))
    disp_net.pyramid.load_state_dict(flow_net.pyramid.state_dict())
    feats = dc.channels(dc.pyramid_channels)
    src = flow_net.flow
    for c2f in (disp_net.left, disp_net.right):
        for name, dec in c2f.decoders.items():
            level = int(name)
            _copy_decoder(dec, src.decoders[name], rows, feats[level - 1],
                          first=level == dc.num_levels)
        ctx = {k: v.clone() for k, v in src.context.state_dict().items()}
        first_w = next(k for k in ctx if k.endswith("weight"))
        ctx[first_w] = torch.cat([ctx[first_w][:, :1], ctx[first_w][:, 2:]], 1)
        last_w = [k for k in ctx if k.endswith("weight")][-1]
        last_b = last_w[:-len("weight")] + "bias"
        ctx[last_w], ctx[last_b] = ctx[last_w][:1], ctx[last_b][:1]
        c2f.context.load_state_dict(ctx)
