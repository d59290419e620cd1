"""Tests of udf_lib.alignment: closed-form rigid alignment (Eq. 3) and the refined pose (Eq. 4)."""
from __future__ import annotations

import functools
import importlib.util
import math

import numpy as np
import pytest
import torch

from udf_lib import alignment
from udf_lib.alignment import refine_pose, rigid_align
from udf_lib.geometry import (backproject, invert_pose, pixel_grid, pose_vec_to_mat, project,
                              rigid_flow, transform_points)
from udf_lib.warp import backward_warp

HAVE_RENDERER = importlib.util.find_spec("udf_lib.data.synthetic") is not None
needs_renderer = pytest.mark.skipif(not HAVE_RENDERER, reason="udf_lib.data.synthetic is absent")
#: Candidate frames of world 0; the tests use the first two whose moving cars cover >= 3 %.
CANDIDATE_FRAMES = tuple(range(25, 400, 25))
MIN_OBJECT_FRACTION = 0.03


def _rotation_angle_deg(R: torch.Tensor) -> torch.Tensor:
    """Rotation angle of (B, 3, 3) matrices: atan2(sin, cos) from the skew and trace parts, which
    stays accurate near 0 (acos of the trace turns float32 rounding into ~0.02 degrees)."""
    skew = R - R.transpose(-1, -2)
    sin = torch.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], dim=1).norm(dim=1) / 2
    cos = (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    return torch.rad2deg(torch.atan2(sin, cos))


def _pose_error(T: torch.Tensor, T_true: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Translation error (m) and rotation error (degrees) of ``T`` against ``T_true``."""
    E = T.double() @ invert_pose(T_true.double())
    return E[:, :3, 3].norm(dim=1), _rotation_angle_deg(E[:, :3, :3])


def _cloud(b: int, h: int, w: int, dtype: torch.dtype, seed: int) -> torch.Tensor:
    """A random scene-like point cloud (B, 3, H, W) in metres, depth 4..40 m."""
    g = torch.Generator().manual_seed(seed)
    xy = (torch.rand(b, 2, h, w, generator=g, dtype=torch.float64) - 0.5) * 20
    z = 4 + 36 * torch.rand(b, 1, h, w, generator=g, dtype=torch.float64)
    return torch.cat([xy, z], dim=1).to(dtype)


def _moved(points: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    return transform_points(points.double(), T.double()).to(points.dtype)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 1e-5)])
def test_recovers_known_transform_with_40_percent_moving(dtype, tol):
    b, h, w = 3, 24, 40
    q_hat = _cloud(b, h, w, dtype, seed=0)
    dT = pose_vec_to_mat(torch.tensor([[0.05, -0.02, 0.10, 0.004, -0.006, 0.003],
                                       [-0.03, 0.01, -0.08, -0.002, 0.008, 0.001],
                                       [0.00, 0.00, 0.00, 0.0, 0.0, 0.0]], dtype=torch.float64))
    obj = pose_vec_to_mat(torch.tensor([[1.5, 0.0, 2.0, 0.0, 0.1, 0.0]] * b, dtype=torch.float64))
    q_tilde = _moved(q_hat, dT)
    moving = torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(1)) < 0.4
    q_tilde = torch.where(moving, _moved(q_hat, obj @ dT), q_tilde)
    valid = torch.ones(b, 1, h, w, dtype=dtype)
    delta_T, region = rigid_align(q_hat, q_tilde, valid)
    assert delta_T.dtype == dtype and delta_T.shape == (b, 4, 4)
    assert region.shape == (b, 1, h, w)
    assert torch.allclose(delta_T.double(), dT, atol=tol, rtol=0)
    assert region.sum().item() == b * math.ceil(0.25 * h * w)
    assert not (region.bool() & moving).any()


def test_close_under_depth_noise():
    b, h, w = 2, 40, 50
    q_hat = _cloud(b, h, w, torch.float64, seed=2)
    dT = pose_vec_to_mat(torch.tensor([[0.1, 0.05, -0.1, 0.01, 0.005, -0.004]] * b,
                                      dtype=torch.float64))
    q_tilde = _moved(q_hat, dT)
    g = torch.Generator().manual_seed(3)
    # 0.3 % relative depth noise (1-12 cm) along the viewing ray of both clouds
    q_hat_noisy = q_hat * (1 + 0.003 * torch.randn(b, 1, h, w, generator=g, dtype=torch.float64))
    q_tilde = q_tilde * (1 + 0.003 * torch.randn(b, 1, h, w, generator=g, dtype=torch.float64))
    delta_T, _ = rigid_align(q_hat_noisy, q_tilde, torch.ones(b, 1, h, w, dtype=torch.float64))
    t_err, r_err = _pose_error(delta_T, dT)
    assert (t_err < 0.03).all(), t_err
    assert (r_err < 0.05).all(), r_err
    t_identity, r_identity = _pose_error(torch.eye(4, dtype=torch.float64).expand(b, 4, 4), dT)
    assert (t_err < 0.2 * t_identity).all() and (r_err < 0.1 * r_identity).all()


def test_soft_visibility_threshold_and_occluded_points_excluded():
    b, h, w = 2, 20, 20
    q_hat = _cloud(b, h, w, torch.float64, seed=4)
    dT = pose_vec_to_mat(torch.tensor([[0.02, 0.0, 0.05, 0.0, 0.003, 0.0]] * b,
                                      dtype=torch.float64))
    q_tilde = _moved(q_hat, dT)
    visible = torch.full((b, 1, h, w), 0.8, dtype=torch.float64)
    visible[..., :10] = 0.7  # below the 0.75 threshold: occluded
    q_tilde[..., :10] = q_hat[..., :10]  # occluded points would match perfectly
    delta_T, region = rigid_align(q_hat, q_tilde, visible)
    assert region[..., :10].sum() == 0
    assert region.sum().item() == b * math.ceil(0.25 * h * 10)
    assert torch.allclose(delta_T, dT, atol=1e-9, rtol=0)
    # with a lower threshold the perfectly matching "occluded" points are chosen instead
    _, region_low = rigid_align(q_hat, q_tilde, visible, visible_threshold=0.6)
    assert region_low[..., :10].sum() == region_low.sum()


def test_original_selection_matches_paper_when_all_visible_and_excludes_occluded():
    b, h, w = 2, 32, 64
    q_hat = _cloud(b, h, w, torch.float64, seed=5)
    q_tilde = q_hat + 0.1 * torch.randn(q_hat.shape, generator=torch.Generator().manual_seed(6),
                                        dtype=torch.float64)
    ones = torch.ones(b, 1, h, w, dtype=torch.float64)
    _, r_paper = rigid_align(q_hat, q_tilde, ones)
    _, r_orig = rigid_align(q_hat, q_tilde, ones, selection="original")
    assert torch.equal(r_paper, r_orig)
    visible = ones.clone()
    visible[:, :, :16] = 0.0
    _, r_orig = rigid_align(q_hat, q_tilde, visible, selection="original")
    _, r_paper = rigid_align(q_hat, q_tilde, visible)
    assert r_orig[:, :, :16].sum() == 0
    # the original keeps a quarter of all pixels, the paper a quarter of the visible ones
    assert r_orig.sum().item() == b * h * w // 4
    assert r_paper.sum().item() == b * h * w // 8


def test_relative_selection_ranks_by_distance_over_range():
    """q~ = q^ (1 + e): the relative rule (distance over depth Z) keeps the quarter with the
    smallest e ||q^|| / Z, the paper's the quarter with the smallest e ||q^||, which near points
    win."""
    b, h, w = 1, 16, 20
    q_hat = _cloud(b, h, w, torch.float64, seed=11)
    e = torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(12),
                   dtype=torch.float64) * 0.05
    q_tilde = q_hat * (1 + e)
    ones = torch.ones(b, 1, h, w, dtype=torch.float64)
    _, relative = rigid_align(q_hat, q_tilde, ones, selection="relative")
    _, paper = rigid_align(q_hat, q_tilde, ones)
    k = math.ceil(0.25 * h * w)
    by_e = np.zeros(h * w, bool)
    rel = e * q_hat.norm(dim=1, keepdim=True) / q_hat[:, 2:3]
    by_e[np.argsort(rel.flatten().numpy())[:k]] = True
    by_abs = np.zeros(h * w, bool)
    by_abs[np.argsort((e * q_hat.norm(dim=1, keepdim=True)).flatten().numpy())[:k]] = True
    assert np.array_equal(relative.flatten().numpy() > 0, by_e)
    assert np.array_equal(paper.flatten().numpy() > 0, by_abs)
    assert not np.array_equal(by_e, by_abs)
    with pytest.raises(ValueError, match="selection must be one of"):
        rigid_align(q_hat, q_tilde, ones, selection="nearest")


def test_relative_selection_recovers_the_pose_beside_a_clamped_sky():
    """A street 5-60 m deep with 0.3 % depth noise and a sky where both depth maps sit at the
    clamp of a near-zero disparity (20 km): the clamped sky stays 20 km ahead as the camera
    drives 1 m on. The first cloud carries a pose error of 0.5 degrees and 20 cm. By relative
    distance the sky would be near (1 m of 20 km), fill R and pull the translation to zero; the
    relative rule ranks only points within RELATIVE_MAX_DEPTH, and solves Eq. 3 on the distance
    it ranked by (weights 1 / Z^2), so the pose is recovered to the street's noise."""
    h, w = 30, 60
    g = torch.Generator().manual_seed(8)
    K = torch.tensor([[241.0, 0, w / 2], [0, 241.0, h / 2], [0, 0, 1]], dtype=torch.float64)[None]
    z = 5 + 55 * torch.rand(1, 1, h, w, generator=g, dtype=torch.float64)
    sky = torch.zeros(1, 1, h, w, dtype=torch.bool)
    sky[..., :10, :] = True
    z = torch.where(sky, torch.full_like(z, 2e4), z)
    noise = 0.003 * torch.randn(1, 1, h, w, generator=g, dtype=torch.float64)
    q_tilde = backproject(z * (1 + noise), K)                  # frame-2 points
    q_tilde = torch.where(sky, backproject(z, K) + torch.tensor([0, 0, 1.0], dtype=torch.float64)
                          .view(1, 3, 1, 1), q_tilde)
    error = pose_vec_to_mat(torch.tensor([[0.12, -0.05, 0.15, 0.004, 0.007, -0.002]],
                                         dtype=torch.float64))
    q_hat = _moved(backproject(z, K), error)                    # MotionNet's error on top
    ones = torch.ones(1, 1, h, w, dtype=torch.float64)
    eye = torch.eye(4, dtype=torch.float64)[None]
    dT, region = rigid_align(q_hat, q_tilde, ones, selection="relative")
    street, street_region = rigid_align(q_hat, q_tilde, (~sky).double(), selection="relative")
    assert int((region.bool() & sky).sum()) == 0
    assert torch.equal(region, street_region) and torch.allclose(dT, street, atol=1e-12)
    t_err, r_err = _pose_error(dT @ error, eye)
    assert float(t_err) < 0.1 and float(r_err) < 0.05           # from 20 cm and 0.5 degrees
    # what the rule costs: it prefers far points, which pin the translation least (RESULTS.md)
    paper, paper_region = rigid_align(q_hat, q_tilde, ones)
    assert int((paper_region.bool() & sky).sum()) == 0
    assert float(_pose_error(paper @ error, eye)[0]) < 0.02 < float(t_err)
    # ranked without the depth limit, the sky takes most of R and the translation goes with it
    dist = (q_hat - q_tilde).norm(dim=1) / q_hat[:, 2]
    k = math.ceil(0.25 * h * w)
    unlimited = torch.zeros(h * w, dtype=torch.float64)
    unlimited[dist.flatten().argsort()[:k]] = 1.0
    assert int((unlimited.bool() & sky.flatten()).sum()) > k // 2
    x, y = q_hat.reshape(1, 3, -1), q_tilde.reshape(1, 3, -1)
    for weight in (unlimited, unlimited / x[0, 2] ** 2):
        T = alignment._kabsch(x, y, weight[None], True)
        assert float(_pose_error(T @ error, eye)[0]) > 0.5
    # Eq. 3 on the ranked distance: the region's points weighted by 1 / Z^2
    weights = region.reshape(1, -1)
    assert torch.allclose(alignment._kabsch(x, y, weights / x[:, 2] ** 2, True), dT, atol=1e-12)
    assert not torch.allclose(alignment._kabsch(x, y, weights, True), dT, atol=1e-4)


def test_reflection_guard_mirrored_cloud():
    """Target = mirror image of the source: the unconstrained optimum is a reflection."""
    b, h, w = 2, 10, 10
    q_hat = _cloud(b, h, w, torch.float64, seed=7)
    q_hat = q_hat - q_hat.mean(dim=(2, 3), keepdim=True)
    mirror = torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64).view(1, 3, 1, 1)
    q_tilde = q_hat * mirror
    ones = torch.ones(b, 1, h, w, dtype=torch.float64)
    T_guarded, _ = rigid_align(q_hat, q_tilde, ones, fraction=1.0)
    T_orig, _ = rigid_align(q_hat, q_tilde, ones, fraction=1.0, proper_rotation=False)
    assert torch.allclose(torch.linalg.det(T_guarded[:, :3, :3]),
                          torch.ones(b, dtype=torch.float64))
    assert torch.allclose(torch.linalg.det(T_orig[:, :3, :3]), -torch.ones(b, dtype=torch.float64))
    assert torch.allclose(T_orig[:, :3, :3], torch.diag(mirror.flatten()).expand(b, 3, 3),
                          atol=1e-9)


def test_reflection_guard_near_planar_cloud():
    """A nearly planar patch (a wall, a road) whose thin direction is flipped by noise: the
    original V U^T returns a reflection, the guarded solution the true rotation."""
    b, h, w = 2, 12, 12
    g = torch.Generator().manual_seed(8)
    plane = torch.cat([(torch.rand(b, 2, h, w, generator=g, dtype=torch.float64) - 0.5) * 10,
                       1e-3 * torch.randn(b, 1, h, w, generator=g, dtype=torch.float64)], dim=1)
    true = pose_vec_to_mat(torch.tensor([[0.3, -0.1, 0.2, 0.02, -0.01, 0.05]] * b,
                                        dtype=torch.float64))
    flipped = plane * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64).view(1, 3, 1, 1)
    q_hat, q_tilde = plane, _moved(flipped, true)
    ones = torch.ones(b, 1, h, w, dtype=torch.float64)
    T_guarded, _ = rigid_align(q_hat, q_tilde, ones, fraction=1.0)
    T_orig, _ = rigid_align(q_hat, q_tilde, ones, fraction=1.0, proper_rotation=False)
    assert (torch.linalg.det(T_orig[:, :3, :3]) < -0.99).all()
    assert torch.allclose(torch.linalg.det(T_guarded[:, :3, :3]),
                          torch.ones(b, dtype=torch.float64))
    t_err, r_err = _pose_error(T_guarded, true)
    assert (t_err < 1e-2).all() and (r_err < 0.05).all(), (t_err, r_err)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_identity_on_empty_or_degenerate_region(dtype):
    b, h, w = 4, 8, 8
    q_hat = _cloud(b, h, w, dtype, seed=9)
    q_tilde = q_hat + 1.0
    valid = torch.ones(b, 1, h, w, dtype=dtype)
    valid[0] = 0.0  # empty region
    valid[1] = 0.0
    valid[1, 0, 0, :2] = 1.0  # two points only
    q_hat[2] = 0.0  # all points coincide
    q_hat[3, :, :, :] = torch.linspace(1, 5, h * w, dtype=dtype).view(1, h, w)  # collinear
    q_tilde[3] = q_hat[3] * 2
    delta_T, region = rigid_align(q_hat, q_tilde, valid, fraction=1.0)
    assert torch.isfinite(delta_T).all()
    assert torch.equal(delta_T, torch.eye(4, dtype=dtype).expand(b, 4, 4))
    assert region[0].sum() == 0 and region[1].sum() == 2


def test_non_finite_points_are_never_used():
    b, h, w = 1, 10, 10
    q_hat = _cloud(b, h, w, torch.float64, seed=10)
    dT = pose_vec_to_mat(torch.tensor([[0.1, 0.0, 0.0, 0.0, 0.01, 0.0]], dtype=torch.float64))
    q_tilde = _moved(q_hat, dT)
    q_tilde[0, :, 0, :5] = float("nan")
    q_hat[0, 2, 1, :5] = float("inf")
    delta_T, region = rigid_align(q_hat, q_tilde, torch.ones(b, 1, h, w, dtype=torch.float64),
                                  fraction=1.0)
    assert torch.allclose(delta_T, dT, atol=1e-9, rtol=0)
    assert region.sum() == h * w - 10


def test_no_gradient_flows():
    b, h, w = 2, 8, 8
    q_hat = _cloud(b, h, w, torch.float32, seed=11).requires_grad_()
    q_tilde = (q_hat.detach() + 0.1).requires_grad_()
    delta_T, region = rigid_align(q_hat, q_tilde, torch.ones(b, 1, h, w))
    assert not delta_T.requires_grad and not region.requires_grad
    depth = torch.full((b, 1, h, w), 5.0, requires_grad=True)
    flow = torch.zeros(b, 2, h, w, requires_grad=True)
    T = pose_vec_to_mat(torch.zeros(b, 6, requires_grad=True))
    K = torch.tensor([[10.0, 0, 4], [0, 10.0, 4], [0, 0, 1]]).expand(b, 3, 3)
    T_ref, region = refine_pose(depth, depth, T, K, flow, torch.ones(b, 1, h, w))
    assert not T_ref.requires_grad and not region.requires_grad


def test_iterations_recover_the_pose_after_a_wrong_first_region():
    """MotionNet's pose off by 1.7 degrees of yaw and 10 cm: far static points move by up to a
    metre, so the paper's single region (ranked with that pose) takes in near cars moving 0.5 m
    and the solution is off by 5 cm. Ranked again with the refined pose (ICP-like), the region
    holds static points only and the transform is exact."""
    b, h, w = 1, 30, 40
    q = _cloud(b, h, w, torch.float64, seed=5)
    T_true = pose_vec_to_mat(torch.tensor([[0.0, 0.0, -1.0, 0.0, 0.01, 0.0]], dtype=torch.float64))
    T0 = pose_vec_to_mat(torch.tensor([[0.0, 0.0, -0.9, 0.0, 0.04, 0.0]], dtype=torch.float64))
    q_hat, q_tilde = _moved(q, T0), _moved(q, T_true)
    moving = (torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(6)) < 0.15) \
        & (q[:, 2:3] < 15)
    car = pose_vec_to_mat(torch.tensor([[0.0, 0.0, 0.5, 0.0, 0.0, 0.0]], dtype=torch.float64))
    q_tilde = torch.where(moving, _moved(q_tilde, car), q_tilde)
    ones = torch.ones(b, 1, h, w, dtype=torch.float64)
    want = T_true @ invert_pose(T0)
    once, region1 = rigid_align(q_hat, q_tilde, ones)
    t_once, _ = _pose_error(once, want)
    assert (region1.bool() & moving).sum() >= 10 and (t_once > 0.02).all(), t_once
    for k in (2, 3):
        dT, region = rigid_align(q_hat, q_tilde, ones, iterations=k)
        t_err, r_err = _pose_error(dT, want)
        assert (t_err < 1e-9).all() and (r_err < 1e-6).all(), (k, t_err, r_err)
        assert not (region.bool() & moving).any()
        assert region.sum().item() == math.ceil(0.25 * h * w)


def test_refine_pose_iterations_compose_single_steps():
    """``iterations=2`` is the paper's module applied twice, the second time to its own output."""
    b, h, w = 2, 12, 16
    g = torch.Generator().manual_seed(8)
    K = torch.tensor([[[20.0, 0, 8], [0, 20.0, 6], [0, 0, 1]]]).expand(b, 3, 3)
    d1 = 5 + 20 * torch.rand(b, 1, h, w, generator=g)
    d2 = 5 + 20 * torch.rand(b, 1, h, w, generator=g)
    flow = torch.randn(b, 2, h, w, generator=g)
    vis = torch.ones(b, 1, h, w)
    T = pose_vec_to_mat(torch.tensor([[0.1, 0.0, -1.0, 0.01, 0.02, 0.0]] * b))
    once, _ = refine_pose(d1, d2, T, K, flow, vis)
    twice_by_hand, region_by_hand = refine_pose(d1, d2, once, K, flow, vis)
    twice, region = refine_pose(d1, d2, T, K, flow, vis, iterations=2)
    assert torch.allclose(twice, twice_by_hand, atol=1e-4)
    assert not torch.allclose(twice, once, atol=1e-4)
    # the same region but for float32 near-ties at the cut (by hand, one more float32 rounding)
    assert (region != region_by_hand).sum() <= 2 and region.sum() == region_by_hand.sum()


def test_bad_input_raises():
    q = torch.zeros(1, 3, 4, 4)
    with pytest.raises(ValueError, match="q_hat"):
        rigid_align(torch.zeros(1, 2, 4, 4), q, torch.ones(1, 1, 4, 4))
    with pytest.raises(ValueError, match="valid"):
        rigid_align(q, q, torch.ones(1, 4, 4))
    with pytest.raises(ValueError, match="fraction"):
        rigid_align(q, q, torch.ones(1, 1, 4, 4), fraction=0.0)
    with pytest.raises(ValueError, match="selection"):
        rigid_align(q, q, torch.ones(1, 1, 4, 4), selection="icp")
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="iterations"):
            rigid_align(q, q, torch.ones(1, 1, 4, 4), iterations=bad)
    d, K = torch.ones(1, 1, 4, 4), torch.eye(3).unsqueeze(0)
    with pytest.raises(ValueError, match="visible"):
        refine_pose(d, d, torch.eye(4).unsqueeze(0), K, torch.zeros(1, 2, 4, 4),
                    torch.ones(1, 4, 4))
    with pytest.raises(ValueError, match="depth2"):
        refine_pose(d, torch.ones(1, 1, 4, 5), torch.eye(4).unsqueeze(0), K,
                    torch.zeros(1, 2, 4, 4), d)


# ------------------------------------------------------------------ a scene of planes and a block


def _cast(origin, direction, planes, box, box_pose):
    """Ray parameter t of the first hit (rays ``origin + t * direction``, (N, 3) each) with a set
    of planes ``n . X = d`` and an axis-aligned box moved by ``box_pose``; returns (t, on_box)."""
    ts = []
    for n, d in planes:
        n = torch.tensor(n, dtype=torch.float64)
        denom = direction @ n
        t = (d - origin @ n) / denom
        ts.append(torch.where((denom.abs() > 1e-12) & (t > 0), t, torch.full_like(t, math.inf)))
    t_static = torch.stack(ts).min(dim=0).values
    inv = invert_pose(box_pose.unsqueeze(0))[0]
    o = origin @ inv[:3, :3].T + inv[:3, 3]
    dvec = direction @ inv[:3, :3].T
    lo, hi = (torch.tensor(v, dtype=torch.float64) for v in box)
    with torch.no_grad():
        t1, t2 = (lo - o) / dvec, (hi - o) / dvec
    t_near = torch.minimum(t1, t2).max(dim=1).values
    t_far = torch.maximum(t1, t2).min(dim=1).values
    hit = (t_near <= t_far) & (t_near > 0)
    t_box = torch.where(hit, t_near, torch.full_like(t_near, math.inf))
    on_box = t_box < t_static
    return torch.where(on_box, t_box, t_static), on_box


def _scene(h: int = 64, w: int = 128):
    """Depth of both frames, flow, visibility, K, T12 and the moving-object map of a corridor of
    planes (floor, walls, far wall) with a block that moves by its own rigid motion."""
    K = torch.tensor([[80.0, 0, (w - 1) / 2], [0, 80.0, (h - 1) / 2], [0, 0, 1]],
                     dtype=torch.float64)
    planes = [((0.0, 1.0, 0.0), 1.6), ((1.0, 0.0, 0.0), -7.0), ((1.0, 0.0, 0.0), 7.0),
              ((0.0, 0.0, 1.0), 40.0), ((0.0, -1.0, 0.0), 5.0)]
    box = ((-2.5, -1.0, 9.0), (1.5, 1.6, 11.0))
    box_motion = pose_vec_to_mat(torch.tensor([[0.8, 0.0, -0.6, 0.0, 0.05, 0.0]],
                                              dtype=torch.float64))[0]
    T12 = pose_vec_to_mat(torch.tensor([[0.05, -0.01, -0.9, 0.003, 0.015, -0.002]],
                                       dtype=torch.float64))[0]
    rays = (torch.linalg.inv(K) @ pixel_grid(h, w, torch.float64).reshape(3, -1)).T
    t1, on_box1 = _cast(torch.zeros(1, 3, dtype=torch.float64), rays, planes, box,
                        torch.eye(4, dtype=torch.float64))
    T21 = invert_pose(T12.unsqueeze(0))[0]
    t2, _ = _cast(T21[:3, 3].unsqueeze(0), rays @ T21[:3, :3].T, planes, box, box_motion)
    depth1 = t1.reshape(1, 1, h, w)
    depth2 = t2.reshape(1, 1, h, w)
    obj = on_box1.reshape(1, 1, h, w)
    X1 = backproject(depth1, K.unsqueeze(0))
    X2 = torch.where(obj, transform_points(X1, (T12 @ box_motion).unsqueeze(0)),
                     transform_points(X1, T12.unsqueeze(0)))
    flow = project(X2, K.unsqueeze(0)) - pixel_grid(h, w, torch.float64)[:, :2]
    depth2_seen, in_bounds = backward_warp(depth2, flow)
    visible = in_bounds * ((depth2_seen - X2[:, 2:]).abs() < 0.01 * X2[:, 2:]).double()
    return dict(depth1=depth1, depth2=depth2, flow=flow, visible=visible, K=K.unsqueeze(0),
                T12=T12.unsqueeze(0), obj=obj.double())


def test_refine_pose_on_planes_and_moving_block():
    s = _scene()
    assert 0.06 < s["obj"].mean() < 0.3  # the block covers a good part of the image
    perturb = pose_vec_to_mat(torch.tensor([[0.04, -0.02, 0.06, 0.004, -0.006, 0.003],
                                            [-0.05, 0.03, -0.04, -0.005, 0.004, -0.006]],
                                           dtype=torch.float64))
    batch = {k: v.expand(2, *v.shape[1:]) for k, v in s.items()}
    T_init = perturb @ batch["T12"]
    t0, r0 = _pose_error(T_init, batch["T12"])
    assert (t0 > 0.05).all() and (r0 > 0.3).all()
    for dtype in (torch.float64, torch.float32):
        b = {k: v.to(dtype) for k, v in batch.items()}
        T_ref, region = refine_pose(b["depth1"], b["depth2"], T_init.to(dtype), b["K"],
                                    b["flow"], b["visible"])
        t_err, r_err = _pose_error(T_ref, batch["T12"])
        assert (t_err < 0.01).all(), (dtype, t_err)
        assert (r_err < 0.05).all(), (dtype, r_err)
        moving_in_region = (region * b["obj"]).sum(dim=(1, 2, 3)) / b["obj"].sum(dim=(1, 2, 3))
        assert (moving_in_region < 0.02).all(), moving_in_region
        assert (region <= b["visible"]).all()


# ------------------------------------------------------------------ rendered samples


def _moved_by_itself(sample) -> np.ndarray:
    """Pixels of moving cars that moved by themselves in this pair: their flow differs from the
    rigid flow of the static scene by more than 1 px (a car standing in a queue, or driving
    ahead at the camera's speed, is a moving object of obj_map but moves like the scene here)."""
    depth = torch.from_numpy(sample.depth1)[None, None].double()
    rig = rigid_flow(depth, torch.from_numpy(sample.T12)[None], torch.from_numpy(sample.K)[None])
    diff = np.linalg.norm(rig[0].permute(1, 2, 0).numpy() - sample.flow, axis=-1)
    return (sample.obj_map > 0) & (diff > 1.0)


@functools.lru_cache(maxsize=1)
def rendered_batch(size: tuple[int, int] = (416, 128)):
    """Ground truth of two rendered frames of the synthetic world with moving cars, as a float64
    batch."""
    from udf_lib.data.synthetic import make_world, render_sample

    world = make_world(0)
    samples = []
    for frame in CANDIDATE_FRAMES:
        sample = render_sample(world, frame, size=size)
        if _moved_by_itself(sample).mean() >= MIN_OBJECT_FRACTION:
            samples.append(sample)
        if len(samples) == 2:
            break
    assert len(samples) == 2, f"fewer than two frames of {CANDIDATE_FRAMES} show moving cars"

    def stack(get):
        return torch.stack([torch.from_numpy(np.ascontiguousarray(get(s))).double()
                            for s in samples])

    return dict(depth1=stack(lambda s: s.depth1[None]), depth2=stack(lambda s: s.depth2[None]),
                flow=stack(lambda s: s.flow.transpose(2, 0, 1)),
                visible=stack(lambda s: s.flow_noc_valid[None].astype(np.float64)),
                obj=stack(lambda s: (s.obj_map[None] > 0).astype(np.float64)),
                moved=stack(lambda s: _moved_by_itself(s)[None].astype(np.float64)),
                K=stack(lambda s: s.K), T12=stack(lambda s: s.T12))


@needs_renderer
def test_refine_pose_on_rendered_samples():
    s = rendered_batch()
    perturb = pose_vec_to_mat(torch.tensor([[0.04, -0.02, 0.06, 0.004, -0.006, 0.003],
                                            [-0.05, 0.03, -0.04, -0.005, 0.004, -0.006]],
                                           dtype=torch.float64))
    T_init = perturb @ s["T12"]
    for dtype in (torch.float64, torch.float32):
        b = {k: v.to(dtype) for k, v in s.items()}
        T_ref, region = refine_pose(b["depth1"], b["depth2"], T_init.to(dtype), b["K"],
                                    b["flow"], b["visible"])
        t_err, r_err = _pose_error(T_ref, s["T12"])
        assert (t_err < 0.01).all(), (dtype, t_err)
        assert (r_err < 0.05).all(), (dtype, r_err)
        moved = b["moved"]
        moving_in_region = (region * moved).sum(dim=(1, 2, 3)) / moved.sum(dim=(1, 2, 3))
        assert (moving_in_region < 0.02).all(), moving_in_region
