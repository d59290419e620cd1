"""PWC-Flow: optical flow ``F12`` between two consecutive frames (paper "PWC-Flow"; original
``nets/pwc_flow.py``). The 2-D cost volume has radius 4 (81 channels); see :mod:`.pwc`."""
from __future__ import annotations

from typing import Union

import torch
from torch import Tensor, nn

from .config import PWCFlowConfig, resolve_config
from .pwc import CoarseToFine, FeaturePyramid, check_images, fit_to_multiple

__all__ = ["PWCFlow"]


class PWCFlow(nn.Module):
    """Optical flow network. ``PWCFlow(preset='tutorial' | 'paper' | PWCFlowConfig, **overrides)``.

    ``forward(img1, img2)`` takes ``(B, 3, H, W)`` RGB images in ``[0, 1]`` of any size and
    returns four flows ``F12``, finest first: ``(B, 2, H // 2**s, W // 2**s)`` for ``s = 0 .. 3``,
    each in pixels of its own scale (channel 0 horizontal). Pixel ``p`` of frame 1 moves to
    ``p + F12(p)`` in frame 2, so ``backward_warp(img2, F12)`` reconstructs ``img1``.

    Example:
        >>> net = PWCFlow("tutorial")
        >>> flows = net(torch.rand(2, 3, 128, 416), torch.rand(2, 3, 128, 416))
        >>> [tuple(f.shape) for f in flows]
        [(2, 2, 128, 416), (2, 2, 64, 208), (2, 2, 32, 104), (2, 2, 16, 52)]
    """

    def __init__(self, preset: Union[str, PWCFlowConfig, None] = "tutorial",
                 **overrides: object) -> None:
        super().__init__()
        self.config: PWCFlowConfig = resolve_config(preset, PWCFlowConfig, **overrides)
        cfg = self.config
        self.pyramid = FeaturePyramid(cfg.channels(cfg.pyramid_channels[:cfg.num_levels]),
                                      cfg.leaky_slope, init=cfg.weight_init)
        self.flow = CoarseToFine(cfg, cfg.search_radius, cfg.search_radius, out_channels=2)

    def forward(self, img1: Tensor, img2: Tensor) -> list[Tensor]:
        check_images(img1, img2, ("img1", "img2"), 8)
        feats = self.pyramid(fit_to_multiple(torch.cat([img1, img2], 0), self.config.multiple))
        b = img1.shape[0]
        flows = self.flow([f[:b] for f in feats], [f[b:] for f in feats])
        return self.flow.outputs(flows, img1.shape[-2:])

    def bidirectional(self, img1: Tensor, img2: Tensor) -> tuple[list[Tensor], list[Tensor]]:
        """``(F12, F21)``, each as :meth:`forward` returns it, with the pyramid run once per image
        (the two directions share their weights, as in the original)."""
        check_images(img1, img2, ("img1", "img2"), 8)
        feats = self.pyramid(fit_to_multiple(torch.cat([img1, img2], 0), self.config.multiple))
        b = img1.shape[0]
        first = [torch.cat([f[:b], f[b:]], 0) for f in feats]
        second = [torch.cat([f[b:], f[:b]], 0) for f in feats]
        both = self.flow.outputs(self.flow(first, second), img1.shape[-2:])
        return [f[:b] for f in both], [f[b:] for f in both]
