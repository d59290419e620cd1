"""Cost volumes of PWC-Flow (2-D, 81 channels) and PWC-Disp (1-D horizontal, 9 channels).

For feature maps ``f1, f2`` of shape ``(B, C, H, W)`` and a search window of radii
``(radius_y, radius_x)`` the cost volume is

    cv[b, (dy + ry) * (2 rx + 1) + (dx + rx), y, x] = (1 / C) sum_c f1[b, c, y, x] f2[b, c, y + dy, x + dx]

for ``dy in [-ry, ry]``, ``dx in [-rx, rx]``: the mean over feature channels, ``f2`` zero outside the
map, no activation (original code, ``nets/pwc_flow.py`` and ``nets/pwc_disp.py``). The vertical
offset is the outer index. PWC-Flow uses ``ry = rx = 4`` (81 channels), PWC-Disp ``ry = 0, rx = 4``
(9 channels).

Two implementations compute the same numbers:

* :func:`cost_volume_reference` loops over the shifts of a zero-padded ``f2`` (the obvious code,
  kept as the reference the tests compare against);
* :func:`cost_volume` (production) is a row-band batched matrix product with a hand-written
  backward. Both maps are copied once into channels-last "canvases" whose rows are cut into bands
  of ``band`` pixels. The ``band + 2 rx`` candidate pixels of ``f2`` for one band of ``f1`` are then
  a plain strided view (no copy), so one ``bmm`` per vertical offset gives every
  ``band x (band + 2 rx)`` dot product, and the ``2 rx + 1`` wanted ones lie on the diagonals,
  read with another strided view. The backward pass is the transpose: the gradient is written
  onto those diagonals of a zero matrix and two ``bmm`` per offset give both feature gradients.
  With few channels (``method="stacked"``, chosen automatically up to
  :data:`STACKED_MAX_CHANNELS`) one copy stacks the windows of all ``2 ry + 1`` offsets so that
  a single ``bmm`` (forward) and two (backward) do the work: fewer, larger products.
  See ``benchmarks/networks.py`` for its speed against the loop.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["cost_volume", "cost_volume_reference", "cost_volume_1d", "SEARCH_RADIUS", "METHODS",
           "STACKED_MAX_CHANNELS"]

#: Search radius of the original code (``d = 4``): a 9 x 9 window for flow, 9 pixels for disparity.
SEARCH_RADIUS = 4
#: Width of the row bands of the fast cost volume (pixels of ``f1`` per matrix product).
BAND = 16
#: ``method="auto"`` stacks the vertical offsets into one product up to this many channels
#: (``benchmarks/README.md``: 2 threads, 416x128, batch 4, fwd+bwd vs the loop, best of 20:
#: 12 ch 3.8x stacked vs 3.4x per offset; 24 ch 4.0x vs 3.8x; 32 ch 3.5x vs 5.1x; 64 ch 4.0x vs
#: 4.8x): few channels make many small products, whose fixed cost the stacking saves.
STACKED_MAX_CHANNELS = 24
METHODS = ("auto", "per_offset", "stacked")


def _check_features(f1: Tensor, f2: Tensor, radius_x: int, radius_y: int) -> None:
    if f1.dim() != 4 or f1.shape != f2.shape:
        raise ValueError(
            f"cost volume: f1 and f2 must both have shape (B, C, H, W), got {tuple(f1.shape)} "
            f"and {tuple(f2.shape)}")
    if radius_x < 0 or radius_y < 0:
        raise ValueError(f"cost volume: radii must be >= 0, got radius_x={radius_x}, "
                         f"radius_y={radius_y}")


def cost_volume_reference(f1: Tensor, f2: Tensor, radius_x: int = SEARCH_RADIUS,
                          radius_y: int = SEARCH_RADIUS) -> Tensor:
    """Cost volume by a loop over the ``(2 ry + 1)(2 rx + 1)`` shifts of the zero-padded ``f2``.

    Args:
        f1, f2: ``(B, C, H, W)`` feature maps of the first and second image.
        radius_x, radius_y: search radii in pixels of the feature map.

    Returns:
        ``(B, (2 ry + 1)(2 rx + 1), H, W)`` cost volume, channel ``(dy + ry)(2 rx + 1) + dx + rx``.
    """
    _check_features(f1, f2, radius_x, radius_y)
    h, w = f1.shape[-2:]
    padded = F.pad(f2, (radius_x, radius_x, radius_y, radius_y))
    costs = [(f1 * padded[:, :, i:i + h, j:j + w]).mean(dim=1)
             for i in range(2 * radius_y + 1) for j in range(2 * radius_x + 1)]
    return torch.stack(costs, dim=1)


class _Layout:
    """Geometry of the banded canvases for one input shape (all sizes in elements of a canvas).

    Canvas 1 holds ``f1`` at rows ``0..H-1``, columns ``0..W-1``; canvas 2 holds ``f2`` at rows
    ``ry..ry+H-1``, columns ``rx..rx+W-1``; both are zero elsewhere and have ``H + 2 ry + 1`` rows
    of ``Wq`` columns (``Wq >= W + 2 rx``, a multiple of the band). Band ``m`` of canvas 1 (flat
    pixels ``m*band .. m*band+band-1``) meets, for the vertical offset index ``k``, the
    ``band + 2 rx`` pixels of canvas 2 that start ``k`` rows further down at the same column.
    """

    def __init__(self, shape: torch.Size, radius_x: int, radius_y: int, band: int) -> None:
        self.b, self.c, self.h, self.w = shape
        self.rx, self.ry = radius_x, radius_y
        self.ny, self.nx = 2 * radius_y + 1, 2 * radius_x + 1
        self.band = max(band, 2 * radius_x)
        self.window = self.band + 2 * radius_x
        self.wq = -(-(self.w + 2 * radius_x) // self.band) * self.band
        self.hq = self.h + 2 * radius_y + 1
        per_image = self.hq * self.wq // self.band
        self.bands = (self.b - 1) * per_image + self.h * self.wq // self.band

    def canvases(self, f1: Tensor, f2: Tensor) -> tuple[Tensor, Tensor]:
        shape = (self.b, self.hq, self.wq, self.c)
        z1 = f1.new_zeros(shape)
        z2 = f2.new_zeros(shape)
        z1[:, :self.h, :self.w] = f1.permute(0, 2, 3, 1)
        z2[:, self.ry:self.ry + self.h, self.rx:self.rx + self.w] = f2.permute(0, 2, 3, 1)
        return z1, z2

    def rows1(self, z1: Tensor) -> Tensor:
        """``(M, band, C)`` contiguous bands of canvas 1."""
        return z1.view(-1)[:self.bands * self.band * self.c].view(self.bands, self.band, self.c)

    def windows2(self, z2: Tensor, k: int) -> Tensor:
        """``(M, band + 2 rx, C)`` overlapping windows of canvas 2 for vertical offset index k."""
        return z2.view(-1).as_strided((self.bands, self.window, self.c),
                                      (self.band * self.c, self.c, 1), k * self.wq * self.c)

    def diagonals(self, corr: Tensor) -> Tensor:
        """``(M, band, 2 rx + 1)`` view of entries ``corr[m, i, i + j]`` of a contiguous
        ``(M, band, band + 2 rx)`` tensor."""
        return corr.as_strided((self.bands, self.band, 2 * self.rx + 1),
                               (self.band * self.window, self.window + 1, 1))

    def stacked_windows(self, z2: Tensor) -> Tensor:
        """``(M, ny (band + 2 rx), C)`` contiguous copy: for band ``m``, the ``band + 2 rx``
        candidate pixels of canvas 2 of every vertical offset ``k = 0 .. 2 ry``, one after the
        other (each a strided view of the canvas; one copy stacks them)."""
        view = z2.view(-1).as_strided((self.bands, self.ny, self.window, self.c),
                                      (self.band * self.c, self.wq * self.c, self.c, 1))
        return view.reshape(self.bands, self.ny * self.window, self.c)

    @property
    def diagonals_shape(self) -> tuple[int, int, int, int]:
        return self.bands, self.band, self.ny, self.nx

    def stacked_diagonals(self, corr: Tensor) -> Tensor:
        """``(M, band, ny, nx)`` view of the entries ``corr[m, i, k (band + 2 rx) + i + j]`` of a
        contiguous ``(M, band, ny (band + 2 rx))`` tensor: pixel ``i`` of band ``m`` against
        the candidate at vertical offset ``k`` and horizontal offset ``j``."""
        row = self.ny * self.window
        return corr.as_strided(self.diagonals_shape,
                               (self.band * row, row + 1, self.window, 1))

    def volume_buffer(self, like: Tensor, k: int) -> tuple[Tensor, Tensor]:
        """An uninitialised ``(B, Hq, Wq, K)`` buffer and its ``(M * band, K)`` banded part, which
        covers every valid pixel (``y < H``, ``x < W``)."""
        full = like.new_empty(self.b, self.hq, self.wq, k)
        return full, full.view(-1, k)[:self.bands * self.band]

    def valid(self, full: Tensor) -> Tensor:
        """``(B, Hq, Wq, K)`` -> ``(B, K, H, W)`` view of the valid pixels."""
        return full[:, :self.h, :self.w].permute(0, 3, 1, 2)

    def banded_gradient(self, grad: Tensor) -> Tensor:
        """``(B, K, H, W)`` -> ``(M * band, K)``, zero at the padding pixels."""
        full, banded = self.volume_buffer(grad, grad.shape[1])
        full[:, self.h:].zero_()
        full[:, :self.h, self.w:].zero_()
        self.valid(full).copy_(grad)
        return banded

    def add_windows(self, grad_z2: Tensor, grad_w: Tensor, k: int) -> None:
        """Add the ``(M, (band + 2 rx) C)`` window gradients of vertical offset index ``k`` onto
        canvas 2's gradient: the first ``band`` pixels of the windows tile the rows without
        overlap, the last ``2 rx`` overlap the next band."""
        flat = grad_z2.view(-1)
        head, tail = self.band * self.c, 2 * self.rx * self.c
        start = k * self.wq * self.c
        flat[start:start + self.bands * head].view(self.bands, head).add_(grad_w[:, :head])
        if tail:
            flat.as_strided((self.bands, tail), (head, 1), start + head).add_(grad_w[:, head:])

    def feature_gradients(self, grad_z1: Tensor, grad_z2: Tensor) -> tuple[Tensor, Tensor]:
        """``(B, C, H, W)`` gradients of ``f1`` and ``f2`` from those of the canvases (the mean
        over the ``C`` feature channels of the forward pass)."""
        h, w, rx, ry, scale = self.h, self.w, self.rx, self.ry, 1.0 / self.c
        return (grad_z1[:, :h, :w].permute(0, 3, 1, 2) * scale,
                grad_z2[:, ry:ry + h, rx:rx + w].permute(0, 3, 1, 2) * scale)


class _BandedCostVolume(torch.autograd.Function):
    """Row-band matrix-product cost volume with a hand-written backward (see module docstring)."""

    @staticmethod
    def forward(ctx, f1: Tensor, f2: Tensor, radius_x: int, radius_y: int,  # type: ignore[override]
                band: int) -> Tensor:
        lay = _Layout(f1.shape, radius_x, radius_y, band)
        z1, z2 = lay.canvases(f1, f2)
        a = lay.rows1(z1)
        full, banded = lay.volume_buffer(f1, lay.ny * lay.nx)
        out = banded.view(lay.diagonals_shape)
        corr = a.new_empty(lay.bands, lay.band, lay.window)
        for k in range(lay.ny):
            torch.bmm(a, lay.windows2(z2, k).transpose(1, 2), out=corr)
            out[:, :, k] = lay.diagonals(corr)
        banded.mul_(1.0 / lay.c)
        ctx.save_for_backward(z1, z2)
        ctx.layout = lay
        return lay.valid(full)

    @staticmethod
    def backward(ctx, grad: Tensor):  # type: ignore[override]
        z1, z2 = ctx.saved_tensors
        lay: _Layout = ctx.layout
        g = lay.banded_gradient(grad.to(z1.dtype)).view(lay.diagonals_shape)
        a = lay.rows1(z1)
        grad_z1 = torch.empty_like(z1)
        grad_a = lay.rows1(grad_z1)
        grad_z2 = torch.zeros_like(z2)
        corr = a.new_zeros(lay.bands, lay.band, lay.window)
        for k in range(lay.ny):
            lay.diagonals(corr).copy_(g[:, :, k])
            if k == 0:
                torch.bmm(corr, lay.windows2(z2, k), out=grad_a)
            else:
                grad_a.baddbmm_(corr, lay.windows2(z2, k))
            lay.add_windows(grad_z2, torch.bmm(corr.transpose(1, 2), a).view(lay.bands, -1), k)
        grad_f1, grad_f2 = lay.feature_gradients(grad_z1, grad_z2)
        return grad_f1, grad_f2, None, None, None


class _StackedCostVolume(torch.autograd.Function):
    """Row-band cost volume with the windows of every vertical offset stacked into one matrix
    product (forward and backward): fewer, larger products, faster at few channels."""

    @staticmethod
    def forward(ctx, f1: Tensor, f2: Tensor, radius_x: int, radius_y: int,  # type: ignore[override]
                band: int) -> Tensor:
        lay = _Layout(f1.shape, radius_x, radius_y, band)
        z1, z2 = lay.canvases(f1, f2)
        corr = torch.bmm(lay.rows1(z1), lay.stacked_windows(z2).transpose(1, 2))
        full, banded = lay.volume_buffer(f1, lay.ny * lay.nx)
        torch.mul(lay.stacked_diagonals(corr), 1.0 / lay.c, out=banded.view(lay.diagonals_shape))
        ctx.save_for_backward(z1, z2)
        ctx.layout = lay
        return lay.valid(full)

    @staticmethod
    def backward(ctx, grad: Tensor):  # type: ignore[override]
        z1, z2 = ctx.saved_tensors
        lay: _Layout = ctx.layout
        g = lay.banded_gradient(grad.to(z1.dtype)).view(lay.diagonals_shape)
        a, windows = lay.rows1(z1), lay.stacked_windows(z2)
        corr = a.new_zeros(lay.bands, lay.band, lay.ny * lay.window)
        lay.stacked_diagonals(corr).copy_(g)
        grad_z1 = torch.zeros_like(z1)
        torch.bmm(corr, windows, out=lay.rows1(grad_z1))
        grad_w = torch.bmm(corr.transpose(1, 2), a).view(lay.bands, lay.ny, lay.window * lay.c)
        grad_z2 = torch.zeros_like(z2)
        for k in range(lay.ny):
            lay.add_windows(grad_z2, grad_w[:, k], k)
        grad_f1, grad_f2 = lay.feature_gradients(grad_z1, grad_z2)
        return grad_f1, grad_f2, None, None, None


def cost_volume(f1: Tensor, f2: Tensor, radius_x: int = SEARCH_RADIUS,
                radius_y: int = SEARCH_RADIUS, band: int = BAND, method: str = "auto") -> Tensor:
    """Cost volume (fast row-band matrix-product version), equal to :func:`cost_volume_reference`.

    Under autocast the products run in the autocast dtype (bf16 on CPU); otherwise in the common
    dtype of ``f1`` and ``f2``.

    Args:
        f1, f2: ``(B, C, H, W)`` feature maps of the first and second image.
        radius_x, radius_y: search radii in pixels of the feature map.
        band: pixels per row band (a tuning knob; any value >= 1 gives the same result).
        method: ``"per_offset"`` (one product per vertical offset), ``"stacked"`` (one product
            for all offsets) or ``"auto"``: stacked up to :data:`STACKED_MAX_CHANNELS` channels.
            All give the same numbers.

    Returns:
        ``(B, (2 ry + 1)(2 rx + 1), H, W)`` cost volume, channel ``(dy + ry)(2 rx + 1) + dx + rx``,
        in the dtype the products ran in.
    """
    _check_features(f1, f2, radius_x, radius_y)
    if band < 1:
        raise ValueError(f"cost volume: band must be >= 1, got {band}")
    if method not in METHODS:
        raise ValueError(f"cost volume: method must be one of {METHODS}, got {method!r}")
    if method == "auto":
        method = "stacked" if f1.shape[1] <= STACKED_MAX_CHANNELS else "per_offset"
    kernel = _StackedCostVolume if method == "stacked" else _BandedCostVolume
    device_type = f1.device.type
    if torch.is_autocast_enabled(device_type):
        dtype = torch.get_autocast_dtype(device_type)
    else:
        dtype = torch.promote_types(f1.dtype, f2.dtype)
    with torch.autocast(device_type, enabled=False):
        return kernel.apply(f1.to(dtype), f2.to(dtype), radius_x, radius_y, band)


def cost_volume_1d(f1: Tensor, f2: Tensor, radius: int = SEARCH_RADIUS) -> Tensor:
    """Horizontal cost volume of PWC-Disp: ``(B, C, H, W)`` x 2 -> ``(B, 2 radius + 1, H, W)``,
    channel ``dx + radius`` for ``dx in [-radius, radius]`` (both directions, as the original)."""
    return cost_volume(f1, f2, radius_x=radius, radius_y=0)
