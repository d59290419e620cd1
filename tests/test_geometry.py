"""udf_lib.geometry against analytic truths (Eq. 1, 5, poses, disparity)."""
import math

import numpy as np
import pytest
import torch

from udf_lib.geometry import (
    backproject,
    depth_to_disparity,
    disparity_to_depth,
    invert_pose,
    pixel_grid,
    pose_mat_to_vec,
    pose_vec_to_mat,
    project,
    rigid_flow,
    scale_intrinsics,
    transform_points,
)

DTYPES = [torch.float32, torch.float64]
BATCHES = [1, 3]


def kitti_K(b, dtype, w=416, h=128):
    K = torch.tensor([[721.5377 * w / 1242, 0.0, 609.5593 * w / 1242],
                      [0.0, 721.5377 * h / 375, 172.854 * h / 375],
                      [0.0, 0.0, 1.0]], dtype=dtype)
    return K.expand(b, 3, 3).clone()


def eye(b, dtype):
    return torch.eye(4, dtype=dtype).expand(b, 4, 4).clone()


def translation(t, b, dtype):
    T = eye(b, dtype)
    T[:, :3, 3] = torch.tensor(t, dtype=dtype)
    return T


def tol(dtype):
    return 1e-4 if dtype == torch.float32 else 1e-9


def test_pixel_grid_layout():
    g = pixel_grid(4, 5)
    assert g.shape == (1, 3, 4, 5)
    assert g[0, 0, 2, 3] == 3 and g[0, 1, 2, 3] == 2 and g[0, 2].eq(1).all()
    assert g[0, 0, 0, -1] == 4 and g[0, 1, -1, 0] == 3


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("b", BATCHES)
def test_project_backproject_roundtrip(dtype, b):
    h, w = 16, 24
    K = kitti_K(b, dtype, w, h)
    depth = torch.rand(b, 1, h, w, dtype=dtype) * 50 + 1
    pts = backproject(depth, K)
    assert pts.shape == (b, 3, h, w) and pts.dtype == dtype
    torch.testing.assert_close(pts[:, 2:], depth)
    pix = project(pts, K)
    torch.testing.assert_close(pix, pixel_grid(h, w, dtype).expand(b, -1, -1, -1)[:, :2],
                               atol=tol(dtype) * 10, rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("b", BATCHES)
def test_identity_pose_gives_zero_rigid_flow(dtype, b):
    depth = torch.rand(b, 1, 8, 12, dtype=dtype) * 30 + 2
    flow = rigid_flow(depth, eye(b, dtype), kitti_K(b, dtype, 12, 8))
    assert flow.shape == (b, 2, 8, 12)
    assert flow.abs().max() < tol(dtype) * 10


@pytest.mark.parametrize("dtype", DTYPES)
def test_lateral_translation_at_constant_depth(dtype):
    # X2 = X1 + t: a point at depth z shifts by fx * tx / z pixels, uniformly.
    b, z, tx = 2, 10.0, 0.5
    K = kitti_K(b, dtype)
    depth = torch.full((b, 1, 6, 9), z, dtype=dtype)
    flow = rigid_flow(depth, translation([tx, 0, 0], b, dtype), K)
    expected = K[0, 0, 0] * tx / z
    torch.testing.assert_close(flow[:, 0], torch.full_like(flow[:, 0], float(expected)),
                               atol=tol(dtype) * 10, rtol=0)
    assert flow[:, 1].abs().max() < tol(dtype) * 10


@pytest.mark.parametrize("dtype", DTYPES)
def test_forward_motion_radiates_from_principal_point(dtype):
    # Camera moves forward by s: in camera-2 coordinates the scene comes closer, t = (0, 0, -s).
    b, h, w = 1, 33, 41
    K = torch.tensor([[[50.0, 0, 20.0], [0, 50.0, 16.0], [0, 0, 1]]], dtype=dtype)
    depth = torch.full((b, 1, h, w), 20.0, dtype=dtype)
    flow = rigid_flow(depth, translation([0, 0, -2.0], b, dtype), K)
    grid = pixel_grid(h, w, dtype)[:, :2]
    offset = grid - torch.tensor([20.0, 16.0], dtype=dtype).view(1, 2, 1, 1)
    # p' - c = (p - c) * z / (z - s): flow parallel to (p - c), scaled by s / (z - s).
    torch.testing.assert_close(flow, offset * (2.0 / 18.0), atol=tol(dtype) * 10, rtol=0)
    assert flow[0, :, 16, 20].abs().max() < tol(dtype) * 10


@pytest.mark.parametrize("dtype", DTYPES)
def test_pure_rotation_is_the_homography(dtype):
    b, h, w = 2, 10, 14
    K = kitti_K(b, dtype, w, h)
    vec = torch.tensor([[0, 0, 0, 0.02, -0.03, 0.01], [0, 0, 0, -0.01, 0.05, 0.0]], dtype=dtype)
    T = pose_vec_to_mat(vec)
    depth = torch.rand(b, 1, h, w, dtype=dtype) * 40 + 1   # any depth: rotation ignores it
    flow = rigid_flow(depth, T, K)
    Hmg = K @ T[:, :3, :3] @ torch.linalg.inv(K)
    P = pixel_grid(h, w, dtype).reshape(1, 3, -1)
    q = Hmg @ P
    expected = (q[:, :2] / q[:, 2:]).reshape(b, 2, h, w) - pixel_grid(h, w, dtype)[:, :2]
    torch.testing.assert_close(flow, expected, atol=tol(dtype) * 100, rtol=0)


def test_T12_convention_forward_motion_brings_points_closer_and_larger():
    """T12 maps camera-1 points to camera-2 coordinates. A camera moving forward by 1 m has
    T12 = translation (0, 0, -1): a point straight ahead gets closer and its image grows."""
    dtype = torch.float64
    T12 = translation([0, 0, -1.0], 1, dtype)
    X1 = torch.tensor([[[0.5], [0.25], [10.0]]], dtype=dtype).view(1, 3, 1, 1)
    X2 = transform_points(X1, T12)
    assert X2[0, 2, 0, 0] == pytest.approx(9.0)
    K = torch.tensor([[[100.0, 0, 0], [0, 100.0, 0], [0, 0, 1]]], dtype=dtype)
    size1 = project(X1, K).norm()
    size2 = project(X2, K).norm()
    assert size2 > size1


@pytest.mark.parametrize("dtype", DTYPES)
def test_points_behind_camera_are_finite(dtype):
    pts = torch.tensor([[0.3, -0.2, 0.0], [1.0, 1.0, -5.0], [2.0, 0.0, 1e-12]],
                       dtype=dtype).T.reshape(1, 3, 1, 3)
    K = kitti_K(1, dtype)
    assert torch.isfinite(project(pts, K)).all()
    depth = torch.tensor([[[[5.0, 0.0, 20.0]]]], dtype=dtype)
    flow = rigid_flow(depth, translation([0, 0, -30.0], 1, dtype), K)  # all end up behind
    assert torch.isfinite(flow).all()
    assert torch.isfinite(disparity_to_depth(torch.zeros(1, 1, 2, 2, dtype=dtype), 700.0, 0.54)).all()


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("b", BATCHES)
def test_pose_vec_to_mat_is_rigid_and_round_trips(dtype, b):
    gen = torch.Generator().manual_seed(b)
    vec = torch.cat([torch.randn(b, 3, generator=gen, dtype=dtype),
                     (torch.rand(b, 3, generator=gen, dtype=dtype) - 0.5) * 2.0], dim=1)
    T = pose_vec_to_mat(vec)
    R = T[:, :3, :3]
    I = torch.eye(3, dtype=dtype).expand(b, 3, 3)
    torch.testing.assert_close(R @ R.transpose(1, 2), I, atol=tol(dtype), rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(b, dtype=dtype), atol=tol(dtype), rtol=0)
    torch.testing.assert_close(T[:, 3], torch.tensor([0, 0, 0, 1.0], dtype=dtype).expand(b, 4))
    torch.testing.assert_close(pose_mat_to_vec(T), vec, atol=tol(dtype) * 10, rtol=0)


def test_pose_vec_euler_order_is_x_y_z():
    # R = Rx(a) Ry(b) Rz(c): compare with matrices built by hand in numpy.
    a, bb, c = 0.3, -0.2, 0.1
    Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    Ry = np.array([[math.cos(bb), 0, math.sin(bb)], [0, 1, 0], [-math.sin(bb), 0, math.cos(bb)]])
    Rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    T = pose_vec_to_mat(torch.tensor([[1.0, 2.0, 3.0, a, bb, c]], dtype=torch.float64))
    np.testing.assert_allclose(T[0, :3, :3].numpy(), Rx @ Ry @ Rz, atol=1e-12)
    np.testing.assert_allclose(T[0, :3, 3].numpy(), [1, 2, 3])


@pytest.mark.parametrize("dtype", DTYPES)
def test_invert_pose(dtype):
    vec = torch.tensor([[0.1, -0.2, 1.0, 0.05, 0.1, -0.02], [1, 2, 3, 0.3, -0.4, 0.5]], dtype=dtype)
    T = pose_vec_to_mat(vec)
    I = torch.eye(4, dtype=dtype).expand(2, 4, 4)
    torch.testing.assert_close(invert_pose(T) @ T, I, atol=tol(dtype), rtol=0)
    torch.testing.assert_close(invert_pose(T), torch.linalg.inv(T), atol=tol(dtype), rtol=0)


def test_pose_vec_to_mat_gradient():
    vec = torch.tensor([[0.1, -0.2, 1.0, 0.05, 0.1, -0.02]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(pose_vec_to_mat, (vec,))


def test_rigid_flow_gradcheck():
    K = kitti_K(2, torch.float64, 6, 5)
    depth = (torch.rand(2, 1, 5, 6, dtype=torch.float64) * 10 + 2).requires_grad_()
    vec = torch.tensor([[0.1, 0.0, -0.8, 0.01, 0.02, 0.0]] * 2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda d, v: rigid_flow(d, pose_vec_to_mat(v), K), (depth, vec))


@pytest.mark.parametrize("dtype", DTYPES)
def test_scale_intrinsics(dtype):
    K = kitti_K(2, dtype, 1242, 375)
    K2 = scale_intrinsics(K, 416 / 1242, 128 / 375)
    torch.testing.assert_close(K2, kitti_K(2, dtype, 416, 128))
    assert K.data_ptr() != K2.data_ptr()


@pytest.mark.parametrize("dtype", DTYPES)
def test_disparity_depth_round_trip(dtype):
    disp = torch.rand(3, 1, 4, 5, dtype=dtype) * 60 + 0.5
    fx = torch.tensor([700.0, 350.0, 240.0], dtype=dtype)
    depth = disparity_to_depth(disp, fx, 0.54)
    torch.testing.assert_close(depth[1], 0.54 * 350.0 / disp[1])
    torch.testing.assert_close(depth_to_disparity(depth, fx, 0.54), disp)


def test_shape_errors_are_clear():
    with pytest.raises(ValueError, match="depth"):
        backproject(torch.ones(1, 2, 3, 3), torch.eye(3)[None])
    with pytest.raises(ValueError, match="pose vector"):
        pose_vec_to_mat(torch.zeros(2, 5))
