"""udf_lib.warp: backward warp (Eq. 2) against OpenCV and analytic shifts; the range-map
occlusion mask on cases whose answer is known."""
import cv2
import numpy as np
import pytest
import torch

from udf_lib.warp import backward_warp, occlusion_mask

DTYPES = [torch.float32, torch.float64]


def _remap_reference(img_hwc, flow_hw2, border):
    h, w = img_hwc.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    map_x = (u + flow_hw2[..., 0]).astype(np.float32)
    map_y = (v + flow_hw2[..., 1]).astype(np.float32)
    mode = cv2.BORDER_REPLICATE if border == "border" else cv2.BORDER_CONSTANT
    out = cv2.remap(img_hwc, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=mode,
                    borderValue=0)
    return out.reshape(h, w, -1)


@pytest.mark.parametrize("padding", ["border", "zeros"])
@pytest.mark.parametrize("b", [1, 3])
def test_backward_warp_matches_cv2_remap(padding, b):
    rng = np.random.default_rng(0)
    h, w = 23, 31
    imgs = rng.random((b, h, w, 3)).astype(np.float32)
    flows = (rng.standard_normal((b, h, w, 2)) * 4).astype(np.float32)
    warped, _ = backward_warp(torch.from_numpy(imgs).permute(0, 3, 1, 2),
                              torch.from_numpy(flows).permute(0, 3, 1, 2), padding=padding)
    for i in range(b):
        ref = _remap_reference(imgs[i], flows[i], padding)
        got = warped[i].permute(1, 2, 0).numpy()
        # OpenCV quantises the bilinear weights to 1/32 (INTER_BITS = 5): compare to that accuracy,
        # and away from the boundary band where OpenCV's constant border blends differently.
        pos_u = np.arange(w)[None] + flows[i, ..., 0]
        pos_v = np.arange(h)[:, None] + flows[i, ..., 1]
        interior = (pos_u > 0) & (pos_u < w - 1) & (pos_v > 0) & (pos_v < h - 1)
        if padding == "border":
            interior = np.ones_like(interior)
        assert np.abs(got - ref)[interior].max() < 2.5e-2
        assert np.abs(got - ref)[interior].mean() < 5e-3


@pytest.mark.parametrize("dtype", DTYPES)
def test_integer_shift_equals_slicing(dtype):
    x = torch.rand(2, 4, 12, 15, dtype=dtype)
    flow = torch.zeros(2, 2, 12, 15, dtype=dtype)
    flow[:, 0], flow[:, 1] = 3.0, -2.0
    warped, in_bounds = backward_warp(x, flow)
    # out(v, u) = x(v - 2, u + 3) in the interior
    torch.testing.assert_close(warped[:, :, 2:, :-3], x[:, :, :-2, 3:])
    assert in_bounds[:, :, 2:, :-3].eq(1).all()
    assert in_bounds[:, :, :2].eq(0).all() and in_bounds[:, :, :, -3:].eq(0).all()


def test_zero_flow_is_identity_and_half_pixel_is_average():
    x = torch.rand(1, 1, 5, 6, dtype=torch.float64)
    flow = torch.zeros(1, 2, 5, 6, dtype=torch.float64)
    torch.testing.assert_close(backward_warp(x, flow)[0], x)
    flow[:, 0] = 0.5
    out = backward_warp(x, flow)[0]
    torch.testing.assert_close(out[..., :-1], 0.5 * (x[..., :-1] + x[..., 1:]))


def test_zeros_padding_outside():
    x = torch.ones(1, 1, 4, 4)
    flow = torch.full((1, 2, 4, 4), 10.0)
    out_z, inb = backward_warp(x, flow, padding="zeros")
    out_b, _ = backward_warp(x, flow, padding="border")
    assert out_z.abs().max() == 0 and out_b.eq(1).all() and inb.eq(0).all()


def test_backward_warp_gradcheck():
    x = torch.rand(2, 2, 5, 6, dtype=torch.float64, requires_grad=True)
    # keep sample points away from integer positions, where bilinear is not differentiable
    flow = (torch.rand(2, 2, 5, 6, dtype=torch.float64) * 0.6 + 0.2).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, f: backward_warp(a, f)[0], (x, flow))


def test_backward_warp_rejects_bad_shapes():
    with pytest.raises(ValueError, match="flow"):
        backward_warp(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8))
    with pytest.raises(ValueError, match="differs"):
        backward_warp(torch.rand(1, 3, 8, 8), torch.rand(1, 2, 8, 9))


@pytest.mark.parametrize("dtype", DTYPES)
def test_zero_flow_all_visible(dtype):
    vis = occlusion_mask(torch.zeros(3, 2, 9, 11, dtype=dtype))
    assert vis.shape == (3, 1, 9, 11) and vis.dtype == dtype
    assert vis.eq(1).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_square_moving_over_static_background(dtype):
    """A square moves right by s px over a static background. In frame 2 it covers background
    pixels; going back with F21, frame 1's background strip just right of the square (now under
    the square) receives no splat: exactly that strip is occluded."""
    h, w, s = 20, 30, 4
    top, left, size = 6, 8, 8
    f21 = torch.zeros(2, 2, h, w, dtype=dtype)
    # in frame 2 the square occupies columns left+s .. left+s+size-1; it came from -s
    f21[:, 0, top:top + size, left + s:left + s + size] = -s
    vis = occlusion_mask(f21)
    expected = torch.ones(h, w, dtype=dtype)
    expected[top:top + size, left + size:left + size + s] = 0
    assert torch.equal(vis[0, 0], expected) and torch.equal(vis[1, 0], expected)


def test_out_of_view_motion_is_not_visible():
    # every frame-2 pixel came from 5 px to its left: frame-1's last 5 columns left the view
    h, w = 8, 16
    f21 = torch.zeros(1, 2, h, w)
    f21[:, 0] = -5.0
    vis = occlusion_mask(f21)
    assert vis[..., -5:].eq(0).all()
    assert vis[..., :-5].eq(1).all()


def test_subpixel_splat_and_no_gradient():
    f21 = torch.full((1, 2, 6, 6), 0.5, requires_grad=True)
    vis = occlusion_mask(f21)
    assert not vis.requires_grad
    # row 0 and column 0 receive a quarter/half weight only
    assert vis[0, 0, 0, 0] == pytest.approx(0.25)
    assert vis[0, 0, 0, 3] == pytest.approx(0.5)
    assert vis[0, 0, 3, 3] == pytest.approx(1.0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_flow_lands_nowhere(bad):
    """A diverged network's NaN / inf flow vectors splat nothing (and raise no index error);
    the finite ones splat as usual: here every pixel but (2, 3) stays put, so (2, 3) alone
    receives no mass."""
    f21 = torch.zeros(1, 2, 5, 7)
    f21[0, :, 2, 3] = bad
    vis = occlusion_mask(f21)
    assert torch.isfinite(vis).all()
    expected = torch.ones(5, 7)
    expected[2, 3] = 0.0
    assert torch.equal(vis[0, 0], expected)
