"""Pictures of flows, disparities, depths, masks and errors, their legends, and a labelled
figure grid.

The colour functions take numpy arrays or torch tensors (a leading batch dimension of 1 is
allowed) and return ``uint8`` RGB images ``(H, W, 3)`` ready for ``plt.imshow`` or a PNG writer.
Every picture states its scale:

* flow: :func:`flow_to_color` at a maximum ``max_flow`` (px) that is full colour; one maximum
  for a set of flows (the frames of a folder) from :func:`flow_scale`; the legend is the colour
  wheel at that maximum (:func:`flow_wheel`, drawn beside a figure by :func:`add_flow_legend`);
* depth: :func:`depth_to_color` as inverse depth over a range ``(near, far)`` in metres, by
  default each image's own robust range (:func:`depth_range`, the 2nd to 98th percentile);
  :func:`add_depth_colorbar` labels it in metres;
* disparity and errors: a colour map from 0 to a maximum; :func:`add_colorbar`.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["flow_to_color", "flow_scale", "flow_wheel", "color_wheel", "colorize",
           "disparity_to_color", "depth_range", "depth_to_color", "error_to_color", "mask_overlay",
           "image_grid", "to_numpy_image", "add_colorbar", "add_depth_colorbar", "add_flow_legend"]

# Middlebury colour-wheel segment lengths (Baker et al., 2011): red-yellow, yellow-green,
# green-cyan, cyan-blue, blue-magenta, magenta-red.
_WHEEL_SEGMENTS = (15, 6, 4, 11, 13, 6)
#: the smallest maximum :func:`flow_scale` returns (px): a flow of a few tenths of a pixel (noise,
#: a camera at rest) stays near white instead of being stretched to full colour
MIN_FLOW_SCALE = 2.0


def _as_numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().float().cpu().numpy()
    x = np.asarray(x)
    while x.ndim > 3 and x.shape[0] == 1:
        x = x[0]
    return x


def to_numpy_image(img) -> np.ndarray:
    """``(3, H, W)`` / ``(1, 3, H, W)`` tensor or ``(H, W, 3)`` array in [0, 1] -> ``uint8`` RGB."""
    a = _as_numpy(img)
    if a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
        a = a.transpose(1, 2, 0)
    if a.dtype != np.uint8:
        a = (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if a.ndim == 2 or a.shape[-1] == 1:
        a = np.repeat(a.reshape(a.shape[0], a.shape[1], 1), 3, axis=2)
    return a


def color_wheel() -> np.ndarray:
    """The 55 colours of the Middlebury wheel, ``(55, 3)`` float in [0, 255]: red, yellow, green,
    cyan, blue, magenta and back. In :func:`flow_to_color` flow to the right is red, down is
    orange-yellow, left is cyan-blue and up is violet."""
    cols = []
    ramps = [((255, 0, 0), (255, 255, 0)), ((255, 255, 0), (0, 255, 0)),
             ((0, 255, 0), (0, 255, 255)), ((0, 255, 255), (0, 0, 255)),
             ((0, 0, 255), (255, 0, 255)), ((255, 0, 255), (255, 0, 0))]
    for n, (a, b) in zip(_WHEEL_SEGMENTS, ramps):
        t = np.arange(n, dtype=np.float64)[:, None] / n
        cols.append(np.asarray(a, float) * (1 - t) + np.asarray(b, float) * t)
    return np.concatenate(cols, axis=0)


def flow_to_color(flow, max_flow: float | None = None) -> np.ndarray:
    """Middlebury colour coding of an optical flow: hue = direction, saturation = magnitude.

    Args:
        flow: ``(2, H, W)`` or ``(1, 2, H, W)`` tensor/array, or ``(H, W, 2)`` array, in pixels;
            channel 0 horizontal, 1 vertical.
        max_flow: magnitude (px) that maps to full saturation. ``None``: this flow's own
            :func:`flow_scale` (its 99th percentile, at least :data:`MIN_FLOW_SCALE`); pass one
            value (:func:`flow_scale` of all of them) so that several images share one scale.

    Returns:
        ``(H, W, 3)`` uint8 RGB. Zero flow is white; larger magnitudes are more saturated,
        magnitudes beyond ``max_flow`` are darkened.
    """
    f = _flow_hw2(flow)
    u, v = np.nan_to_num(f[..., 0]), np.nan_to_num(f[..., 1])
    mag = np.hypot(u, v)
    scale = float(max_flow) if max_flow else flow_scale([f])
    wheel = color_wheel()
    n = wheel.shape[0]
    angle = np.arctan2(-v, -u) / np.pi              # in (-1, 1]
    k = (angle + 1.0) / 2.0 * (n - 1)
    k0 = np.floor(k).astype(int) % n
    k1 = (k0 + 1) % n
    frac = (k - np.floor(k))[..., None]
    col = ((1 - frac) * wheel[k0] + frac * wheel[k1]) / 255.0
    r = (mag / scale)[..., None]
    inside = r <= 1.0
    col = np.where(inside, 1.0 - r * (1.0 - col), col * 0.75)
    return (np.clip(col, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _flow_hw2(flow) -> np.ndarray:
    """A flow as ``(H, W, 2)`` float64 (:func:`flow_to_color`'s layouts)."""
    f = _as_numpy(flow).astype(np.float64)
    if f.ndim == 3 and f.shape[0] == 2 and f.shape[-1] != 2:
        f = f.transpose(1, 2, 0)
    if f.ndim != 3 or f.shape[-1] != 2:
        raise ValueError(f"flow must be (2, H, W) or (H, W, 2), got {f.shape}")
    return f


def flow_scale(flows: Sequence, percentile: float = 99.0,
               minimum: float = MIN_FLOW_SCALE) -> float:
    """One maximum (px) for the pictures of several flows: the ``percentile`` of the flow
    lengths of all of them together, at least ``minimum``.

    A percentile, not the maximum, so that a few wild vectors do not wash out every other
    colour; one value for all, so that the same colour means the same motion in every frame.

    Args:
        flows: flows as :func:`flow_to_color` takes them, ``(H, W, 2)`` or ``(2, H, W)`` px.
    """
    lengths = [np.hypot(*np.moveaxis(np.nan_to_num(_flow_hw2(f)), -1, 0)).ravel()
               for f in flows]
    if not lengths:
        return float(minimum)
    return max(float(np.percentile(np.concatenate(lengths), percentile)), float(minimum))


def flow_wheel(max_flow: float, size: int = 101) -> np.ndarray:
    """The legend of :func:`flow_to_color` at ``max_flow``: a ``(size, size, 3)`` uint8 disc
    whose pixel at offset ``(du, dv)`` from the centre has the colour of the flow
    ``(du, dv) * max_flow / radius``; its rim is ``max_flow`` px (white outside)."""
    r = (size - 1) / 2
    dv, du = np.mgrid[0:size, 0:size] - r
    flow = np.stack([du, dv], -1) * (max_flow / r)
    wheel = flow_to_color(flow, max_flow=max_flow)
    wheel[np.hypot(du, dv) > r] = 255
    return wheel


def colorize(values, vmin: float | None = None, vmax: float | None = None, cmap: str = "magma",
             invalid=None) -> np.ndarray:
    """Map a scalar image ``(H, W)`` (or ``(1, H, W)``) through a matplotlib colour map.

    ``invalid`` (bool ``(H, W)``, True = no data) is painted black.
    """
    import matplotlib

    a = _as_numpy(values).astype(np.float64)
    a = a.reshape(a.shape[-2], a.shape[-1])
    finite = np.isfinite(a)
    lo = float(np.min(a[finite])) if vmin is None and finite.any() else (vmin or 0.0)
    hi = float(np.max(a[finite])) if vmax is None and finite.any() else (vmax if vmax is not None else 1.0)
    t = np.clip((np.nan_to_num(a, nan=lo) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    rgb = matplotlib.colormaps[cmap](t)[..., :3]
    if invalid is not None:
        rgb[_as_numpy(invalid).reshape(t.shape).astype(bool)] = 0.0
    return (rgb * 255.0 + 0.5).astype(np.uint8)


def disparity_to_color(disp, vmax: float | None = None, invalid=None) -> np.ndarray:
    """Disparity in pixels (near = bright), ``magma`` colour map from 0 to ``vmax``."""
    return colorize(disp, 0.0, vmax, "magma", invalid)


def depth_range(depth, invalid=None, percentiles: tuple[float, float] = (2.0, 98.0)
                ) -> tuple[float, float]:
    """The robust range ``(near, far)`` in metres of a depth map: the ``percentiles`` of its
    valid depths (finite, positive, not ``invalid``), so that the few nearest and farthest
    pixels (a car bonnet, the sky) do not set the scale. ``(2, 80)`` without valid depths."""
    d = _as_numpy(depth).astype(np.float64)
    d = d.reshape(d.shape[-2], d.shape[-1])
    ok = np.isfinite(d) & (d > 0)
    if invalid is not None:
        ok &= ~_as_numpy(invalid).reshape(d.shape).astype(bool)
    if not ok.any():
        return 2.0, 80.0
    near, far = (float(v) for v in np.percentile(d[ok], percentiles))
    return near, max(far, near * 1.01)


def depth_to_color(depth, max_depth: float | None = None, min_depth: float | None = None,
                   invalid=None) -> np.ndarray:
    """Depth in metres shown as inverse depth (``magma``): ``min_depth`` (and nearer) brightest,
    ``max_depth`` (and farther) black. Either left out comes from this image's
    :func:`depth_range` (its 2nd and 98th percentile); pass both, e.g. ``(80, 2)``, for one
    fixed scale across images. ``invalid`` pixels are black. :func:`add_depth_colorbar` is the
    legend."""
    if max_depth is None or min_depth is None:
        near, far = depth_range(depth, invalid)
        min_depth = near if min_depth is None else min_depth
        max_depth = far if max_depth is None else max_depth
    d = np.clip(np.nan_to_num(_as_numpy(depth).astype(np.float64), nan=max_depth),
                min_depth, max_depth)
    return colorize(1.0 / np.maximum(d, 1e-6), 1.0 / max_depth, 1.0 / min_depth, "magma",
                    invalid)


def error_to_color(error, max_error: float = 10.0, invalid=None) -> np.ndarray:
    """Per-pixel error (e.g. end-point error in px): black = 0, through red to yellow at
    ``max_error`` and beyond (``inferno`` map)."""
    return colorize(error, 0.0, max_error, "inferno", invalid)


def add_colorbar(ax, vmin: float, vmax: float, cmap: str = "magma", label: str = ""):
    """A colour bar beside the matplotlib axes ``ax`` for a picture made by :func:`colorize`
    (or :func:`disparity_to_color`, :func:`error_to_color`) from ``vmin`` to ``vmax``; returns
    the ``Colorbar``."""
    import matplotlib
    import matplotlib.pyplot as plt

    mappable = matplotlib.cm.ScalarMappable(matplotlib.colors.Normalize(vmin, vmax), cmap)
    bar = plt.colorbar(mappable, ax=ax, fraction=0.03, pad=0.01)
    bar.set_label(label, fontsize=8)
    bar.ax.tick_params(labelsize=7)
    return bar


def add_depth_colorbar(ax, near: float, far: float, label: str = "depth (m)"):
    """The colour bar of :func:`depth_to_color` over ``(near, far)`` metres: the colours of
    inverse depth, the ticks labelled in metres."""
    bar = add_colorbar(ax, 1.0 / far, 1.0 / near, "magma", label)
    metres = np.geomspace(near, far, 4)
    bar.set_ticks(1.0 / metres)
    bar.set_ticklabels([f"{m:.0f}" if m >= 10 else f"{m:.1f}" for m in metres])
    return bar


def add_flow_legend(ax, max_flow: float, size: float = 0.28):
    """The colour wheel of :func:`flow_to_color` at ``max_flow`` px, inset into the bottom-right
    corner of ``ax`` (``size``: its height as a share of the axes; clear of the axes' title),
    labelled with the maximum. Returns the inset axes."""
    inset = ax.inset_axes([1.0 - size * 0.6, 0.0, size * 0.6, size])
    inset.imshow(flow_wheel(max_flow))
    inset.set_axis_off()
    inset.set_title(f"{max_flow:.3g} px", fontsize=7, pad=1)
    return inset


def mask_overlay(image, mask, color=(0, 255, 0), alpha: float = 0.5) -> np.ndarray:
    """Paint a binary / soft mask ``(H, W)`` in ``color`` over an image."""
    img = to_numpy_image(image).astype(np.float64)
    m = np.clip(_as_numpy(mask).astype(np.float64).reshape(img.shape[:2]), 0, 1)[..., None] * alpha
    out = img * (1 - m) + np.asarray(color, float) * m
    return (out + 0.5).astype(np.uint8)


def image_grid(images: Sequence, titles: Sequence[str] | None = None, ncols: int = 2,
               width: float = 10.0, suptitle: str | None = None):
    """Lay out images in a labelled matplotlib grid and return the ``Figure``.

    ``images`` are uint8 RGB arrays (or anything :func:`to_numpy_image` accepts); ``None``
    leaves a cell empty. The figure height follows the images' aspect ratio.
    """
    import matplotlib.pyplot as plt

    imgs = [None if im is None else to_numpy_image(im) for im in images]
    nrows = max(1, -(-len(imgs) // ncols))
    first = next((im for im in imgs if im is not None), np.zeros((1, 1, 3), np.uint8))
    aspect = first.shape[0] / first.shape[1]
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, width / ncols * aspect * nrows * 1.15 + 0.3),
                             squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.axis("off")
        if i < len(imgs) and imgs[i] is not None:
            ax.imshow(imgs[i])
            if titles is not None and i < len(titles):
                ax.set_title(titles[i], fontsize=9)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return fig
