"""MotionNet: the relative camera pose ``T12`` of two consecutive frames (paper "MotionNet",
SfMLearner-like with more layers; original ``nets/pose_net.py``, ``docs/original_code_notes.md`` §1.8).

Seven blocks of two convs (stride 2, then 1; kernels 7, 5, 3, ...) with ReLU, a linear 1x1 conv to
6 channels and a spatial mean. The output ``(tx, ty, tz, s rx, s ry, s rz)`` with ``s = 0.01``
(the original scales the rotation, not the translation) is read by
:func:`udf_lib.geometry.pose_vec_to_mat` as translation and Euler angles in radians.

Inputs are resized (bilinear) to the nearest multiple of :data:`INPUT_MULTIPLE` pixels, the
grid of the PWC networks (:func:`udf_lib.models.pwc.fitted_size`): the training sizes 416 x 128
and 832 x 256 are multiples and stay as they are, and an input a few rows off is seen as
training saw its size. Without it a 416 x 132 input leaves the last of the seven stride-2 levels
with 2 rows instead of 1, the second mostly zero padding, which is averaged into the pose: the
tutorial stage-3 Ego-motion EPE-all on data_samples/kitti2015 rose from 3.50 to 5.12 px.
"""
from __future__ import annotations

from typing import Union

import torch
from torch import Tensor, nn

from ..geometry import pose_vec_to_mat
from .config import MotionNetConfig, resolve_config, scaled
from .pwc import check_images, fit_to_multiple

__all__ = ["MotionNet", "INPUT_MULTIPLE"]

#: Inputs are resized to the nearest multiple of this (the PWC networks' tutorial grid).
INPUT_MULTIPLE = 32


class MotionNet(nn.Module):
    """Pose network. ``MotionNet(preset='tutorial' | 'paper' | MotionNetConfig, **overrides)``.

    ``forward(img1, img2)``: ``(B, 3, H, W)`` RGB frames in ``[0, 1]`` (any size, resized to the
    nearest multiple of :data:`INPUT_MULTIPLE`) ->
    ``(B, 6)`` pose vector ``(tx, ty, tz, rx, ry, rz)`` of ``T12`` (frame-1 camera to frame-2
    camera coordinates), translation in the units of the depth it is used with, angles in radians.

    Example:
        >>> net = MotionNet("tutorial")
        >>> tuple(net.T12(torch.rand(2, 3, 128, 416), torch.rand(2, 3, 128, 416)).shape)
        (2, 4, 4)
    """

    def __init__(self, preset: Union[str, MotionNetConfig, None] = "tutorial",
                 **overrides: object) -> None:
        super().__init__()
        self.config: MotionNetConfig = resolve_config(preset, MotionNetConfig, **overrides)
        cfg = self.config
        layers: list[nn.Module] = []
        in_channels = 6
        for c, k in zip(cfg.channels, cfg.kernels):
            c = scaled(c, cfg.width)
            for stride in (2, 1):
                layers += [nn.Conv2d(in_channels, c, k, stride, padding=k // 2), nn.ReLU()]
                in_channels = c
        self.encoder = nn.Sequential(*layers)
        self.pose = nn.Conv2d(in_channels, 6, 1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        self.register_buffer("output_scale", torch.tensor([1.0] * 3 + [cfg.rotation_scale] * 3),
                             persistent=False)

    def forward(self, img1: Tensor, img2: Tensor) -> Tensor:
        check_images(img1, img2, ("img1", "img2"), 1)
        x = self.pose(self.encoder(fit_to_multiple(torch.cat([img1, img2], 1), INPUT_MULTIPLE)))
        return x.mean(dim=(2, 3)) * self.output_scale

    def T12(self, img1: Tensor, img2: Tensor) -> Tensor:
        """``(B, 4, 4)`` rigid transform ``T12`` = ``pose_vec_to_mat(self(img1, img2))``."""
        return pose_vec_to_mat(self(img1, img2).float())
