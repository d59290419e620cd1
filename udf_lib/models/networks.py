"""The network container: the paper's three networks in one module, built from a training config.

>>> nets = build_networks(config)          # config: a udf_lib.train_config.TrainConfig
>>> nets.flow, nets.disp, nets.pose        # PWCFlow, PWCDisp, MotionNet
>>> TRAINED[2]                             # ("disp", "pose"): the networks stage 2 trains
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from .motion_net import MotionNet
from .pwc_disp import PWCDisp
from .pwc_flow import PWCFlow

if TYPE_CHECKING:   # the config module imports the losses; the networks need only its fields
    from ..train_config import TrainConfig

__all__ = ["TRAINED", "Networks", "build_networks"]

#: The networks each stage trains (the others are frozen).
TRAINED = {1: ("flow",), 2: ("disp", "pose"), 3: ("flow", "disp", "pose")}


class Networks(nn.Module):
    """The paper's three networks in one module: ``flow`` (PWC-Flow), ``disp`` (PWC-Disp) and
    ``pose`` (MotionNet)."""

    def __init__(self, flow: PWCFlow, disp: PWCDisp, pose: MotionNet) -> None:
        super().__init__()
        self.flow, self.disp, self.pose = flow, disp, pose


def build_networks(config: TrainConfig, seed: int | None = None) -> Networks:
    """Fresh networks of ``config.networks`` (:class:`~udf_lib.train_config.NetworksConfig`),
    initialised from ``seed`` (default ``config.runtime.seed``) without touching the global
    RNG; built in the order flow, disp, pose."""
    nets = config.networks
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.runtime.seed if seed is None else seed)
        return Networks(PWCFlow(nets.flow), PWCDisp(nets.disp), MotionNet(nets.pose))
