"""The training options beyond the paper (udf_lib.train.options): the depth gate's criterion and
its gradient gate on analytic cases."""
import torch

from udf_lib.train.options import gate_gradient, pose_rivals_flow


def test_gate_gradient_passes_the_values_and_keeps_the_gradient_per_sample():
    """The depth gate's gradient gate: the values unchanged, the gradient kept for the open
    samples only."""
    d = torch.rand(3, 1, 4, 4, requires_grad=True)
    gated = gate_gradient([d], torch.tensor([True, False, False]))[0]
    assert torch.equal(gated, d)
    gated.sum().backward()
    assert d.grad[0].abs().min() == 1 and d.grad[1:].abs().max() == 0


def test_pose_rivals_flow_opens_only_for_a_rigid_flow_as_good_as_the_optical_flow():
    """L2 is L1 shifted 2 px left (at depth 10 m and fx 20 px: the camera moved 1 m to the
    right, T12 translation x = -1 m); the optical flow (-2, 0) explains it exactly. The right
    pose with the right depth rivals it; the right pose with a depth twice too far (a 1 px
    shift) does not, nor does standing still; against a useless optical flow the right pose
    and the half-right one both pass (the yardstick is the optical flow, not the truth)."""
    torch.manual_seed(0)
    left1 = torch.rand(3, 3, 16, 32)
    left2 = torch.roll(left1, -2, 3)
    depth = torch.full((3, 1, 16, 32), 10.0)
    depth[1] = 20.0
    K = torch.tensor([[20.0, 0, 16], [0, 20, 8], [0, 0, 1]]).expand(3, 3, 3)
    T = torch.eye(4).repeat(3, 1, 1)
    T[0, 0, 3], T[1, 0, 3] = -1.0, -1.0          # right / right pose, wrong depth / still
    visible = torch.ones(3, 1, 16, 32)
    visible[..., -3:] = 0                        # the columns that wrap around in the roll
    flow = torch.zeros(3, 2, 16, 32)
    flow[:, 0] = -2.0
    assert pose_rivals_flow(left1, left2, depth, T, K, flow, visible).tolist() == [
        True, False, False]
    useless = torch.full((3, 2, 16, 32), 5.0)
    assert pose_rivals_flow(left1, left2, depth, T, K, useless, visible)[:2].tolist() == [
        True, True]
