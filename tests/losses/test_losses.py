"""Tests of udf_lib.losses: SSIM, Psi, smoothness, stereo, rigid and consistency losses, stages."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from udf_lib import losses as L
from udf_lib.motion_mask import motion_mask
from udf_lib.geometry import pose_vec_to_mat, rigid_flow
from udf_lib.warp import backward_warp

B, H, W = 2, 24, 32


def _rand(*shape, seed=0, dtype=torch.float32):
    return torch.rand(*shape, generator=torch.Generator().manual_seed(seed), dtype=dtype)


def _smooth_image(b=B, h=H, w=W, seed=0, dtype=torch.float32):
    """A textured image that bilinear warping reproduces well (blurred noise)."""
    img = _rand(b, 3, h, w, seed=seed, dtype=torch.float64)
    img = torch.nn.functional.avg_pool2d(img, 3, 1, padding=1, count_include_pad=False)
    return img.to(dtype)


def _K(b=B, h=H, w=W, dtype=torch.float32):
    return torch.tensor([[0.8 * w, 0, (w - 1) / 2], [0, 0.8 * w, (h - 1) / 2], [0, 0, 1]],
                        dtype=dtype).expand(b, 3, 3)


# ------------------------------------------------------------------ pyramids


def test_image_pyramid_matches_opencv_area_resize():
    img = _rand(B, 3, H, W, seed=1, dtype=torch.float64)
    pyr = L.image_pyramid(img, 4)
    assert [p.shape[-2:] for p in pyr] == [(H >> s, W >> s) for s in range(4)]
    for s, p in enumerate(pyr):
        hwc = img[1].permute(1, 2, 0).numpy()
        ref = cv2.resize(hwc, (W >> s, H >> s), interpolation=cv2.INTER_AREA)
        np.testing.assert_allclose(p[1].permute(1, 2, 0).numpy(), ref, atol=1e-12)
    with pytest.raises(ValueError, match="divisible"):
        L.image_pyramid(torch.zeros(1, 3, 30, 48), 4)


def test_intrinsics_and_depth_pyramids():
    K = _K()
    Ks = L.intrinsics_pyramid(K, 3)
    assert torch.allclose(Ks[2][:, :2], K[:, :2] / 4)
    assert torch.equal(Ks[2][:, 2], K[:, 2])
    # the same scene: disparity in pixels halves with the resolution, the depth does not change
    disps = [torch.full((B, 2, H >> s, W >> s), 8.0 / 2 ** s) for s in range(3)]
    depths = L.depth_pyramid(disps, Ks, baseline=0.5)
    for d in depths:
        assert d.shape[1] == 1
        assert torch.allclose(d, torch.full_like(d, 0.5 * K[0, 0, 0].item() / 8.0))


# ------------------------------------------------------------------ SSIM


def _ssim_reference(x: np.ndarray, y: np.ndarray, pad: bool) -> np.ndarray:
    """Float64 SSIM with explicit 3x3 windows (population (co)variances)."""
    if pad:
        x = np.pad(x, ((0, 0), (0, 0), (1, 1), (1, 1)), mode="reflect")
        y = np.pad(y, ((0, 0), (0, 0), (1, 1), (1, 1)), mode="reflect")
    b, c, h, w = x.shape
    out = np.zeros((b, c, h - 2, w - 2))
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    for n in range(b):
        for k in range(c):
            for i in range(h - 2):
                for j in range(w - 2):
                    wx, wy = x[n, k, i:i + 3, j:j + 3], y[n, k, i:i + 3, j:j + 3]
                    mx, my = wx.mean(), wy.mean()
                    vx, vy = ((wx - mx) ** 2).mean(), ((wy - my) ** 2).mean()
                    cxy = ((wx - mx) * (wy - my)).mean()
                    out[n, k, i, j] = ((2 * mx * my + c1) * (2 * cxy + c2)
                                       / ((mx ** 2 + my ** 2 + c1) * (vx + vy + c2)))
    return out


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 2e-4)])
@pytest.mark.parametrize("padding", ["valid", "reflect"])
def test_ssim_matches_float64_reference(dtype, tol, padding):
    x = _rand(2, 3, 9, 11, seed=2, dtype=torch.float64)
    y = (0.7 * x + 0.3 * _rand(2, 3, 9, 11, seed=3, dtype=torch.float64)).clamp(0, 1)
    got = L.ssim(x.to(dtype), y.to(dtype), padding)
    ref = _ssim_reference(x.numpy(), y.numpy(), pad=padding == "reflect")
    assert got.dtype == dtype and got.shape == ref.shape
    np.testing.assert_allclose(got.double().numpy(), ref, atol=tol, rtol=0)
    d = L.dssim(x.to(dtype), y.to(dtype), padding)
    np.testing.assert_allclose(d.double().numpy(), np.clip((1 - ref) / 2, 0, 1), atol=tol, rtol=0)


def test_box_mean3_equals_avg_pool_values_and_gradients():
    x = _rand(2, 3, 9, 11, seed=7, dtype=torch.float64).requires_grad_()
    got, ref = L.box_mean3(x), torch.nn.functional.avg_pool2d(x, 3, 1)
    assert got.shape == ref.shape == (2, 3, 7, 9)
    torch.testing.assert_close(got, ref, rtol=0, atol=1e-12)
    w = _rand(2, 3, 7, 9, seed=8, dtype=torch.float64)
    g1, = torch.autograd.grad((got * w).sum(), x)
    g2, = torch.autograd.grad((ref * w).sum(), x)
    torch.testing.assert_close(g1, g2, rtol=0, atol=1e-12)


def test_ssim_of_identical_images_is_one():
    x = _rand(B, 3, 8, 8, seed=4)
    assert torch.allclose(L.ssim(x, x), torch.ones(B, 3, 6, 6), atol=1e-5)
    assert L.dssim(x, x).abs().max() < 1e-5


# ------------------------------------------------------------------ photometric term


@pytest.mark.parametrize("style", ["paper", "original"])
def test_psi_zero_for_perfect_reconstruction_and_increasing_with_error(style):
    img = _smooth_image()
    mask = (_rand(B, 1, H, W, seed=5) > 0.3).float()
    assert L.photometric_loss(img, img.clone(), mask, style=style) < 1e-6
    noise = _rand(B, 3, H, W, seed=6) - 0.5
    values = [L.photometric_loss(img, (img + a * noise).clamp(0, 1), mask, style=style).item()
              for a in (0.02, 0.05, 0.1, 0.2, 0.4)]
    assert all(a < b for a, b in zip(values, values[1:])), values


def test_psi_paper_formula_and_mask_normalisation():
    img, rec = _smooth_image(seed=7), _smooth_image(seed=8)
    mask = _rand(B, 1, H, W, seed=9)
    alpha = 0.85
    error = alpha * L.dssim(img, rec, "reflect") + (1 - alpha) * (img - rec).abs()
    expected = (error.mean(1, keepdim=True) * mask).sum() / mask.sum()
    assert torch.allclose(L.photometric_loss(img, rec, mask, alpha), expected, rtol=1e-5)
    # errors outside the mask do not count; scaling the mask does not change the value
    half = torch.zeros(B, 1, H, W)
    half[..., : W // 2] = 1.0
    rec2 = img.clone()
    rec2[..., W // 2 + 2:] = 1 - img[..., W // 2 + 2:]
    assert L.photometric_loss(img, rec2, half) < 1e-6
    assert torch.allclose(L.photometric_loss(img, rec, 3 * mask),
                          L.photometric_loss(img, rec, mask))


def test_psi_original_formula():
    img, rec = _smooth_image(seed=10), _smooth_image(seed=11)
    mask = (_rand(B, 1, H, W, seed=12) > 0.5).float()
    norm = _rand(B, 1, H, W, seed=13)
    l1 = ((rec - img).abs() * mask).mean() / norm.mean()
    ss = L.dssim(rec * mask, img * mask).mean() / norm.mean()
    got = L.photometric_loss(img, rec, mask, 0.85, "original", norm_mask=norm)
    assert torch.allclose(got, 0.15 * l1 + 0.85 * ss, rtol=1e-5)
    with pytest.raises(ValueError, match="norm_mask"):
        L.photometric_loss(img, rec, mask, norm_mask=norm)


# ------------------------------------------------------------------ smoothness


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_smoothness_zero_for_affine_flow(dtype):
    v, u = torch.meshgrid(torch.arange(H, dtype=dtype), torch.arange(W, dtype=dtype),
                          indexing="ij")
    a = torch.randn(B, 2, 3, generator=torch.Generator().manual_seed(14)).to(dtype)
    flow = a[..., 0, None, None] * u + a[..., 1, None, None] * v + 10 * a[..., 2, None, None]
    img = _rand(B, 3, H, W, seed=15, dtype=dtype)
    assert L.smoothness_loss(flow, img).abs() < 1e-4
    assert L.smoothness_loss(flow + 0.1 * u ** 2, img) > 1e-3


def test_smoothness_analytic_values_and_edge_weight():
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64),
                          torch.arange(W, dtype=torch.float64), indexing="ij")
    flow = torch.stack([0.5 * u ** 2, torch.zeros_like(u)]).expand(B, 2, H, W)
    flat = torch.full((B, 3, H, W), 0.5, dtype=torch.float64)
    # d2/du2 (0.5 u^2) = 1 on channel 0, 0 on channel 1: mean |.| over channels = 0.5
    assert torch.allclose(L.smoothness_loss(flow, flat), torch.tensor(0.5, dtype=torch.float64))
    assert torch.allclose(L.smoothness_loss(flow, flat, direction_weights=(0.0, 1.0)),
                          torch.tensor(0.0, dtype=torch.float64))
    # an image whose value rises by 0.1 per column: weight exp(-10 * 0.1)
    ramp = (0.1 * u).expand(B, 3, H, W)
    assert torch.allclose(L.smoothness_loss(flow, ramp, beta=10.0),
                          torch.tensor(0.5 * np.exp(-1.0), dtype=torch.float64))
    # the mask restricts the region; the normaliser stays N (all pixels)
    mask = torch.zeros(B, 1, H, W, dtype=torch.float64)
    mask[..., : W // 2] = 1.0
    expected = 0.5 * (W // 2 - 1) / (W - 2)
    assert torch.allclose(L.smoothness_loss(flow, flat, mask), torch.tensor(expected,
                                                                            dtype=torch.float64))


# ------------------------------------------------------------------ stereo


def _stereo_pair(d: int):
    """A left image and the right image of a fronto-parallel scene at constant disparity d."""
    wide = _smooth_image(w=W + d, seed=16)
    return wide[..., :W], wide[..., d:]  # left(u) = right(u - d), right(u) = left(u + d)


def test_stereo_loss_prefers_the_true_disparity():
    d = 4
    left, right = _stereo_pair(d)
    lefts, rights = L.image_pyramid(left, 2), L.image_pyramid(right, 2)
    values = {}
    for guess in (d - 2, d, d + 2):
        disps = [torch.full((B, 2, H >> s, W >> s), guess / 2 ** s) for s in range(2)]
        total, terms = L.stereo_loss(lefts, rights, disps)
        values[guess] = terms["st_image"].item()
        assert terms["st_smooth"].abs() < 1e-7 and terms["st_lr"].abs() < 1e-7
        assert torch.allclose(total, terms["st_image"])
    assert values[d] < 0.5 * min(values[d - 2], values[d + 2]), values


def test_stereo_scale_weights_original_quirk():
    v = torch.arange(H, dtype=torch.float32).view(1, 1, H, 1).expand(B, 2, H, W)
    lefts = rights = L.image_pyramid(torch.full((B, 3, H, W), 0.5), 4)
    disps = [(0.01 * v[..., :: 2 ** s, :: 2 ** s] ** 2) for s in range(4)]  # y-variation only
    paper = L.stereo_loss(lefts, rights, disps)[1]["st_smooth"]
    orig = L.stereo_loss(lefts, rights, disps, L.LossConfig(stereo_scale_weights="original"))[1]
    assert torch.allclose(orig["st_smooth"] * 16, paper, rtol=1e-5)


def test_stereo_gradient_reaches_disparity():
    d = 3
    left, right = _stereo_pair(d)
    disp = torch.full((B, 2, H, W), 2.0, requires_grad=True)
    total, _ = L.stereo_loss([left], [right], [disp])
    (g,) = torch.autograd.grad(total, disp)
    assert torch.isfinite(g).all() and g.abs().sum() > 0


# ------------------------------------------------------------------ rigid and consistency


def test_rigid_loss_zero_for_true_rigid_flow_and_original_normaliser():
    img2 = _smooth_image(seed=17, dtype=torch.float64)
    depth = 5 + _rand(B, 1, H, W, seed=18, dtype=torch.float64)
    T = pose_vec_to_mat(torch.tensor([[0.1, 0.0, -0.2, 0.0, 0.01, 0.0]] * B, dtype=torch.float64))
    flow = rigid_flow(depth, T, _K(dtype=torch.float64))
    img1 = backward_warp(img2, flow)[0]
    vis = torch.ones(B, 1, H, W, dtype=torch.float64)
    assert L.rigid_loss(img1, img2, flow, vis) < 1e-12
    motion = torch.zeros_like(vis)
    motion[..., : W // 2] = 1.0
    wrong = img1.flip(-1)
    paper = L.rigid_loss(wrong, img2, flow, vis, motion)
    orig = L.rigid_loss(wrong, img2, flow, vis, motion, style="original")
    expected_orig = L.photometric_loss(wrong, img1, vis * (1 - motion), 0.85, "original",
                                       norm_mask=vis)
    assert torch.allclose(orig, expected_orig)
    assert torch.allclose(paper, L.photometric_loss(wrong, img1, vis * (1 - motion)))


@pytest.mark.parametrize("penalty", ["l1", "charbonnier"])
def test_consistency_loss_value_and_stop_gradient(penalty):
    opt = torch.randn(B, 2, H, W, requires_grad=True)
    rig = torch.randn(B, 2, H, W, requires_grad=True)
    motion = (_rand(B, 1, H, W, seed=19) > 0.5).float()
    loss = L.consistency_loss(opt, rig, motion, penalty)
    diff = (opt - rig).detach()
    err = diff.abs() if penalty == "l1" else (diff ** 2 + 1e-6) ** 0.45
    assert torch.allclose(loss, (err * (1 - motion)).sum() / (B * 2 * H * W))
    loss.backward()
    assert rig.grad is None
    assert opt.grad.abs().sum() > 0
    assert (opt.grad * motion).abs().sum() == 0  # moving pixels get no pull


# ------------------------------------------------------------------ stage totals


def _batch(n_scales=3, seed=20, dtype=torch.float32):
    """Inputs of the stage losses over scales, with gradient leaves."""
    left1 = L.image_pyramid(_smooth_image(seed=seed, dtype=dtype), n_scales)
    left2 = L.image_pyramid(_smooth_image(seed=seed + 1, dtype=dtype), n_scales)
    right1 = L.image_pyramid(_smooth_image(seed=seed + 2, dtype=dtype), n_scales)
    K = L.intrinsics_pyramid(_K(dtype=dtype), n_scales)
    flows = [(3 * torch.randn(B, 2, H >> s, W >> s, dtype=dtype)).requires_grad_()
             for s in range(n_scales)]
    disps = [(2 + _rand(B, 2, H >> s, W >> s, seed=s, dtype=dtype)).requires_grad_()
             for s in range(n_scales)]
    depths = L.depth_pyramid(disps, K, 0.5)
    visible = [(_rand(B, 1, H >> s, W >> s, seed=30 + s, dtype=dtype) > 0.2).to(dtype)
               for s in range(n_scales)]
    pose = (0.01 * torch.randn(B, 6, dtype=dtype)).requires_grad_()
    T12 = pose_vec_to_mat(pose)
    T_ref = pose_vec_to_mat(pose.detach() + 0.001)
    return dict(left1=left1, left2=left2, right1=right1, K=K, flow12=flows, disp1=disps,
                depth1=depths, visible1=visible, T12=T12, T12_refined=T_ref, pose=pose)


def _stage(stage, b, config=L.LossConfig()):
    if stage == 1:
        return L.stage1_loss(b["left1"], b["left2"], b["flow12"], b["visible1"], config)
    if stage == 2:
        return L.stage2_loss(b["left1"], b["right1"], b["left2"], b["disp1"], b["depth1"], b["K"],
                             b["T12"], b["visible1"], config)
    return L.stage3_loss(b["left1"], b["right1"], b["left2"], b["flow12"], b["disp1"],
                         b["depth1"], b["K"], b["T12"], b["T12_refined"], b["visible1"], config)


def test_loss_config_defaults_are_the_papers():
    c = L.LossConfig()
    assert [c.lambda_sm, c.lambda_st, c.lambda_rig, c.lambda_con, c.alpha, c.beta, c.delta] == \
        [10.0, 1.0, 10.0, 0.01, 0.85, 10.0, 3.0]
    o = L.LossConfig.original()
    assert (o.delta, o.photometric, o.smooth_flow_scale, o.consistency_penalty) == \
        (4.0, "original", 1 / 40, "charbonnier")
    with pytest.raises(ValueError, match="alpha"):
        L.LossConfig(alpha=1.5)
    with pytest.raises(ValueError, match="photometric"):
        L.LossConfig(photometric="ssim")


def test_stage_totals_are_the_weighted_sums_of_their_terms():
    b = _batch()
    c = L.LossConfig(lambda_sm=2.0, lambda_st=3.0, lambda_rig=5.0, lambda_con=7.0)
    t1, d1 = _stage(1, b, c)
    assert torch.allclose(t1, d1["opt_ph"] + 2 * d1["opt_sm"])
    # stage 1 smooths the whole image (M1 = 1)
    assert torch.allclose(d1["opt_sm"], sum(L.smoothness_loss(f, i)
                                            for f, i in zip(b["flow12"], b["left1"])))
    t2, d2 = _stage(2, b, c)
    assert torch.allclose(t2, 3 * d2["st"] + 5 * d2["rig1"])
    t3, d3 = _stage(3, b, c)
    assert torch.allclose(t3, d3["opt_ph"] + 2 * d3["opt_sm"] + 3 * d3["st"] + 5 * d3["rig"]
                          + 7 * d3["con"])
    assert torch.allclose(d3["rig"], d3["rig1"] + d3["rig2"])
    assert torch.allclose(d3["st"], d2["st"]) and torch.allclose(d3["opt_ph"], d1["opt_ph"])
    assert d1["total"] is t1 and d2["total"] is t2 and d3["total"] is t3


def test_stage2_is_the_rigid_term_with_empty_motion_mask():
    """Stage 2 takes no optical flow, so no M1 can enter it; its l_rig^1 is stage 3's l_rig^1 for
    M1 = 0, and differs from it as soon as M1 is not empty."""
    b = _batch()
    b["T12_refined"] = b["T12"].detach()
    rig_ref = [rigid_flow(d, b["T12_refined"], k).detach() for d, k in zip(b["depth1"], b["K"])]
    _, d2 = _stage(2, b)
    _, d3_static = _stage(3, dict(b, flow12=rig_ref))  # optical = rigid flow: M1 = 0
    assert torch.allclose(d2["rig1"], d3_static["rig1"])
    moved = [f + 50.0 for f in rig_ref]  # every visible pixel moving
    _, d3_moving = _stage(3, dict(b, flow12=moved))
    assert not torch.allclose(d2["rig1"], d3_moving["rig1"])
    _, d2_again = _stage(2, dict(b, flow12=moved))
    assert torch.equal(d2_again["rig1"], d2["rig1"])


def test_stage3_gradient_routing():
    """l_con reaches the optical flow only; l_rig^1 the pose (not the depth, by default); l_rig^2
    the depth (not the pose); no term reaches the refined pose."""
    b = _batch()
    b["T12_refined"] = b["T12_refined"].requires_grad_()
    _, terms = _stage(3, b)
    leaves = {"flow": b["flow12"][0], "disp": b["disp1"][0], "pose": b["pose"],
              "T_ref": b["T12_refined"]}

    def reached(term):
        grads = torch.autograd.grad(terms[term], list(leaves.values()), retain_graph=True,
                                    allow_unused=True)
        return {k for k, g in zip(leaves, grads) if g is not None and g.abs().sum() > 0}

    assert reached("con") == {"flow"}
    assert reached("rig1") == {"pose"}
    assert reached("rig2") == {"disp"}
    assert reached("opt_ph") == {"flow"} and reached("st") == {"disp"}
    _, terms_dg = _stage(3, b, L.LossConfig(rig1_depth_gradient=True))
    g = torch.autograd.grad(terms_dg["rig1"], b["disp1"][0], allow_unused=True)[0]
    assert g is not None and g.abs().sum() > 0


def test_stage3_masks_follow_motion_mask():
    b = _batch(n_scales=2)
    _, terms = _stage(3, b)
    expected = 0.0
    for s, (f, d, k, v, i1) in enumerate(zip(b["flow12"], b["depth1"], b["K"], b["visible1"],
                                             b["left1"])):
        rig = rigid_flow(d, b["T12_refined"], k)
        m = motion_mask(f, rig, v, 3.0, s)
        assert 0 < m.mean() < 1
        expected = expected + L.smoothness_loss(f, i1, m)
    assert torch.allclose(terms["opt_sm"], expected)


def test_stage3_moving_photometric_option():
    """options.lambda_move adds lambda_move * sum_s Psi(L1, L~1, O1 M1) to stage 3's total (the
    paper's loss, and no extra term, at 0); the term reaches the optical flow alone, and is 0
    where nothing moves (F_opt = F_rig')."""
    from udf_lib.pipeline import Figure2
    from udf_lib.train.options import ImagePyramids, add_option_terms
    from udf_lib.train_config import TrainConfig

    b = _batch(n_scales=2)
    config = TrainConfig.preset("paper")
    img = ImagePyramids(b["left1"], b["right1"], b["left2"])

    def with_option(batch, weight):
        out = Figure2(K=batch["K"], flow12=batch["flow12"], visible1=batch["visible1"],
                      disp1=batch["disp1"], depth1=batch["depth1"], T12=batch["T12"],
                      T12_refined=batch["T12_refined"])
        total, terms = _stage(3, batch)
        return add_option_terms(3, total, dict(terms), out, img, batch["depth1"],
                                config.set("options.lambda_move", weight))

    total0, terms0 = with_option(b, 0.0)
    assert "opt_ph_move" not in terms0
    total, terms = with_option(b, 2.0)
    expected = 0.0
    for s, (f, d, k, v, i1, i2) in enumerate(zip(b["flow12"], b["depth1"], b["K"],
                                                 b["visible1"], b["left1"], b["left2"])):
        m = motion_mask(f, rigid_flow(d, b["T12_refined"], k), v, 3.0, s)
        assert 0 < m.mean() < 1
        recon = backward_warp(i2, f)[0]
        err = (0.85 * L.dssim(i1, recon, "reflect") + 0.15 * (i1 - recon).abs()).mean(1, True)
        expected = expected + (err * v * m).sum() / (v * m).sum()
    assert torch.allclose(terms["opt_ph_move"], expected)
    assert torch.allclose(total, total0 + 2.0 * expected)
    assert torch.allclose(terms["total"], total)
    leaves = [b["flow12"][0], b["disp1"][0], b["pose"]]
    grads = torch.autograd.grad(terms["opt_ph_move"], leaves, allow_unused=True)
    assert grads[0] is not None and grads[0].abs().sum() > 0
    assert all(g is None or g.abs().sum() == 0 for g in grads[1:])
    still = dict(b, flow12=[rigid_flow(d, b["T12_refined"], k).detach()
                            for d, k in zip(b["depth1"], b["K"])])
    _, terms_still = with_option(still, 2.0)
    assert terms_still["opt_ph_move"] == 0


@pytest.mark.parametrize("config", [L.LossConfig(), L.LossConfig.original()],
                         ids=["paper", "original"])
@pytest.mark.parametrize("case", ["zero_masks", "one_masks", "constant_images"])
@pytest.mark.parametrize("stage", [1, 2, 3])
def test_every_stage_finite_with_finite_gradients(stage, case, config):
    b = _batch(n_scales=2)
    if case == "zero_masks":
        b["visible1"] = [torch.zeros_like(v) for v in b["visible1"]]
    elif case == "one_masks":
        b["visible1"] = [torch.ones_like(v) for v in b["visible1"]]
    else:
        for key in ("left1", "left2", "right1"):
            b[key] = [torch.full_like(x, 0.5) for x in b[key]]
    total, terms = _stage(stage, b, config)
    assert all(torch.isfinite(t) for t in terms.values()), terms
    leaves = [*b["flow12"], *b["disp1"], b["pose"]]
    grads = torch.autograd.grad(total, leaves, allow_unused=True)
    assert all(g is None or torch.isfinite(g).all() for g in grads)
    if case == "zero_masks":
        assert terms.get("opt_ph", torch.tensor(0.0)) == 0
        assert terms.get("rig1", torch.tensor(0.0)) == 0


@pytest.mark.parametrize("style", ["paper", "original"])
def test_building_blocks_finite_on_empty_masks(style):
    img = _smooth_image().requires_grad_()
    zero, one = torch.zeros(B, 1, H, W), torch.ones(B, 1, H, W)
    const = torch.full((B, 3, H, W), 0.3, requires_grad=True)
    flow = torch.randn(B, 2, H, W, requires_grad=True)
    values = [L.photometric_loss(img, img.detach().flip(-1), zero, style=style),
              L.photometric_loss(const, const.detach(), one, style=style),
              L.smoothness_loss(flow, img, zero), L.smoothness_loss(flow, const, one),
              L.rigid_loss(img, const, flow, zero, one, style=style),
              L.rigid_loss(img, const, flow, one, one, style=style),
              L.consistency_loss(flow, flow.detach() + 1, one),
              L.masked_mean(img, zero)]
    for v in values:
        assert torch.isfinite(v)
        for leaf in (img, const, flow):
            g = torch.autograd.grad(v, leaf, retain_graph=True, allow_unused=True)[0]
            assert g is None or torch.isfinite(g).all()
    assert values[0] == 0 and values[-1] == 0
    # disparities pointing out of the image: both stereo occlusion masks are empty
    far = [torch.full((B, 2, H, W), 5.0 * W, requires_grad=True)]
    total, terms = L.stereo_loss([img], [const], far, L.LossConfig(photometric=style))
    assert all(torch.isfinite(t) for t in terms.values())
    (g,) = torch.autograd.grad(total, far[0])
    assert torch.isfinite(g).all()


def test_bad_inputs_raise():
    b = _batch(n_scales=2)
    with pytest.raises(ValueError, match="one length"):
        L.stage1_loss(b["left1"], b["left2"], b["flow12"][:1], b["visible1"])
    with pytest.raises(ValueError, match="disparities"):
        L.stereo_loss(b["left1"], b["right1"], [d[:, :1] for d in b["disp1"]])
    with pytest.raises(ValueError, match="H, W >= 3"):
        L.smoothness_loss(torch.zeros(1, 2, 2, 8), torch.zeros(1, 3, 2, 8))
    with pytest.raises(ValueError, match="penalty"):
        L.consistency_loss(torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 4, 4),
                           torch.zeros(1, 1, 4, 4), "l2")


def test_gradcheck_building_blocks():
    g = torch.Generator().manual_seed(40)
    img = torch.rand(1, 3, 4, 5, generator=g, dtype=torch.float64)
    rec = torch.rand(1, 3, 4, 5, generator=g, dtype=torch.float64, requires_grad=True)
    mask = torch.rand(1, 1, 4, 5, generator=g, dtype=torch.float64)
    flow = torch.randn(1, 2, 4, 5, generator=g, dtype=torch.float64, requires_grad=True)
    rig = torch.randn(1, 2, 4, 5, generator=g, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda r: L.photometric_loss(img, r, mask), (rec,))
    assert torch.autograd.gradcheck(lambda r: L.photometric_loss(img, r, mask, style="original"),
                                    (rec,))
    assert torch.autograd.gradcheck(lambda f: L.smoothness_loss(f, img, mask), (flow,))
    assert torch.autograd.gradcheck(lambda f: L.consistency_loss(f, rig, mask, "charbonnier"),
                                    (flow,))


# ------------------------------------------------------------------ census (UnFlow)


def _census_reference(img: np.ndarray, y: int, x: int, r: int) -> np.ndarray:
    """Soft ternary signature of pixel (y, x) of an (3, H, W) image, by explicit loops."""
    grey = 255.0 * (0.299 * img[0] + 0.587 * img[1] + 0.114 * img[2])
    out = []
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            yy, xx = y + dy, x + dx
            inside = 0 <= yy < grey.shape[0] and 0 <= xx < grey.shape[1]
            d = (grey[yy, xx] if inside else 0.0) - grey[y, x]
            out.append(d / np.sqrt(0.81 + d * d))
    return np.array(out)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_census_transform_matches_loops(dtype):
    img = _rand(B, 3, 9, 11, seed=3, dtype=dtype)
    t = L.census_transform(img, radius=2)
    assert t.shape == (B, 25, 9, 11) and t.dtype == dtype
    for b, y, x in [(0, 4, 5), (1, 0, 0), (1, 8, 10), (0, 2, 9)]:
        ref = _census_reference(img[b].double().numpy(), y, x, 2)
        np.testing.assert_allclose(t[b, :, y, x].double().numpy(), ref,
                                   atol=1e-5 if dtype == torch.float32 else 1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_census_loss_zero_for_identical_and_brightness_shifted_images(dtype):
    img = _rand(B, 3, H, W, seed=4, dtype=dtype)
    mask = torch.ones(B, 1, H, W, dtype=dtype)
    assert L.census_loss(img, img, mask).item() == 0.0
    brighter = img + 0.2
    assert L.census_loss(img, brighter, mask).item() < 1e-6
    assert L.photometric_loss(img, brighter, mask).item() > 0.01


def test_census_loss_prefers_the_true_flow():
    img2 = _smooth_image(seed=5, dtype=torch.float64)
    flow = torch.zeros(B, 2, H, W, dtype=torch.float64)
    flow[:, 0] = 2.0
    flow[:, 1] = -1.0
    img1, in_bounds = backward_warp(img2, flow)
    mask = torch.ones(B, 1, H, W, dtype=torch.float64)
    right = L.census_loss(img1, backward_warp(img2, flow)[0], in_bounds)
    wrong = L.census_loss(img1, img2, mask)
    assert right.item() < 1e-9
    assert wrong.item() > 0.1
    assert 0.0 <= wrong.item() < 1.0


def test_census_loss_ignores_masked_and_border_pixels():
    a = _rand(B, 3, H, W, seed=6)
    b = a.clone()
    b[..., :2, :] = _rand(B, 3, 2, W, seed=7)  # only inside the 3-pixel border band
    mask = torch.ones(B, 1, H, W)
    assert L.census_loss(a, b, mask, radius=3).item() > 0.0   # windows reach into the band
    b2 = a.clone()
    b2[..., 5:10, 5:10] = _rand(B, 3, 5, 5, seed=8)
    region = torch.ones(B, 1, H, W)
    region[..., 0:16, 0:18] = 0.0   # covers every window touching the changed block
    assert L.census_loss(a, b2, region).item() == 0.0
    zero = torch.zeros(B, 1, H, W)
    recon = b2.clone().requires_grad_(True)
    loss = L.census_loss(a, recon, zero)
    loss.backward()
    assert loss.item() == 0.0 and torch.all(recon.grad == 0)


def test_census_loss_rejects_bad_input():
    a = _rand(B, 3, H, W)
    with pytest.raises(ValueError, match="differ"):
        L.census_loss(a, a[..., :-1], torch.ones(B, 1, H, W - 1))
    with pytest.raises(ValueError, match="census_loss needs"):
        L.census_loss(a[..., :6, :], a[..., :6, :], torch.ones(B, 1, 6, W))
    with pytest.raises(ValueError, match="image must have shape"):
        L.census_transform(torch.rand(B, 2, H, W))

