"""Per-image metrics into dataset figures: :class:`Ratio` keeps a numerator and a denominator
apart, so that :func:`aggregate_images` can take the paper's mean over images or the devkit's
pooled ratio."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Ratio:
    """One metric of one image as ``num / den``, kept apart so that images can be pooled.

    Attributes:
        num: numerator (a sum of errors or a count of outliers).
        den: denominator (a pixel count).
        min_den: the denominator is floored at this before dividing (UDF's ``epe_occ``: 1).
        empty: the value when the (floored) denominator is 0: NaN where UDF divides 0 by 0
            (``epe_move`` of an image without moving pixels), 0 where UDF guards (D1 rates).
    """

    num: float
    den: float
    min_den: float = 0.0
    empty: float = math.nan

    def value(self) -> float:
        den = max(self.den, self.min_den)
        return self.num / den if den > 0 else self.empty

    def __add__(self, other: Ratio) -> Ratio:
        same_empty = (self.empty == other.empty
                      or (math.isnan(self.empty) and math.isnan(other.empty)))
        if self.min_den != other.min_den or not same_empty:
            raise ValueError(f"cannot pool ratios of different metrics: {self} + {other}")
        return Ratio(self.num + other.num, self.den + other.den, self.min_den, self.empty)


def aggregate_images(per_image: Sequence[Mapping[str, Ratio | float]], pooled: bool = False,
                     skip_nan: bool = True) -> dict[str, float]:
    """Dataset value of every metric from the per-image results.

    Args:
        per_image: one dict per image, all with the same keys; values are :class:`Ratio`
            (flow, disparity, region R) or floats (depth, segmentation).
        pooled: ``False`` (default, the paper's / UDF's): arithmetic mean of the per-image
            values. ``True`` (KITTI devkit): sum numerators and denominators over all images,
            then divide; needs :class:`Ratio` values.
        skip_nan: with ``pooled=False``, leave out images where a metric is NaN (e.g.
            ``epe_move`` of an image without moving pixels), NaN if no image has it. UDF's
            plain ``np.mean`` would return NaN instead; on KITTI 2015 every image has moving
            pixels, so both agree there. ``False`` reproduces the plain mean.

    Returns:
        ``{key: float}``.
    """
    if len(per_image) == 0:
        raise ValueError("per_image is empty: no image to aggregate")
    keys = list(per_image[0])
    for i, d in enumerate(per_image):
        if set(d) != set(keys):
            raise ValueError(f"per_image[{i}] has keys {sorted(d)}, "
                             f"per_image[0] has {sorted(keys)}")
    out: dict[str, float] = {}
    for k in keys:
        values = [d[k] for d in per_image]
        if pooled:
            if not all(isinstance(v, Ratio) for v in values):
                raise ValueError(f"pooled aggregation of {k!r} needs Ratio values (use the "
                                 f"*_ratios functions); {k!r} has floats")
            total = values[0]
            for v in values[1:]:
                total = total + v
            out[k] = float(total.value())
        else:
            xs = np.array([v.value() if isinstance(v, Ratio) else float(v) for v in values])
            if skip_nan:
                xs = xs[~np.isnan(xs)]
            out[k] = float(xs.mean()) if xs.size else math.nan
    return out


def prefix_keys(prefix: str, values: Mapping[str, float]) -> dict[str, float]:
    """``{"epe_all": x}`` -> ``{"flow.epe_all": x}`` for ``prefix="flow"``."""
    return {f"{prefix}.{k}": v for k, v in values.items()}


def ratio_values(ratios: Mapping[str, Ratio]) -> dict[str, float]:
    """The value of each :class:`Ratio` (numerator over denominator), as floats."""
    return {k: float(r.value()) for k, r in ratios.items()}
