"""Tests of udf_lib.motion_mask: the motion mask M1."""
from __future__ import annotations

import pytest
import torch

from udf_lib.motion_mask import ORIGINAL_DELTA, PAPER_DELTA, VISIBLE_THRESHOLD, motion_mask
from udf_lib.geometry import rigid_flow

from test_alignment import _scene, needs_renderer, rendered_batch


def _flows_with_known_difference(b, h, w, dtype, seed):
    """A rigid flow, an optical flow that differs from it by a vector of known length in a random
    direction, that length, and a soft visibility."""
    g = torch.Generator().manual_seed(seed)
    rig = 20 * torch.randn(b, 2, h, w, generator=g, dtype=torch.float64)
    length = 8 * torch.rand(b, 1, h, w, generator=g, dtype=torch.float64)
    angle = 6.3 * torch.rand(b, 1, h, w, generator=g, dtype=torch.float64)
    opt = rig + length * torch.cat([angle.cos(), angle.sin()], dim=1)
    visible = torch.rand(b, 1, h, w, generator=g, dtype=torch.float64)
    return opt.to(dtype), rig.to(dtype), length, visible.to(dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("delta", [PAPER_DELTA, ORIGINAL_DELTA])
@pytest.mark.parametrize("scale", [0, 1, 2, 3])
def test_marks_exactly_visible_pixels_with_large_difference(dtype, delta, scale):
    b, h, w = 3, 16, 24
    opt, rig, length, visible = _flows_with_known_difference(b, h, w, dtype, seed=scale)
    threshold = delta / 2 ** scale
    keep = (length - threshold).abs() > 1e-3  # stay clear of float rounding at the threshold
    expected = (length > threshold) & (visible.double() >= VISIBLE_THRESHOLD)
    mask = motion_mask(opt, rig, visible, delta=delta, scale=scale)
    assert mask.shape == (b, 1, h, w) and mask.dtype == dtype
    assert set(mask.unique().tolist()) <= {0.0, 1.0}
    assert torch.equal(mask.bool()[keep], expected[keep])
    assert 0 < expected.sum() < expected.numel()


def test_threshold_halves_per_scale():
    flow = torch.zeros(1, 2, 1, 4)
    flow[0, 0, 0] = torch.tensor([0.5, 1.0, 2.0, 4.0])
    rig = torch.zeros_like(flow)
    visible = torch.ones(1, 1, 1, 4)
    got = [motion_mask(flow, rig, visible, delta=3.0, scale=s).flatten().tolist()
           for s in range(4)]
    # thresholds 3, 1.5, 0.75, 0.375 px
    assert got == [[0, 0, 0, 1], [0, 0, 1, 1], [0, 1, 1, 1], [1, 1, 1, 1]]


def test_visible_threshold_option():
    flow = torch.full((1, 2, 1, 3), 10.0)
    rig = torch.zeros_like(flow)
    visible = torch.tensor([0.3, 0.5, 0.9]).view(1, 1, 1, 3)
    assert motion_mask(flow, rig, visible).flatten().tolist() == [0, 1, 1]
    assert motion_mask(flow, rig, visible, visible_threshold=0.75).flatten().tolist() == [0, 0, 1]


def test_no_gradient():
    opt = torch.randn(2, 2, 4, 4, requires_grad=True)
    rig = torch.randn(2, 2, 4, 4, requires_grad=True)
    assert not motion_mask(opt, rig, torch.ones(2, 1, 4, 4)).requires_grad


def test_bad_input_raises():
    f = torch.zeros(1, 2, 4, 4)
    with pytest.raises(ValueError, match="flow_opt"):
        motion_mask(torch.zeros(1, 3, 4, 4), f, torch.ones(1, 1, 4, 4))
    with pytest.raises(ValueError, match="flow_rig"):
        motion_mask(f, torch.zeros(1, 2, 4, 5), torch.ones(1, 1, 4, 4))
    with pytest.raises(ValueError, match="visible"):
        motion_mask(f, f, torch.ones(1, 2, 4, 4))
    with pytest.raises(ValueError, match="scale"):
        motion_mask(f, f, torch.ones(1, 1, 4, 4), scale=-1)


def test_ground_truth_flows_segment_the_moving_block():
    """GT optical flow vs GT rigid flow: M1 is the visible part of the moving block where it moves
    more than delta relative to the background, and nothing else."""
    s = _scene()
    rig = rigid_flow(s["depth1"], s["T12"], s["K"])
    diff = (s["flow"] - rig).norm(dim=1, keepdim=True)
    mask = motion_mask(s["flow"], rig, s["visible"])
    obj = s["obj"].bool()
    assert not (mask.bool() & ~obj).any()  # static pixels: the two flows agree exactly
    assert torch.equal(mask.bool(), obj & (diff > PAPER_DELTA) & (s["visible"] >= 0.5))
    visible_obj = obj & (s["visible"] >= 0.5)
    iou = (mask.bool() & visible_obj).sum() / (mask.bool() | visible_obj).sum()
    assert iou > 0.9, iou


@needs_renderer
def test_ground_truth_flows_on_rendered_samples():
    """On the renderer's ground truth M1 is exactly the visible moving-car pixels that move more
    than delta relative to the background: static pixels never, slow cars not (its IoU with the
    object map depends on how fast the rendered cars move, so it is not asserted)."""
    s = rendered_batch()
    rig = rigid_flow(s["depth1"], s["T12"], s["K"])
    diff = (s["flow"] - rig).norm(dim=1, keepdim=True)
    mask = motion_mask(s["flow"], rig, s["visible"]).bool()
    obj, vis = s["obj"].bool(), s["visible"].bool()
    assert (diff[vis & ~obj] < 1e-3).all()  # GT flow of static pixels is the rigid flow
    assert torch.equal(mask, obj & vis & (diff > PAPER_DELTA))
    assert mask.any()  # some car moves by more than delta relative to the background
