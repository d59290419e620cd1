"""What can be measured on frames without ground truth: how well a flow or a disparity explains
the images, whether the two disparities of a stereo pair agree, and whether a disparity is only
the world's layout.

* :func:`reconstruction_error`: the photometric error of reconstructing ``target`` from
  ``source`` by a flow (paper Eq. 2, :func:`~udf_lib.warp.backward_warp`): the census distance
  (:func:`~udf_lib.losses.census_loss`, UnFlow's ternary census, insensitive to brightness and
  contrast) and the SSIM dissimilarity ``(1 - SSIM) / 2`` (:func:`~udf_lib.losses.dssim`), on
  the pixels of ``mask`` whose sample point lies inside ``source``; :func:`census_by_region`
  splits the census error over the regions of a partition of those pixels (where a method
  loses to another, and how much of the gap each region holds). For a stereo pair the flow
  is ``(-d_L, 0)`` (:func:`disparity_flow`): the right image warped by the left disparity
  reconstructs the left one. Lower is better; a method that moves nothing scores the error of
  the images themselves (:func:`reconstruction_error` with a zero flow).
* :func:`left_right_consistency`: ``|d_L(x) - d_R(x - d_L(x))|`` in pixels, the left disparity
  against the right one sampled where it points (Godard et al., CVPR 2017); a disparity that
  matches the pair from both sides agrees with itself.
* :func:`ramp_share`: the fraction of a disparity map's variance that a ground-plane ramp
  ``d(v) = a max(0, v - v0)`` explains (least squares over ``a >= 0`` and the horizon row
  ``v0``). A flat ground plane in front of a level camera has exactly this disparity, so a
  network that learned only the layout of its training world predicts a ramp everywhere and
  scores near 1; a disparity with cars, facades and poles in it scores well below.

All take ``(B, C, H, W)`` tensors at one resolution (images RGB in [0, 1]) and return per-image
means as plain floats, averaged over the batch.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import Tensor

from ..losses import census_distance, census_loss, dssim, masked_mean
from ..warp import backward_warp, sample_positions

__all__ = ["disparity_flow", "inside_all", "reconstruction_error", "census_by_region",
           "left_right_consistency", "ramp_share"]


def _check_image_pair(target: Tensor, source: Tensor) -> None:
    if target.dim() != 4 or target.shape[1] != 3 or target.shape != source.shape:
        raise ValueError(f"target and source must be (B, 3, H, W) of one shape, got "
                         f"{tuple(target.shape)} and {tuple(source.shape)}")


def disparity_flow(disp_left: Tensor) -> Tensor:
    """``(B, 1, H, W)`` left disparity (pixels, ``>= 0``) -> ``(B, 2, H, W)`` flow ``(-d_L, 0)``
    from the left image to the right one (docs/conventions.md: ``d = u_left - u_right``)."""
    if disp_left.dim() != 4 or disp_left.shape[1] != 1:
        raise ValueError(f"disp_left must be (B, 1, H, W), got {tuple(disp_left.shape)}")
    return torch.cat([-disp_left, torch.zeros_like(disp_left)], 1)


def inside_all(flows: Sequence[Tensor]) -> Tensor:
    """``(B, 1, H, W)`` float, 1 where the sample point ``p + F(p)`` of every flow in ``flows``
    (each ``(B, 2, H, W)``, pixels) lies inside the image: the pixels on which methods can be
    compared with :func:`reconstruction_error` (pass it as ``mask``)."""
    if not flows:
        raise ValueError("inside_all needs at least one flow")
    inside = None
    for flow in flows:
        h, w = flow.shape[-2:]
        u, v = sample_positions(flow).split(1, dim=1)   # checks the shape
        here = ((u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)).to(torch.float32)
        inside = here if inside is None else inside * here
    return inside


@torch.no_grad()
def reconstruction_error(target: Tensor, source: Tensor, flow: Tensor,
                         mask: Tensor | None = None) -> dict[str, float]:
    """Photometric error of ``backward_warp(source, flow)`` against ``target``.

    Args:
        target: ``(B, 3, H, W)`` the image to reconstruct (frame 1, or the left image).
        source: ``(B, 3, H, W)`` the image sampled (frame 2, or the right image).
        flow: ``(B, 2, H, W)`` pixels, ``target``'s pixel p matches ``source`` at ``p + F(p)``.
        mask: ``(B, 1, H, W)`` pixels to score (default all); pixels whose sample point leaves
            ``source`` are never scored.

    Returns:
        ``census`` (in [0, 1)), ``dssim`` (in [0, 1], channel mean) and ``coverage`` (the share
        of the image that was scored), each the mean over the batch of the per-image values.
    """
    _check_image_pair(target, source)
    if flow.dim() != 4 or flow.shape[1] != 2 or flow.shape[0] != target.shape[0] \
            or flow.shape[-2:] != target.shape[-2:]:
        raise ValueError(f"flow must be (B, 2, H, W) matching {tuple(target.shape)}, got "
                         f"{tuple(flow.shape)}")
    recon, inside = backward_warp(source.float(), flow.float())
    scored = inside if mask is None else inside * mask.float()
    target = target.float()
    rows = []
    for i in range(target.shape[0]):
        t, r, m = target[i:i + 1], recon[i:i + 1], scored[i:i + 1]
        rows.append((float(census_loss(t, r, m)),
                     float(masked_mean(dssim(t, r, "reflect").mean(1, keepdim=True), m)),
                     float(m.mean())))
    census, structural, coverage = (sum(v) / len(rows) for v in zip(*rows))
    return {"census": census, "dssim": structural, "coverage": coverage}


@torch.no_grad()
def census_by_region(target: Tensor, source: Tensor, flow: Tensor, regions: Mapping[str, Tensor],
                     mask: Tensor | None = None) -> dict[str, dict[str, float]]:
    """The census error of :func:`reconstruction_error`, region by region.

    The scored pixels are those of :func:`reconstruction_error` (``mask``, sample point inside
    ``source``, census window inside the image). For one image, a region's ``share`` is the
    fraction of the scored pixels that lie in it and its ``census`` the mean distance over
    them; where ``regions`` partition the image, ``sum(share * census)`` over the regions is
    :func:`reconstruction_error`'s census, so ``share * (census_A - census_B)`` is the part of
    the gap between two methods A and B that a region holds.

    Args:
        target, source, flow, mask: as :func:`reconstruction_error`; a batch of one image.
        regions: name -> ``(1, 1, H, W)`` 0/1 mask of the region.

    Returns:
        name -> ``{"share", "census"}`` (census 0 for a region with no scored pixel).
    """
    _check_image_pair(target, source)
    if target.shape[0] != 1 or flow.shape != (1, 2, *target.shape[-2:]):
        raise ValueError(f"census_by_region takes one image and its (1, 2, H, W) flow, got "
                         f"{tuple(target.shape)} and {tuple(flow.shape)}")
    recon, inside = backward_warp(source.float(), flow.float())
    distance, interior = census_distance(target.float(), recon)
    scored = inside * interior * (1.0 if mask is None else mask.float())
    total = float(scored.sum())
    out = {}
    for name, region in regions.items():
        if region.shape != scored.shape:
            raise ValueError(f"region {name!r} must be {tuple(scored.shape)}, got "
                             f"{tuple(region.shape)}")
        here = scored * region.float()
        count = float(here.sum())
        out[name] = {"share": count / total if total else 0.0,
                     "census": float((distance * here).sum()) / count if count else 0.0}
    return out


@torch.no_grad()
def left_right_consistency(disp_left: Tensor, disp_right: Tensor, threshold: float = 1.0
                           ) -> dict[str, float]:
    """Agreement of a stereo pair's two disparity maps.

    Args:
        disp_left: ``(B, 1, H, W)`` the left image's disparity ``d_L`` (pixels, ``>= 0``).
        disp_right: ``(B, 1, H, W)`` the right image's disparity ``d_R``: the right pixel
            ``x`` matches the left pixel ``x + d_R(x)``.
        threshold: pixels; an error above it counts as inconsistent.

    Returns:
        ``lr_error``: the mean of ``|d_L(x) - d_R(x - d_L(x))|`` in pixels; ``lr_outliers``: the
        share of those above ``threshold``; both over the left pixels whose match lies inside
        the right image, per image, averaged over the batch.
    """
    if disp_left.dim() != 4 or disp_left.shape[1] != 1 or disp_left.shape != disp_right.shape:
        raise ValueError(f"disp_left and disp_right must be (B, 1, H, W) of one shape, got "
                         f"{tuple(disp_left.shape)} and {tuple(disp_right.shape)}")
    right_there, inside = backward_warp(disp_right.float(), disparity_flow(disp_left.float()))
    error = (disp_left.float() - right_there).abs()
    errors, outliers = [], []
    for i in range(error.shape[0]):
        e, m = error[i:i + 1], inside[i:i + 1]
        errors.append(float(masked_mean(e, m)))
        outliers.append(float(masked_mean((e > threshold).float(), m)))
    return {"lr_error": sum(errors) / len(errors), "lr_outliers": sum(outliers) / len(outliers)}


@torch.no_grad()
def ramp_share(disp: Tensor) -> float:
    """The share of a disparity map's variance explained by a ground-plane ramp.

    For each image, ``R^2 = 1 - min_{a >= 0, v0} sum (d - a max(0, v - v0))^2 / sum (d -
    mean d)^2`` over all pixels, ``v`` the row index (a level camera sees a flat ground plane
    with disparity ``B fx / Z = (B / h_cam) (v - c_v)``: zero at the horizon row, linear below
    it). ``v0`` is searched over the rows ``-H .. H - 1`` (the horizon may lie above the image);
    ``a`` has a closed form for each. 1 for an exact
    ramp, near 0 for a disparity the rows do not explain (0 where no ramp fits better than the
    map's mean value).

    Args:
        disp: ``(B, 1, H, W)`` disparity in pixels.

    Returns:
        The batch mean of ``R^2`` (0 for a constant map, which no ramp needs explaining).
    """
    if disp.dim() != 4 or disp.shape[1] != 1:
        raise ValueError(f"disp must be (B, 1, H, W), got {tuple(disp.shape)}")
    d = disp.double()
    h, w = d.shape[-2:]
    row_sum = d.sum(-1)[:, 0]                                     # (B, H) sum of d per row
    v = torch.arange(h, dtype=torch.float64, device=d.device)
    v0 = torch.arange(-h, h, dtype=torch.float64, device=d.device)   # the horizon may be above
    ramps = (v[None, :] - v0[:, None]).clamp(min=0)              # (v0, v): max(0, v - v0)
    num = (ramps[None] * row_sum[:, None]).sum(-1)               # (B, v0): sum d * ramp
    den = w * (ramps ** 2).sum(-1)                                # (v0,):  sum ramp^2
    a = (num / den.clamp(min=1e-12)).clamp(min=0)
    total = (d ** 2).sum((1, 2, 3))
    residual = total[:, None] - 2 * a * num + a ** 2 * den[None]  # (B, v0)
    spread = total - d.sum((1, 2, 3)) ** 2 / (h * w)
    shares = [max(0.0, float(1 - residual[i].min() / spread[i])) if spread[i] > 1e-12 * max(1.0,
              float(total[i])) else 0.0 for i in range(d.shape[0])]
    return sum(shares) / len(shares)
