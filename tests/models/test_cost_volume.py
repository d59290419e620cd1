"""udf_lib.models.cost_volume: the fast tiled cost volume against the shift-loop reference
(values and gradients), and both against hand-computed dot products and known shifts."""
import importlib

import pytest
import torch

from udf_lib.models.cost_volume import cost_volume, cost_volume_1d, cost_volume_reference

DTYPES = [torch.float32, torch.float64]
RADII = [(4, 4), (4, 0), (2, 1), (0, 3)]  # (radius_x, radius_y): 2-D flow, 1-D disparity, odd


def _features(b, c, h, w, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)
    f1 = torch.randn(b, c, h, w, generator=g, dtype=dtype, requires_grad=True)
    f2 = torch.randn(b, c, h, w, generator=g, dtype=dtype, requires_grad=True)
    return f1, f2


TILES = [None, (1, 1), (4, 4), (1, 8), (3, 5), (8, 8)]  # None: default_tile


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("radii", RADII)
@pytest.mark.parametrize("tile", TILES)
def test_fast_matches_reference_values_and_gradients(dtype, radii, tile):
    rx, ry = radii
    f1, f2 = _features(3, 6, 9, 23, dtype)
    fast = cost_volume(f1, f2, rx, ry, tile=tile)
    ref = cost_volume_reference(f1, f2, rx, ry)
    assert fast.shape == ref.shape == (3, (2 * rx + 1) * (2 * ry + 1), 9, 23)
    assert fast.dtype == dtype
    torch.testing.assert_close(fast, ref, atol=1e-5, rtol=0)
    grad = torch.randn_like(ref)
    g_fast = torch.autograd.grad(fast, (f1, f2), grad)
    g_ref = torch.autograd.grad(ref, (f1, f2), grad)
    for a, b in zip(g_fast, g_ref):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


@pytest.mark.parametrize("chunk", [50, 3000, 1 << 30])
def test_chunked_backward_matches_reference(monkeypatch, chunk):
    """The backward works in cache-sized chunks (rows of tiles, or whole images): any chunk
    size gives the reference gradients, including chunks smaller than one row of tiles."""
    cv = importlib.import_module("udf_lib.models.cost_volume")
    monkeypatch.setattr(cv, "CHUNK_ELEMENTS", chunk)
    f1, f2 = _features(3, 5, 10, 17, torch.float64)
    ref = cost_volume_reference(f1, f2)
    grad = torch.randn_like(ref)
    g_fast = torch.autograd.grad(cv.cost_volume(f1, f2), (f1, f2), grad)
    g_ref = torch.autograd.grad(ref, (f1, f2), grad)
    for a, b in zip(g_fast, g_ref):
        torch.testing.assert_close(a, b, atol=1e-10, rtol=0)


def test_layout_of_outputs_and_gradients():
    """NCHW out (what the decoder concatenates with NCHW features), NCHW gradients in; the
    upstream gradient may have any strides (an expanded one from ``.sum()``, a channel slice
    of a concatenation)."""
    f1, f2 = _features(2, 8, 8, 12, torch.float32)
    fast = cost_volume(f1, f2)
    assert fast.is_contiguous()
    fast.sum().backward()
    g_ref = torch.autograd.grad(cost_volume_reference(f1, f2).sum(), (f1, f2))
    for a, b in zip((f1.grad, f2.grad), g_ref):
        assert a.is_contiguous()
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)
    big = torch.randn(2, 100, 8, 12)
    sliced = big[:, 10:91]  # a channel slice, as the backward of torch.cat gives
    g_fast = torch.autograd.grad(cost_volume(f1, f2), (f1, f2), sliced)
    g_ref = torch.autograd.grad(cost_volume_reference(f1, f2), (f1, f2), sliced)
    for a, b in zip(g_fast, g_ref):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_only_the_needed_gradient():
    f1, f2 = _features(2, 4, 6, 9, torch.float64)
    f2_fixed = f2.detach()
    ref = cost_volume_reference(f1, f2_fixed)
    (g_ref,) = torch.autograd.grad(ref.square().sum(), f1)
    (g_fast,) = torch.autograd.grad(cost_volume(f1, f2_fixed).square().sum(), f1)
    torch.testing.assert_close(g_fast, g_ref, atol=1e-10, rtol=0)


def test_reference_matches_explicit_dot_products():
    f1, f2 = _features(2, 4, 6, 7, torch.float64)
    cv = cost_volume_reference(f1, f2)
    b, y, x = 1, 2, 3
    for dy in range(-4, 5):
        for dx in range(-4, 5):
            yy, xx = y + dy, x + dx
            inside = 0 <= yy < 6 and 0 <= xx < 7
            want = (f1[b, :, y, x] * f2[b, :, yy, xx]).mean() if inside else torch.tensor(0.0)
            got = cv[b, (dy + 4) * 9 + dx + 4, y, x]
            assert torch.allclose(got, want.to(got.dtype)), (dy, dx)


@pytest.mark.parametrize("shift", [(2, -3), (-4, 1), (0, 0)])
def test_peak_at_the_true_shift(shift):
    """f2(p + (dx, dy)) = f1(p): the channel of offset (dx, dy) is the largest (unit feature
    vectors, so the match is the only dot product equal to 1)."""
    dx, dy = shift
    g = torch.Generator().manual_seed(1)
    base = torch.nn.functional.normalize(torch.randn(2, 16, 30, 40, generator=g), dim=1)
    f1 = base[:, :, 8:20, 8:28]
    f2 = base[:, :, 8 - dy:20 - dy, 8 - dx:28 - dx]
    cv = cost_volume(f1, f2)
    want = (dy + 4) * 9 + dx + 4
    assert (cv[:, :, 4:-4, 4:-4].argmax(dim=1) == want).all()


def test_1d_is_the_middle_row_of_2d():
    f1, f2 = _features(2, 5, 8, 12, torch.float64)
    full = cost_volume(f1, f2)
    torch.testing.assert_close(cost_volume_1d(f1, f2), full[:, 36:45])


@pytest.mark.parametrize("tile", [(4, 4), (1, 3), (2, 5)])
def test_gradcheck_float64(tile):
    f1, f2 = _features(2, 3, 4, 6, torch.float64)
    assert torch.autograd.gradcheck(lambda a, b: cost_volume(a, b, 2, 1, tile=tile), (f1, f2))


def test_non_contiguous_and_channels_last_inputs():
    f1, f2 = _features(2, 8, 10, 14, torch.float32)
    ref = cost_volume_reference(f1, f2)
    cl = cost_volume(f1.contiguous(memory_format=torch.channels_last),
                     f2.contiguous(memory_format=torch.channels_last))
    torch.testing.assert_close(cl, ref, atol=1e-5, rtol=0)
    t = cost_volume(f1.transpose(2, 3), f2.transpose(2, 3))
    torch.testing.assert_close(t, cost_volume_reference(f1.transpose(2, 3), f2.transpose(2, 3)),
                               atol=1e-5, rtol=0)


def test_bf16_autocast_close_to_fp32():
    f1, f2 = _features(2, 32, 8, 20, torch.float32)
    ref = cost_volume_reference(f1, f2)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = cost_volume(f1, f2)
    assert low.dtype == torch.bfloat16
    assert (low.float() - ref).abs().max() < 0.02 * ref.abs().max()
    low.float().sum().backward()
    assert f1.grad is not None and f1.grad.dtype == torch.float32


def test_bad_input_raises():
    f1, f2 = _features(1, 2, 5, 5, torch.float32)
    with pytest.raises(ValueError, match="f1 and f2"):
        cost_volume(f1, f2[:, :1])
    with pytest.raises(ValueError, match="radii"):
        cost_volume(f1, f2, -1, 2)
    with pytest.raises(ValueError, match="tile"):
        cost_volume(f1, f2, tile=(0, 4))
    with pytest.raises(ValueError, match="tile"):
        cost_volume(f1, f2, tile=(4,))


def test_diagonals_are_the_window_pixels_of_each_offset():
    """The entries the kernel keeps (notebook 05's figure): pixel (p, q) of a tile meets window
    pixel (p + ky, q + kx), channel ky (2 rx + 1) + kx."""
    cv = importlib.import_module("udf_lib.models.cost_volume")
    rx, ry, (th, tw) = 4, 2, (3, 5)
    lay = cv._Tiles(torch.Size((1, 1, th, tw)), rx, ry, (th, tw))
    corr = torch.zeros(1, th * tw, lay.window)
    nx = 2 * rx + 1
    channel = torch.arange((2 * ry + 1) * nx, dtype=corr.dtype).view(2 * ry + 1, nx) + 1
    lay.diagonals(corr).copy_(channel.expand(1, 1, 1, th, tw, 2 * ry + 1, nx))
    want = torch.zeros_like(corr)
    for p in range(th):
        for q in range(tw):
            for ky in range(2 * ry + 1):
                for kx in range(nx):
                    want[0, p * tw + q, (p + ky) * (tw + 2 * rx) + q + kx] = ky * nx + kx + 1
    assert torch.equal(corr, want)
