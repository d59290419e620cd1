"""udf_lib.metrics on hand-computed cases (docs/metrics.md §2-6 and the paper's region-R statistic)."""
import math

import numpy as np
import pytest
import torch

from udf_lib.metrics import (
    EIGEN_DEPTH,
    MD1_KITTI_DEPTH,
    METRIC_KEYS,
    UDF_DEPTH,
    DepthProtocol,
    Ratio,
    aggregate_images,
    ate_over_snippets,
    chain_relative_poses,
    crop_mask,
    depth_errors,
    disparity_error_ratios,
    disparity_errors,
    disparity_outliers,
    disparity_to_depth_for_eval,
    flow_error_ratios,
    flow_errors,
    kitti_focal_from_width,
    kitti_odometry_errors,
    moving_fraction_in_region,
    moving_fraction_in_region_ratio,
    pose_errors,
    prefix_keys,
    relative_poses,
    segmentation_scores,
    snippet_ate,
    trajectory_snippets,
)

CONVERTERS = {
    "numpy64": lambda a: np.asarray(a, dtype=np.float64),
    "numpy32": lambda a: np.asarray(a, dtype=np.float32),
    "torch32": lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32),
    "torch64": lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64),
}


def const_flow(h, w, u, v):
    f = np.zeros((h, w, 2))
    f[..., 0], f[..., 1] = u, v
    return f


def ones(h, w):
    return np.ones((h, w), dtype=bool)


def translation(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def rot_y(a):
    T = np.eye(4)
    c, s = math.cos(a), math.sin(a)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return T


def random_trajectory(n, seed=0):
    """Camera-to-world poses of a smooth random drive (yaw wiggles, about 1 m per frame)."""
    rng = np.random.default_rng(seed)
    rel = [rot_y(rng.normal(0, 0.02)) @ translation(*rng.normal(0, 0.05, 2), -1.0)
           for _ in range(n - 1)]
    return chain_relative_poses(np.stack(rel))


# ---------------------------------------------------------------------------- keys and aggregation


def test_metric_keys_are_the_fixed_ones_and_every_function_fills_its_group():
    assert METRIC_KEYS == (
        "flow.epe_all", "flow.epe_noc", "flow.epe_occ", "flow.epe_move", "flow.epe_static",
        "flow.fl_all", "depth.abs_rel", "depth.sq_rel", "depth.rmse", "depth.rmse_log",
        "depth.a1", "depth.a2", "depth.a3", "disp.d1_all", "mask.pixel_acc", "mask.mean_acc",
        "mask.mean_iou", "mask.fw_iou", "odometry.ate_mean", "odometry.ate_std",
        "odometry.t_err", "odometry.r_err")
    f = const_flow(2, 3, 1.0, 0.0)
    d = np.full((2, 3), 10.0)
    traj = random_trajectory(130)
    produced = {
        **prefix_keys("flow", flow_errors(f, f, ones(2, 3), ones(2, 3), ones(2, 3))),
        **prefix_keys("depth", depth_errors(d, d)),
        **prefix_keys("disp", disparity_errors(d, d)),
        **prefix_keys("mask", segmentation_scores(d, d)),
        **prefix_keys("odometry", ate_over_snippets(traj, traj)),
        **prefix_keys("odometry", kitti_odometry_errors(traj, traj)),
    }
    assert set(METRIC_KEYS) <= set(produced)


def test_pooled_and_per_image_differ_where_they_must():
    # image 1: one labelled pixel with error 10; image 2: three labelled pixels with error 0
    gt1, gt2 = const_flow(1, 1, 0.0, 0.0), const_flow(1, 3, 0.0, 0.0)
    imgs = [flow_error_ratios(const_flow(1, 1, 10.0, 0.0), gt1, ones(1, 1), ones(1, 1)),
            flow_error_ratios(gt2, gt2, ones(1, 3), ones(1, 3))]
    mean = aggregate_images(imgs)
    pooled = aggregate_images(imgs, pooled=True)
    assert mean["epe_all"] == pytest.approx(5.0) and pooled["epe_all"] == pytest.approx(2.5)
    assert mean["fl_all"] == pytest.approx(0.5) and pooled["fl_all"] == pytest.approx(0.25)
    # disparity D1 the same way
    d_imgs = [disparity_error_ratios(np.array([[50.0]]), np.array([[40.0]])),
              disparity_error_ratios(np.full((1, 3), 40.0), np.full((1, 3), 40.0))]
    assert aggregate_images(d_imgs)["d1_all"] == pytest.approx(0.5)
    assert aggregate_images(d_imgs, pooled=True)["d1_all"] == pytest.approx(0.25)


def test_aggregation_nan_policy_and_errors():
    gt = const_flow(1, 2, 0.0, 0.0)
    with_move = flow_error_ratios(const_flow(1, 2, 2.0, 0.0), gt, ones(1, 2), ones(1, 2),
                                  np.array([[1, 0]]))
    without = flow_error_ratios(gt, gt, ones(1, 2), ones(1, 2), np.zeros((1, 2)))
    assert math.isnan(without["epe_move"].value())          # UDF: 0/0, no guard
    assert aggregate_images([with_move, without])["epe_move"] == pytest.approx(2.0)
    assert math.isnan(aggregate_images([with_move, without], skip_nan=False)["epe_move"])
    assert aggregate_images([with_move, without], pooled=True)["epe_move"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="needs Ratio"):
        aggregate_images([{"abs_rel": 0.1}], pooled=True)
    with pytest.raises(ValueError, match="keys"):
        aggregate_images([{"a": 1.0}, {"b": 1.0}])
    with pytest.raises(ValueError, match="empty"):
        aggregate_images([])
    with pytest.raises(ValueError, match="different metrics"):
        Ratio(1, 1, min_den=1.0) + Ratio(1, 1)


# ---------------------------------------------------------------------------- optical flow


@pytest.mark.parametrize("conv", CONVERTERS)
def test_fl_threshold_3px_and_5_percent(conv):
    c = CONVERTERS[conv]
    gt = np.concatenate([const_flow(1, 2, 10.0, 0.0), const_flow(1, 2, 100.0, 0.0)], axis=1)
    # errors: 3.0 px (not > 3), 3.1 px (outlier), 5 px on |gt| = 100 (exactly 5 %, not > 5 %),
    # 6 px (6 %, outlier)
    pred = gt + np.array([3.0, 3.1, 5.0, 6.0])[None, :, None] * np.array([1.0, 0.0])
    out = flow_errors(c(pred), c(gt), ones(1, 4), ones(1, 4), np.array([[1, 1, 0, 0]]))
    assert out["fl_all"] == pytest.approx(0.5)                 # the 3.1 px and 6 px pixels
    assert out["fl_move"] == pytest.approx(0.5) and out["fl_static"] == pytest.approx(0.5)
    assert out["epe_all"] == pytest.approx((3.0 + 3.1 + 5.0 + 6.0) / 4, rel=1e-6)
    exact = flow_errors(c(const_flow(1, 1, 13.0, 0.0)), c(const_flow(1, 1, 10.0, 0.0)),
                        ones(1, 1), ones(1, 1))
    assert exact["fl_all"] == 0.0 and exact["epe_all"] == 3.0


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_predictions_are_outliers(bad):
    """A diverged network predicts NaN / inf: those pixels count as Fl and D1 outliers (a NaN
    fails every comparison, so a naive ``(e > 3) & (e / gt > 0.05)`` would call them perfect)."""
    gt = const_flow(1, 4, 10.0, 0.0)
    pred = gt.copy()
    pred[0, :2, 0] = bad
    out = flow_errors(pred, gt, ones(1, 4), ones(1, 4))
    assert out["fl_all"] == pytest.approx(0.5)
    gt_d = np.full((1, 4), 40.0)
    pred_d = gt_d.copy()
    pred_d[0, 1:] = bad
    for strict in (False, True):
        assert disparity_errors(pred_d, gt_d, strict=strict)["d1_all"] == pytest.approx(0.75)


def test_flow_epe_masks_hand_computed():
    e = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    gt = const_flow(2, 3, 0.0, 0.0)
    pred = np.stack([0.6 * e, 0.8 * e], axis=-1)               # |(0.6e, 0.8e)| = e: an L2 norm
    valid_occ = np.array([[1, 1, 1], [1, 1, 0]])               # A: e = 1..5
    valid_noc = np.array([[1, 1, 1], [0, 0, 0]])               # N: e = 1, 2, 3; O: e = 4, 5
    moving = np.array([[7, 0, 0], [3, 2, 0]])                  # raw obj_map; A and Mv: 1, 4, 5
    out = flow_errors(pred, gt, valid_occ, valid_noc, moving)
    expected = {"epe_all": 3.0, "epe_noc": 2.0, "epe_occ": 4.5, "epe_move": 10 / 3,
                "epe_static": 2.5, "fl_all": 2 / 5, "fl_move": 2 / 3, "fl_static": 0.0}
    assert out.keys() == expected.keys()
    for k, v in expected.items():
        assert out[k] == pytest.approx(v), k
    # no occluded pixel: UDF floors the denominator at 1, giving 0
    assert flow_errors(pred, gt, valid_noc, valid_noc)["epe_occ"] == 0.0
    # KITTI 2012: no object map, no move/static keys
    assert set(flow_errors(pred, gt, valid_occ, valid_noc)) == {"epe_all", "epe_noc", "epe_occ",
                                                                "fl_all"}


def test_flow_bad_input_names_the_argument():
    f = const_flow(2, 3, 0.0, 0.0)
    with pytest.raises(ValueError, match="pred"):
        flow_errors(const_flow(2, 4, 0.0, 0.0), f, ones(2, 3), ones(2, 3))
    with pytest.raises(ValueError, match=r"permute"):
        flow_errors(np.zeros((2, 2, 3)), f, ones(2, 3), ones(2, 3))
    with pytest.raises(ValueError, match="valid_noc"):
        flow_errors(f, f, ones(2, 3), ones(3, 2))
    with pytest.raises(TypeError, match="gt"):
        flow_errors(f, f.tolist(), ones(2, 3), ones(2, 3))


# ---------------------------------------------------------------------------- disparity


def test_d1_greater_equal_versus_strict_at_exactly_3px_and_5_percent():
    gt = np.array([[40.0, 80.0, 75.0, 40.0]])
    # errors: 3 px (7.5 %), 4 px (exactly 5 %), 3 px (4 %: good for both), 3.5 px (bad for both)
    pred = gt + np.array([[3.0, 4.0, 3.0, 3.5]])
    udf = disparity_errors(pred, gt)
    devkit = disparity_errors(pred, gt, strict=True)
    assert udf["d1_all"] == pytest.approx(3 / 4)
    assert devkit["d1_all"] == pytest.approx(1 / 4)
    assert udf["epe"] == pytest.approx(13.5 / 4)


def test_disparity_outliers_per_pixel_hand_computed():
    """The per-pixel D1 outliers (as ``experiments/disparity_gap.py`` bins them): the four
    cases above pixel by pixel, and a NaN prediction is an outlier."""
    gt = np.array([[40.0, 80.0, 75.0, 40.0, 40.0]])
    pred = gt + np.array([[3.0, 4.0, 3.0, 3.5, np.nan]])
    assert disparity_outliers(pred, gt).tolist() == [[True, True, False, True, True]]
    assert disparity_outliers(pred, gt, strict=True).tolist() == [[False, False, False, True,
                                                                    True]]


def test_disparity_masks_hand_computed():
    gt = np.array([[40.0, 40.0, 40.0], [40.0, 40.0, 0.0]])     # last pixel: no GT
    pred = np.array([[40.0, 50.0, 40.0], [50.0, 50.0, 99.0]])  # bad: (0,1), (1,0), (1,1)
    noc = np.array([[1, 1, 1], [0, 0, 0]]) * 256               # a raw disp_noc-like array
    moving = np.array([[0, 1, 0], [0, 1, 0]])
    out = disparity_errors(pred, gt, noc, moving)
    expected = {"epe": 30 / 5, "d1_all": 3 / 5, "d1_noc": 1 / 3, "d1_occ": 1.0,
                "d1_move": 1.0, "d1_static": 1 / 3}
    assert out.keys() == expected.keys()
    for k, v in expected.items():
        assert out[k] == pytest.approx(v), k
    # an empty mask gives rate 0 (UDF's guard), not NaN
    assert disparity_errors(pred, gt, ones(2, 3))["d1_occ"] == 0.0
    with pytest.raises(ValueError, match="pred"):
        disparity_errors(pred[:, :2], gt)


# ---------------------------------------------------------------------------- depth


@pytest.mark.parametrize("conv", CONVERTERS)
def test_constant_depth_error(conv):
    c = CONVERTERS[conv]
    gt = np.full((3, 4), 10.0)
    out = depth_errors(c(gt + 1.0), c(gt))
    expected = {"abs_rel": 0.1, "sq_rel": 0.1, "rmse": 1.0, "rmse_log": math.log(1.1),
                "a1": 1.0, "a2": 1.0, "a3": 1.0}
    for k, v in expected.items():
        assert out[k] == pytest.approx(v, rel=1e-6), k
    # a ratio of exactly 1.25 fails delta < 1.25 (strict) but passes 1.25^2
    scaled = depth_errors(c(gt * 1.25), c(gt))
    assert scaled["a1"] == 0.0 and scaled["a2"] == 1.0 and scaled["a3"] == 1.0


def test_varying_depth_error_hand_computed():
    out = depth_errors(np.array([[11.0, 22.0]]), np.array([[10.0, 20.0]]))
    assert out["abs_rel"] == pytest.approx(0.1)
    assert out["sq_rel"] == pytest.approx((1 / 10 + 4 / 20) / 2)
    assert out["rmse"] == pytest.approx(math.sqrt(2.5))


def test_80m_clamp_under_each_protocol():
    gt = np.array([[100.0, 50.0, 20.0]])
    pred = np.array([[80.0, 90.0, 1e-5]])
    # UDF: GT 100 -> 80 (kept), pred 90 -> 80, pred 1e-5 -> 1e-3
    udf = depth_errors(pred, gt)
    assert udf["abs_rel"] == pytest.approx((0.0 + 30 / 50 + (20 - 1e-3) / 20) / 3)
    assert udf["rmse"] == pytest.approx(math.sqrt((30 ** 2 + (20 - 1e-3) ** 2) / 3))
    # monodepth KITTI split: GT not clamped
    md1 = depth_errors(pred, gt, protocol=MD1_KITTI_DEPTH)
    assert md1["abs_rel"] == pytest.approx((20 / 100 + 30 / 50 + (20 - 1e-3) / 20) / 3)
    # Eigen masking: the 100 m pixel is excluded
    masked = depth_errors(pred, gt, protocol=DepthProtocol(gt_out_of_range="mask"))
    assert masked["abs_rel"] == pytest.approx((30 / 50 + (20 - 1e-3) / 20) / 2)
    # a valid mask restricts the pixels
    assert depth_errors(pred, gt, valid=np.array([[1, 0, 0]]))["abs_rel"] == 0.0


def test_disparity_to_depth_for_eval_follows_udf():
    fx = kitti_focal_from_width(1242)
    assert fx == 721.5377
    disp = np.array([[10.0, 0.0, -2.0]])
    depth = disparity_to_depth_for_eval(disp, fx)
    assert depth[0, 0] == pytest.approx(721.5377 * 0.54 / 10)
    assert depth[0, 1] == math.inf and depth[0, 2] < 0
    gt_depth = disparity_to_depth_for_eval(disp, fx, valid=disp > 0)
    assert gt_depth[0, 1] == pytest.approx(721.5377 * 0.54)      # invalid: disp + 1
    # through the cap: zero disparity -> 80 m, negative -> 1e-3 m
    got = depth_errors(depth, np.array([[38.9630358, 80.0, 1e-3]]))
    assert got["abs_rel"] == pytest.approx(0.0, abs=1e-8)
    with pytest.raises(ValueError, match="width"):
        kitti_focal_from_width(1000)


def test_median_scaling_option_and_crop():
    rng = np.random.default_rng(0)
    gt = rng.uniform(5, 60, (6, 8))
    assert depth_errors(gt / 3, gt)["abs_rel"] == pytest.approx(2 / 3)
    scaled = depth_errors(gt / 3, gt, protocol=DepthProtocol(median_scaling=True))
    assert scaled["abs_rel"] == pytest.approx(0.0, abs=1e-12) and scaled["a1"] == 1.0
    m = crop_mask(375, 1242, "garg")
    ref = np.zeros((375, 1242), dtype=bool)
    ref[153:371, 44:1197] = True
    np.testing.assert_array_equal(m, ref)
    assert EIGEN_DEPTH.crop == "garg" and UDF_DEPTH.crop is None
    with pytest.raises(ValueError, match="gt_out_of_range"):
        DepthProtocol(gt_out_of_range="drop")


# ---------------------------------------------------------------------------- odometry


def test_relative_poses_follow_the_convention_and_chain_back():
    P = random_trajectory(12, seed=3)
    T = relative_poses(P)
    x_world = np.array([1.0, -2.0, 5.0, 1.0])
    for i in range(11):   # a world point seen in camera i maps to camera i+1 by T_{i,i+1}
        np.testing.assert_allclose(T[i] @ np.linalg.inv(P[i]) @ x_world,
                                   np.linalg.inv(P[i + 1]) @ x_world, atol=1e-12)
    np.testing.assert_allclose(chain_relative_poses(T), P, atol=1e-12)
    np.testing.assert_allclose(chain_relative_poses(torch.as_tensor(T[:, :3])), P, atol=1e-12)


def test_snippet_ate_hand_computed_and_scale_forgiven():
    gt = np.stack([np.arange(5.0), np.zeros(5), np.zeros(5)], axis=1)
    assert snippet_ate(gt, 2.0 * gt) == pytest.approx(0.0, abs=1e-12)
    pred = gt.copy()
    pred[4, 1] = 1.0
    # s = 30 / 31; sum of squared errors = 30 (1/31)^2 + (30/31)^2 = 930 / 961; divided by N = 5
    assert snippet_ate(gt, pred) == pytest.approx(math.sqrt(930 / 961) / 5)
    # the first frames are aligned before the scale is fitted
    assert snippet_ate(gt, pred + np.array([3.0, -1.0, 2.0])) == pytest.approx(
        math.sqrt(930 / 961) / 5)


def test_ate_over_snippets_forgives_a_doubled_trajectory():
    P = random_trajectory(40, seed=1)
    rel = relative_poses(P)
    rel[:, :3, 3] *= 2.0                    # MotionNet's poses in another unit
    pred = chain_relative_poses(rel)
    assert trajectory_snippets(P).shape == (36, 5, 3)
    out = ate_over_snippets(P, pred)
    assert out["ate_mean"] == pytest.approx(0.0, abs=1e-12)
    noisy = rel.copy()
    noisy[::3, 0, 3] += 0.1
    pred = chain_relative_poses(noisy)
    out = ate_over_snippets(P, pred)
    # reference: each snippet re-expressed in its first frame by hand, std with ddof = 0
    per_snippet = [snippet_ate((np.linalg.inv(P[i]) @ P[i:i + 5])[:, :3, 3],
                               (np.linalg.inv(pred[i]) @ pred[i:i + 5])[:, :3, 3])
                   for i in range(36)]
    assert out["ate_mean"] > 1e-3
    assert out["ate_mean"] == pytest.approx(np.mean(per_snippet))
    assert out["ate_std"] == pytest.approx(np.std(per_snippet))
    with pytest.raises(ValueError, match="differ"):
        ate_over_snippets(P, P[:-1])


def segments(n, first, lengths=range(100, 801, 100)):
    """(start, L, number of frames) of each segment of a straight drive at 1 m per frame."""
    return [(f, L, L + 1) for f in range(first, n, 10) for L in lengths if f + L + 1 < n]


def test_r_err_of_a_constant_heading_error():
    n, eps = 1000, 1e-3
    gt = np.stack([translation(0, 0, float(k)) for k in range(n)])
    rel = relative_poses(gt)
    pred = chain_relative_poses(rot_y(eps) @ rel)   # every frame turns eps too far
    segs = segments(n, 9)
    expected = np.mean([m * eps / L for _, L, m in segs]) * 180 / math.pi * 100
    out = kitti_odometry_errors(gt, pred)
    assert out["r_err"] == pytest.approx(expected, rel=1e-9)
    assert out["t_err"] > 0


def test_t_err_of_a_one_percent_scale_error():
    n = 1000
    gt = np.stack([translation(0, 0, float(k)) for k in range(n)])
    pred = np.stack([translation(0, 0, 1.01 * k) for k in range(n)])
    for first in (9, 0):
        expected = 100 * np.mean([0.01 * m / L for _, L, m in segments(n, first)])
        out = kitti_odometry_errors(gt, pred, first=first)
        assert out["t_err"] == pytest.approx(expected, rel=1e-9)
        assert out["t_err"] == pytest.approx(1.0, rel=0.01)
        assert out["r_err"] == pytest.approx(0.0, abs=1e-9)


def test_pose_errors_hand_computed():
    """E = T_ref^-1 T: a turn of 0.3 rad about y after 2 m forward is 2 m and 0.3 rad off the
    identity, whichever pose is the reference; KITTI's 3 x 4 rows and float32 tensors too."""
    T = translation(0, 0, 2.0) @ rot_y(0.3)
    ref = np.stack([np.eye(4), T])
    t, r = pose_errors(np.stack([T, T]), ref)
    np.testing.assert_allclose(t, [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(r, [0.3, 0.0], atol=1e-7)
    t_back, r_back = pose_errors(ref, np.stack([T, T]))
    np.testing.assert_allclose((t_back, r_back), (t, r), atol=1e-7)
    t32, r32 = pose_errors(torch.tensor(T[None, :3], dtype=torch.float32), np.eye(4)[None])
    assert t32 == pytest.approx([2.0], abs=1e-6) and r32 == pytest.approx([0.3], abs=1e-4)
    with pytest.raises(ValueError, match="one shape"):
        pose_errors(ref, ref[:1])


def test_first_start_frame_matters_and_short_drives_give_nan():
    n = 300
    gt = np.stack([translation(0, 0, float(k)) for k in range(n)])
    rel = relative_poses(gt)
    rel[0] = rot_y(0.05) @ rel[0]          # one wrong turn between frames 0 and 1
    pred = chain_relative_poses(rel)
    assert kitti_odometry_errors(gt, pred, first=0)["r_err"] > 0.1
    assert kitti_odometry_errors(gt, pred, first=9)["r_err"] == pytest.approx(0.0, abs=1e-9)
    short = kitti_odometry_errors(gt[:90], pred[:90])
    assert math.isnan(short["t_err"]) and math.isnan(short["r_err"])


# ------------------------------------------------------------------ segmentation, region R


def test_segmentation_hand_computed():
    out = segmentation_scores(np.array([[1, 0, 0, 0, 1]]), np.array([[1, 1, 0, 0, 0]]))
    # t = (3, 2), p = (3, 2), n = (2, 1): IoU = (2/4, 1/3)
    expected = {"pixel_acc": 3 / 5, "mean_acc": (2 / 3 + 1 / 2) / 2,
                "mean_iou": (1 / 2 + 1 / 3) / 2, "fw_iou": (3 / 2 + 2 / 3) / 5}
    for k, v in expected.items():
        assert out[k] == pytest.approx(v), k


def test_segmentation_quirks_of_the_reference():
    # no moving GT pixel: one GT class, the predicted moving pixel only lowers IoU_static
    no_fg = segmentation_scores(np.array([[1, 0, 0, 0]]), np.zeros((1, 4)))
    for k in ("pixel_acc", "mean_acc", "mean_iou", "fw_iou"):
        assert no_fg[k] == pytest.approx(3 / 4), k
    # empty prediction: IoU_moving = 0, mean_iou = IoU_static / 2
    empty = segmentation_scores(np.zeros((1, 4)), np.array([[1, 1, 0, 0]]))
    assert empty == pytest.approx({"pixel_acc": 0.5, "mean_acc": 0.5, "mean_iou": 0.25,
                                   "fw_iou": 0.25})
    # soft prediction: moving where >= 0.5; obj_map ids as GT
    soft = segmentation_scores(torch.tensor([[0.5, 0.49, 0.7]]), np.array([[3, 0, 1]]))
    assert soft["mean_iou"] == 1.0


def test_moving_fraction_in_region_is_a_fraction_of_the_moving_pixels():
    assert moving_fraction_in_region(np.array([[1, 1, 0, 0]]), np.array([[1, 0, 1, 1]])) == \
        pytest.approx(1 / 3)
    imgs = [{"r": moving_fraction_in_region_ratio(np.array([[1, 0]]), np.array([[1, 0]]))},
            {"r": moving_fraction_in_region_ratio(np.zeros((1, 3)), np.ones((1, 3)))}]
    assert aggregate_images(imgs)["r"] == pytest.approx(0.5)
    assert aggregate_images(imgs, pooled=True)["r"] == pytest.approx(0.25)
    assert math.isnan(moving_fraction_in_region(np.ones((2, 2)), np.zeros((2, 2))))


# ------------------------------------------------------------------ ground truth as prediction


@pytest.mark.parametrize("conv", ["numpy64", "torch32"])
def test_ground_truth_as_prediction_is_perfect_everywhere(conv):
    c = CONVERTERS[conv]
    rng = np.random.default_rng(2)
    h, w = 5, 7
    flow = rng.normal(0, 20, (h, w, 2))
    occ = rng.random((h, w)) > 0.2
    noc = occ & (rng.random((h, w)) > 0.3)
    moving = rng.random((h, w)) > 0.6
    f = flow_errors(c(flow), c(flow), occ, noc, moving)
    assert all(v == 0.0 for v in f.values()), f
    disp = rng.uniform(0, 100, (h, w)) * (rng.random((h, w)) > 0.2)
    d = disparity_errors(c(disp), c(disp), disp > 0, moving)
    assert all(v == 0.0 for v in d.values()), d
    depth = rng.uniform(1, 100, (h, w))
    z = depth_errors(c(depth), c(depth))
    assert z["abs_rel"] == z["sq_rel"] == z["rmse"] == z["rmse_log"] == 0.0
    assert z["a1"] == z["a2"] == z["a3"] == 1.0
    s = segmentation_scores(c(moving), c(moving))
    assert all(v == 1.0 for v in s.values()), s
    P = random_trajectory(150)
    assert ate_over_snippets(c(P), c(P))["ate_mean"] == pytest.approx(0.0, abs=1e-5)
    o = kitti_odometry_errors(c(P), c(P), first=0)
    assert o["t_err"] == pytest.approx(0.0, abs=1e-4) and o["r_err"] == pytest.approx(0.0, abs=1e-3)


def test_snippet_ate_of_a_standing_prediction_is_the_gt_path_length_term():
    """A prediction that never moves (identity poses) has no scale to fit: s = 0 and the ATE is
    sqrt(sum ||gt_j||^2) / N on every snippet. Without an exact origin the fitted scale becomes
    rounding noise over rounding noise."""
    from udf_lib.metrics import ate_over_snippets
    n = 12
    gt = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.linspace(0, 0.5, n)
    gt[:, 0, 0], gt[:, 0, 2], gt[:, 2, 0], gt[:, 2, 2] = np.cos(yaw), np.sin(yaw), -np.sin(yaw), np.cos(yaw)
    gt[:, 0, 3], gt[:, 2, 3] = np.cumsum(np.sin(yaw)), np.cumsum(np.cos(yaw))
    pred = np.tile(np.eye(4), (n, 1, 1))
    res = ate_over_snippets(gt, pred)
    from udf_lib.metrics import trajectory_snippets
    snip = trajectory_snippets(gt)
    expected = np.sqrt((snip ** 2).sum(axis=(1, 2))) / 5
    assert res["ate_mean"] == pytest.approx(expected.mean(), rel=1e-9)
