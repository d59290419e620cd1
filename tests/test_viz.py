"""udf_lib.viz: the colour coding obeys the Middlebury conventions; figures are built."""
import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import torch

import matplotlib.pyplot as plt  # noqa: E402

from udf_lib.viz import (add_colorbar, add_depth_colorbar, add_flow_legend,  # noqa: E402
                         depth_range, depth_to_color, disparity_to_color, error_to_color, flow_scale,
                         flow_to_color, flow_wheel, image_grid, mask_overlay, to_numpy_image)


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
    dc = depth_to_color(np.full((2, 2), 5.0), 80, 2), depth_to_color(np.full((2, 2), 60.0), 80, 2)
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


def _street(h=40, w=60):
    """A road's depth: 4 m at the bottom row to 60 m at the horizon, the sky above at 1000 m."""
    depth = np.full((h, w), 1000.0)
    depth[h // 2:] = 1.0 / np.linspace(1 / 60, 1 / 4, h - h // 2)[:, None]
    return depth


def test_depth_uses_the_image_own_robust_range():
    """The fixed 2-80 m scale left a street mostly black; the robust range spreads its road
    over the colour map, and a few extreme pixels do not move it."""
    street = _street()
    near, far = depth_range(street[20:])
    assert 4.0 <= near < 5.0 and 30.0 < far <= 60.0
    road = depth_to_color(street)[20:].astype(float).mean(-1)
    assert road.max() > 200 and road.min() < 30 and np.median(road) > 60
    assert np.median(depth_to_color(street, 80, 2)[20:].astype(float).mean(-1)) < \
        np.median(road)                                        # the fixed scale: darker
    spiked = street.copy()
    spiked[-1, 0] = 0.01                                      # one absurd pixel
    assert depth_range(spiked) == pytest.approx(depth_range(street), rel=0.05)
    invalid = np.zeros_like(street, bool)
    invalid[:20] = True                                       # the sky: no depth
    assert depth_range(street, invalid) == pytest.approx(depth_range(street[20:]))
    assert depth_range(np.zeros((3, 3))) == (2.0, 80.0)


def test_flow_scale_is_one_robust_maximum_for_several_flows():
    small, large = np.full((20, 20, 2), 0.3), np.full((20, 20, 2), 6.0)
    assert flow_scale([small]) == 2.0                          # noise stays near white
    assert (flow_to_color(small).astype(int) > 190).all()
    shared = flow_scale([small, large])
    assert shared == pytest.approx(np.hypot(6.0, 6.0))
    wild = large.copy()
    wild[0, 0] = 500.0                                         # one wild vector
    assert flow_scale([wild]) == pytest.approx(np.hypot(6.0, 6.0))


def test_flow_wheel_is_the_legend_of_its_maximum():
    wheel = flow_wheel(10.0, size=21)
    assert wheel.shape == (21, 21, 3) and tuple(wheel[10, 10]) == (255, 255, 255)
    rim = flow_to_color(np.array([[[10.0, 0.0]]]), max_flow=10.0)[0, 0]
    assert np.abs(wheel[10, 20].astype(int) - rim).max() <= 1  # right edge: 10 px to the right
    assert tuple(wheel[0, 0]) == (255, 255, 255)                # outside the disc


def test_legends_are_labelled():
    fig, axes = plt.subplots(1, 3)
    try:
        assert add_colorbar(axes[0], 0, 5, label="EPE (px)").ax.get_ylabel() == "EPE (px)"
        bar = add_depth_colorbar(axes[1], 4.0, 40.0)
        labels = [t.get_text() for t in bar.ax.get_yticklabels()]
        assert bar.ax.get_ylabel() == "depth (m)" and labels[0] == "4.0" and labels[-1] == "40"
        assert add_flow_legend(axes[2], 12.0).get_title() == "12 px"
    finally:
        plt.close(fig)
