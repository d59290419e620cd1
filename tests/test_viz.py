"""udf_lib.viz: the colour coding obeys the Middlebury conventions; figures are built."""
import matplotlib

matplotlib.use("Agg")

import numpy as np
import torch

from udf_lib.viz import (depth_to_color, disparity_to_color, error_to_color, flow_to_color,
                         image_grid, mask_overlay, to_numpy_image)


def test_zero_flow_is_white_and_directions_differ():
    flow = np.zeros((4, 4, 2), np.float32)
    assert (flow_to_color(flow, max_flow=1.0) == 255).all()
    dirs = {"right": (1, 0), "left": (-1, 0), "down": (0, 1), "up": (0, -1)}
    cols = {k: flow_to_color(np.full((1, 1, 2), v, np.float32), max_flow=1.0)[0, 0].astype(int)
            for k, v in dirs.items()}
    assert cols["right"][0] == 255 and cols["right"][1] < 40 and cols["right"][2] < 40  # red
    assert cols["left"][2] > 200 and cols["left"][0] < 40                               # cyan/blue
    assert len({tuple(c) for c in cols.values()}) == 4


def test_shared_scale_and_tensor_input():
    f = torch.zeros(1, 2, 3, 3)
    f[:, 0] = 2.0
    own = flow_to_color(f)             # own maximum: fully saturated
    shared = flow_to_color(f, max_flow=8.0)
    assert own.shape == (3, 3, 3) and own.dtype == np.uint8
    assert shared[0, 0].min() > own[0, 0].min()   # less saturated on the larger shared scale


def test_scalar_maps_and_overlay():
    d = np.linspace(0, 50, 20).reshape(4, 5)
    assert disparity_to_color(d).shape == (4, 5, 3)
    dc = depth_to_color(np.full((2, 2), 5.0)), depth_to_color(np.full((2, 2), 60.0))
    assert dc[0].astype(int).sum() > dc[1].astype(int).sum()   # near is brighter
    invalid = np.zeros((4, 5), bool)
    invalid[0, 0] = True
    assert (error_to_color(d, 10.0, invalid)[0, 0] == 0).all()
    img = torch.ones(3, 4, 5) * 0.5
    out = mask_overlay(img, np.eye(4, 5), color=(0, 255, 0), alpha=1.0)
    assert tuple(out[1, 1]) == (0, 255, 0) and tuple(out[0, 1]) == (128, 128, 128)
    assert to_numpy_image(torch.zeros(1, 3, 4, 5)).shape == (4, 5, 3)


def test_image_grid_layout():
    ims = [np.zeros((8, 16, 3), np.uint8)] * 3
    fig = image_grid(ims, titles=["a", "b", "c"], ncols=2)
    assert len(fig.axes) == 4
    assert [ax.get_title() for ax in fig.axes[:3]] == ["a", "b", "c"]
