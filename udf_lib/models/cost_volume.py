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
* :func:`cost_volume` (production) is a tiled batched matrix product with a hand-written backward.
  The map is cut into tiles of ``th x tw`` pixels (4 x 4 for the 2-D volume, 1 x 8 for the 1-D
  one). Every pixel of a tile looks at candidates inside one ``(th + 2 ry) x (tw + 2 rx)`` window
  of the zero-padded ``f2``, so one ``bmm`` of the tile's ``(th tw, C)`` features against the
  window's ``(L, C)`` features, ``L = (th + 2 ry)(tw + 2 rx)``, gives every dot product needed,
  and the ``(2 ry + 1)(2 rx + 1)`` wanted ones of each pixel lie on a strided "diagonal" view of
  that product, read straight into the NCHW output. The backward pass is the transpose: the
  gradient is written onto those diagonals of a zero matrix ``G``; ``G @ windows`` gives the
  gradient of ``f1``, and ``G^T @ tile`` the gradients of the windows, added back onto the padded
  map of ``f2`` in ``ceil((th + 2 ry) / th) * ceil((tw + 2 rx) / tw)`` block-shifted adds.
  A 4 x 4 tile computes 144 products per pixel for the 81 wanted (a 1 x 16 band, 216).
  See ``benchmarks/networks.py`` for its speed against the loop.
"""
from __future__ import annotations

from typing import Optional

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["cost_volume", "cost_volume_reference", "cost_volume_1d", "SEARCH_RADIUS",
           "default_tile"]

#: Search radius of the original code (``d = 4``): a 9 x 9 window for flow, 9 pixels for disparity.
SEARCH_RADIUS = 4
#: Entries of the tile-by-window product computed at once (2 MB in float32: it stays in cache).
CHUNK_ELEMENTS = 1 << 19


def default_tile(radius_y: int) -> tuple[int, int]:
    """Tile ``(th, tw)`` of :func:`cost_volume`: 4 x 4 pixels for a 2-D search, a 1 x 8 band for
    a horizontal one (``python benchmarks/networks.py --cost-volume-only --tiles``: the fastest
    or within noise of it at 12 to 64 channels, 2 threads, 416 x 128 input, batch 4)."""
    return (4, 4) if radius_y > 0 else (1, 8)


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


class _Tiles:
    """Geometry of the tiling for one input shape (sizes in pixels unless stated).

    The map is covered by ``Hb x Wb`` tiles of ``th x tw`` pixels (``Hp = Hb th >= H`` and
    ``Wp = Wb tw >= W``; the extra pixels are zero features whose costs are dropped). The padded
    map ("canvas", channels-last) has ``ry`` zero rows and ``rx`` zero columns around the ``Hp x Wp``
    pixels; the window of tile ``(i, j)`` is its ``(th + 2 ry) x (tw + 2 rx)`` block starting at
    canvas pixel ``(i th, j tw)``. Pixel ``(p, q)`` (row, column) of the tile meets the offset
    ``(dy, dx)`` at window pixel ``(p + dy + ry, q + dx + rx)``.
    """

    def __init__(self, shape: torch.Size, radius_x: int, radius_y: int,
                 tile: tuple[int, int]) -> None:
        self.b, self.c, self.h, self.w = shape
        self.rx, self.ry = radius_x, radius_y
        self.th, self.tw = tile
        self.ny, self.nx = 2 * radius_y + 1, 2 * radius_x + 1
        self.k = self.ny * self.nx
        self.hb, self.wb = -(-self.h // self.th), -(-self.w // self.tw)
        self.hp, self.wp = self.hb * self.th, self.wb * self.tw
        self.wh, self.ww = self.th + 2 * radius_y, self.tw + 2 * radius_x
        self.window = self.wh * self.ww
        self.pixels = self.th * self.tw
        self.tiles = self.b * self.hb * self.wb
        self.padded = (self.hp, self.wp) != (self.h, self.w)

    def _blocks(self, t: Tensor, sizes: tuple[int, ...], strides: tuple[int, ...],
                rows: Optional[int] = None, cols: Optional[int] = None, row0: int = 0,
                col0: int = 0) -> Tensor:
        """``(B, Hb, Wb, rows, cols) + sizes`` view of a tensor ``t`` whose pixels have the
        strides ``(batch, row, column)`` (then ``strides[3:]`` for ``sizes``): for tile
        ``(i, j)``, the ``rows x cols`` block (default ``th x tw``) starting at pixel
        ``(i th + row0, j tw + col0)``."""
        sb, sy, sx = strides[:3]
        rows, cols = self.th if rows is None else rows, self.tw if cols is None else cols
        return t.as_strided((self.b, self.hb, self.wb, rows, cols) + sizes,
                            (sb, self.th * sy, self.tw * sx, sy, sx) + strides[3:],
                            t.storage_offset() + row0 * sy + col0 * sx)

    def tile_features(self, f: Tensor) -> Tensor:
        """``(B, C, H, W)`` -> ``(M, th tw, C)`` features of each tile, pixels row-major (copy)."""
        if self.padded:
            f = F.pad(f, (0, self.wp - self.w, 0, self.hp - self.h))
        return self.feature_blocks(f).reshape(self.tiles, self.pixels, self.c)

    def canvas(self, f: Tensor) -> Tensor:
        """``(B, C, H, W)`` -> zero-padded channels-last ``(B, Hp + 2 ry, Wp + 2 rx, C)``."""
        z = f.new_zeros(self.b, self.hp + 2 * self.ry, self.wp + 2 * self.rx, self.c)
        z[:, self.ry:self.ry + self.h, self.rx:self.rx + self.w] = f.permute(0, 2, 3, 1)
        return z

    def window_view(self, z: Tensor, rows: int, cols: int, row0: int = 0,
                    col0: int = 0) -> Tensor:
        """``(B, Hb, Wb, rows, cols, C)`` view of the blocks of canvas ``z`` that start at canvas
        pixel ``(i th + row0, j tw + col0)`` for tile ``(i, j)``."""
        return self._blocks(z, (self.c,), z.stride(), rows, cols, row0, col0)

    def windows(self, z: Tensor) -> Tensor:
        """``(M, L, C)`` window features of every tile (a copy of the overlapping blocks)."""
        return self.window_view(z, self.wh, self.ww).reshape(self.tiles, self.window, self.c)

    def diagonals(self, corr: Tensor, lead: Optional[tuple[int, ...]] = None) -> Tensor:
        """``(B, Hb, Wb, th, tw, ny, nx)`` view of the wanted entries of a contiguous
        ``(M, th tw, L)`` product: pixel ``(p, q)`` of a tile against window pixel
        ``(p + ky, q + kx)``, ``ky = dy + ry``, ``kx = dx + rx``. ``lead`` replaces ``(B, Hb)`` for the product of a chunk:
        ``(images, Hb)`` or ``(rows,)``."""
        row, ww, tile = self.window, self.ww, self.pixels * self.window
        lead = (self.b, self.hb) if lead is None else lead
        lead_strides = (self.hb * self.wb * tile, self.wb * tile)[-len(lead):]
        return corr.as_strided(lead + (self.wb, self.th, self.tw, self.ny, self.nx),
                               lead_strides + (tile, self.tw * row + ww, row + 1, ww, 1),
                               corr.storage_offset())

    def chunks(self) -> list[tuple[tuple, tuple[int, ...], int, int]]:
        """Cache-sized pieces of the tile-by-window product, each at most about
        :data:`CHUNK_ELEMENTS` entries (or one row of tiles): ``(index, lead, t0, t1)`` with
        ``index`` selecting the chunk's tiles from a ``(B, Hb, ...)`` view, ``lead`` the leading
        shape for :meth:`diagonals`, and ``t0 .. t1 - 1`` its tiles."""
        per_row = self.wb * self.pixels * self.window
        images = CHUNK_ELEMENTS // (self.hb * per_row)
        per_image = self.hb * self.wb
        if images >= 1:
            return [((slice(b0, min(b0 + images, self.b)),), (min(images, self.b - b0), self.hb),
                     b0 * per_image, min(b0 + images, self.b) * per_image)
                    for b0 in range(0, self.b, images)]
        step = max(1, CHUNK_ELEMENTS // per_row)
        return [((b, slice(r0, min(r0 + step, self.hb))), (min(step, self.hb - r0),),
                 (b * self.hb + r0) * self.wb, (b * self.hb + min(r0 + step, self.hb)) * self.wb)
                for b in range(self.b) for r0 in range(0, self.hb, step)]

    def volume_blocks(self, v: Tensor) -> Tensor:
        """``(B, K, Hp, Wp)`` volume (any strides) -> ``(B, Hb, Wb, th, tw, ny, nx)`` view."""
        sb, sk, sy, sx = v.stride()
        return self._blocks(v, (self.ny, self.nx), (sb, sy, sx, self.nx * sk, sk))

    def feature_blocks(self, f: Tensor) -> Tensor:
        """``(B, C, Hp, Wp)`` map (any strides) -> ``(B, Hb, Wb, th, tw, C)`` view."""
        sb, sc, sy, sx = f.stride()
        return self._blocks(f, (self.c,), (sb, sy, sx, sc))


class _TiledCostVolume(torch.autograd.Function):
    """Tiled matrix-product cost volume with a hand-written backward (see module docstring).

    Saved for the backward pass: the tile features (the size of ``f1``) and the windows
    (``L / (th tw)`` times the size of ``f2``: 9 times for 4 x 4 tiles, 2 times for 1 x 8 bands).
    """

    @staticmethod
    def forward(ctx, f1: Tensor, f2: Tensor, radius_x: int, radius_y: int,  # type: ignore[override]
                tile: tuple[int, int]) -> Tensor:
        lay = _Tiles(f1.shape, radius_x, radius_y, tile)
        a = lay.tile_features(f1)
        windows = lay.windows(lay.canvas(f2))
        corr = torch.bmm(a, windows.transpose(1, 2))
        out = f1.new_empty(lay.b, lay.k, lay.hp, lay.wp)
        torch.mul(lay.diagonals(corr), 1.0 / lay.c, out=lay.volume_blocks(out))
        ctx.save_for_backward(a, windows)
        ctx.layout = lay
        return out[:, :, :lay.h, :lay.w] if lay.padded else out

    @staticmethod
    def backward(ctx, grad: Tensor):  # type: ignore[override]
        a, windows = ctx.saved_tensors
        lay: _Tiles = ctx.layout
        grad = grad.to(a.dtype)
        if lay.padded:
            grad = F.pad(grad, (0, lay.wp - lay.w, 0, lay.hp - lay.h))
        blocks = lay.volume_blocks(grad)
        chunks = lay.chunks()
        # zero once: every chunk overwrites the same (diagonal) entries, the rest stays 0
        corr = a.new_zeros(max(t1 - t0 for *_, t0, t1 in chunks), lay.pixels, lay.window)
        need_f1, need_f2 = ctx.needs_input_grad[:2]
        g1 = a.new_empty(lay.tiles, lay.pixels, lay.c) if need_f1 else None
        gw = a.new_empty(lay.tiles, lay.window, lay.c) if need_f2 else None
        for index, lead, t0, t1 in chunks:
            c = corr[:t1 - t0]
            lay.diagonals(c, lead).copy_(blocks[index])
            if need_f1:  # tile gradients: G @ windows
                torch.bmm(c, windows[t0:t1], out=g1[t0:t1])
            if need_f2:  # window gradients: G^T @ tile features
                torch.bmm(c.transpose(1, 2), a[t0:t1], out=gw[t0:t1])
        scale = 1.0 / lay.c
        grad_f1 = grad_f2 = None
        if need_f1:
            grad_f1 = a.new_empty(lay.b, lay.c, lay.hp, lay.wp)
            torch.mul(g1.view(lay.b, lay.hb, lay.wb, lay.th, lay.tw, lay.c),
                      scale, out=lay.feature_blocks(grad_f1))
            if lay.padded:
                grad_f1 = grad_f1[:, :, :lay.h, :lay.w]
        if need_f2:
            grad_w = gw.view(lay.b, lay.hb, lay.wb, lay.wh, lay.ww, lay.c)
            grad_z = a.new_zeros(lay.b, lay.hp + 2 * lay.ry, lay.wp + 2 * lay.rx, lay.c)
            # the windows overlap: add them back block by block (th x tw blocks never overlap)
            for y0 in range(0, lay.wh, lay.th):
                rows = min(lay.th, lay.wh - y0)
                for x0 in range(0, lay.ww, lay.tw):
                    cols = min(lay.tw, lay.ww - x0)
                    lay.window_view(grad_z, rows, cols, y0, x0).add_(
                        grad_w[:, :, :, y0:y0 + rows, x0:x0 + cols])
            grad_f2 = a.new_empty(lay.b, lay.c, lay.h, lay.w)
            body = grad_z[:, lay.ry:lay.ry + lay.h, lay.rx:lay.rx + lay.w]
            torch.mul(body.permute(0, 3, 1, 2), scale, out=grad_f2)
        return grad_f1, grad_f2, None, None, None


def cost_volume(f1: Tensor, f2: Tensor, radius_x: int = SEARCH_RADIUS,
                radius_y: int = SEARCH_RADIUS, tile: Optional[tuple[int, int]] = None) -> Tensor:
    """Cost volume (fast tiled matrix-product version), equal to :func:`cost_volume_reference`.

    Under autocast the products run in the autocast dtype (bf16 on CPU); otherwise in the common
    dtype of ``f1`` and ``f2``.

    Args:
        f1, f2: ``(B, C, H, W)`` feature maps of the first and second image (any strides).
        radius_x, radius_y: search radii in pixels of the feature map.
        tile: ``(th, tw)`` pixels per tile (a tuning knob: any size >= 1 gives the same numbers);
            default :func:`default_tile`.

    Returns:
        ``(B, (2 ry + 1)(2 rx + 1), H, W)`` cost volume, channel ``(dy + ry)(2 rx + 1) + dx + rx``,
        in the dtype the products ran in; contiguous (NCHW) unless ``H`` or ``W`` is not a whole
        number of tiles (then a view of a slightly larger contiguous volume).
    """
    _check_features(f1, f2, radius_x, radius_y)
    tile = default_tile(radius_y) if tile is None else tuple(tile)
    if len(tile) != 2 or min(tile) < 1:
        raise ValueError(f"cost volume: tile must be two sizes >= 1, got {tile}")
    device_type = f1.device.type
    if torch.is_autocast_enabled(device_type):
        dtype = torch.get_autocast_dtype(device_type)
    else:
        dtype = torch.promote_types(f1.dtype, f2.dtype)
    with torch.autocast(device_type, enabled=False):
        return _TiledCostVolume.apply(f1.to(dtype), f2.to(dtype), radius_x, radius_y, tile)


def cost_volume_1d(f1: Tensor, f2: Tensor, radius: int = SEARCH_RADIUS) -> Tensor:
    """Horizontal cost volume of PWC-Disp: ``(B, C, H, W)`` x 2 -> ``(B, 2 radius + 1, H, W)``,
    channel ``dx + radius`` for ``dx in [-radius, radius]`` (both directions, as the original)."""
    return cost_volume(f1, f2, radius_x=radius, radius_y=0)
