"""udf_lib.adapt.guard: which weights an adaptation keeps, against analytic flows and
disparities of shifted textures."""
import numpy as np
import pytest
import torch
from torch import nn

from udf_lib.adapt import Guard, flow_score, stereo_score

H, W, SHIFT = 48, 96, 3.0


class ConstantFlow(nn.Module):
    """A 'PWC-Flow' whose output is one learnable flow vector everywhere (one scale)."""

    def __init__(self, u: float = 0.0) -> None:
        super().__init__()
        self.u = nn.Parameter(torch.tensor([u, 0.0]))

    def forward(self, a, b):
        return [self.u.view(1, 2, 1, 1).expand(a.shape[0], 2, *a.shape[-2:])]


class ConstantDisp(nn.Module):
    """A 'PWC-Disp' whose left and right disparities are one learnable value."""

    def __init__(self, d: float = 0.0) -> None:
        super().__init__()
        self.d = nn.Parameter(torch.tensor(d))

    def forward(self, left, right):
        return [self.d.view(1, 1, 1, 1).expand(left.shape[0], 2, *left.shape[-2:])]


class Nets(nn.Module):
    def __init__(self, u=0.0, d=0.0):
        super().__init__()
        self.flow, self.disp, self.pose = ConstantFlow(u), ConstantDisp(d), nn.Linear(1, 1)


@pytest.fixture(scope="module")
def pair():
    """A textured frame 1; frame 2 and the right image are it moved left by SHIFT pixels:
    ``L2(x - SHIFT) = L1(x)``, so F12 = (-SHIFT, 0) and the left disparity is +SHIFT."""
    rng = np.random.default_rng(0)
    texture = rng.random((3, H, W + 8)).astype(np.float32)
    texture = torch.from_numpy(texture)[None]
    texture = torch.nn.functional.avg_pool2d(texture, 3, 1, 1)
    L1 = texture[..., 4:4 + W]
    moved = texture[..., 4 + int(SHIFT):4 + int(SHIFT) + W]
    return {"L1": L1.contiguous(), "L2": moved.contiguous(), "R1": moved.contiguous()}


def test_the_true_flow_and_disparity_score_lowest(pair):
    mask = torch.ones(1, 1, H, W)
    mask[..., :, :8] = mask[..., :, -8:] = 0
    true_flow = torch.tensor([-SHIFT, 0.0]).view(1, 2, 1, 1).expand(1, 2, H, W)
    assert flow_score(pair, true_flow, mask) < 1e-5   # L2(x - 3) = L1(x) exactly
    assert flow_score(pair, true_flow + 1.0, mask) > 0.1
    assert flow_score(pair, torch.zeros(1, 2, H, W), mask) > 0.1
    true_disp = torch.full((1, 1, H, W), SHIFT)      # R1(x - d) = L1(x) for d = 3
    assert stereo_score(pair, true_disp, mask) < 1e-5
    assert stereo_score(pair, torch.zeros(1, 1, H, W), mask) > 0.1


def test_the_guard_keeps_improvements_and_restores_them(pair):
    nets = Nets(u=0.0, d=0.0)
    guard = Guard([pair], ["flow", "disp"])
    guard.begin(nets)
    start = dict(guard.start)
    with torch.no_grad():
        nets.flow.u.copy_(torch.tensor([-SHIFT, 0.0]))     # the true flow
        nets.disp.d.fill_(200.0)                           # out of the image: worse
    guard.check(nets, 5)
    assert guard.best["flow"] < start["flow"] and guard.kept["flow"] == 5
    assert guard.best["disp"] == start["disp"] and guard.kept["disp"] == 0
    with torch.no_grad():
        nets.flow.u.copy_(torch.tensor([6.0, 0.0]))       # the flow collapses afterwards
    guard.check(nets, 10)
    assert guard.kept["flow"] == 5
    guard.restore(nets)
    assert torch.equal(nets.flow.u, torch.tensor([-SHIFT, 0.0]))
    assert float(nets.disp.d.detach()) == 0.0             # never improved: the original
    assert [h["step"] for h in guard.history] == [0, 5, 10]


def test_the_scored_pixels_stay_those_of_the_start(pair):
    """A flow that pushes every sample out of frame 2 is scored on the start's pixels, each
    costing what it cost at the start: not an improvement, so it is never kept."""
    nets = Nets(u=0.0)
    guard = Guard([pair], ["flow"])
    guard.begin(nets)
    assert guard.start["flow"] > 0.1
    with torch.no_grad():
        nets.flow.u.fill_(500.0)
    assert guard.scores(nets)["flow"] == pytest.approx(guard.start["flow"])
    guard.check(nets, 5)
    assert guard.kept["flow"] == 0
    mask = guard.masks["flow"][0]
    # without the start's distances a sample out of frame costs the largest distance, 1
    assert flow_score(pair, torch.full((1, 2, H, W), 500.0), mask) == pytest.approx(1.0)


def test_pixels_that_truly_leave_the_image_do_not_hide_a_better_flow():
    """Fast motion on a texture that repeats every 8 px (plus noise): ``L1(x) = L2(x + 12)``,
    so F12 = (12, 0), and the start's flow is 8 px short (it matches the repeat, not the noise).
    The true flow sends the 8 border columns the short flow kept inside out of frame 2: scoring
    them 1 ranks the true flow below the wrong one; costing them their start distance ranks it
    first."""
    width = 40
    rng = np.random.default_rng(1)
    x = np.arange(width + 12)
    texture = 0.5 + 0.4 * np.sin(2 * np.pi * x / 8) + 0.05 * rng.standard_normal(
        (1, 3, H, width + 12))
    texture = torch.from_numpy(texture.astype(np.float32))
    fast = {"L1": texture[..., 12:].contiguous(), "L2": texture[..., :width].contiguous()}
    nets = Nets(u=4.0)
    guard = Guard([fast], ["flow"])
    guard.begin(nets)
    true_flow = torch.tensor([12.0, 0.0]).view(1, 2, 1, 1).expand(1, 2, H, width)
    assert flow_score(fast, true_flow, guard.masks["flow"][0]) > guard.start["flow"]
    with torch.no_grad():
        nets.flow.u.copy_(torch.tensor([12.0, 0.0]))
    guard.check(nets, 5)
    assert guard.kept["flow"] == 5 and guard.best["flow"] < 0.5 * guard.start["flow"]


def test_a_fall_smaller_than_the_margin_keeps_the_original(pair):
    """With a 50 % margin on the flow, a flow that lowers the score by less than half of the
    start is not kept; the true flow (a score near 0) is."""
    nets = Nets(u=0.0)
    plain, strict = Guard([pair], ["flow"]), Guard([pair], ["flow"], {"flow": 0.5})
    plain.begin(nets)
    strict.begin(nets)
    with torch.no_grad():
        nets.flow.u.copy_(torch.tensor([-2.0, 0.0]))      # 1 px short: better, not by half
    score = plain.check(nets, 5)["flow"]
    strict.check(nets, 5)
    assert 0.5 * plain.start["flow"] < score < plain.start["flow"]
    assert plain.kept["flow"] == 5 and strict.kept["flow"] == 0
    with torch.no_grad():
        nets.flow.u.copy_(torch.tensor([-SHIFT, 0.0]))
    strict.check(nets, 10)
    assert strict.kept["flow"] == 10
