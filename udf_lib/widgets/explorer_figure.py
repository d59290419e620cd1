"""The explorer's figure and its sliders (notebook 13)."""
from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from .explorer import (FLOW_TITLES, WEIGHTED_TERMS, Alignment, ExplorerResult, ExplorerSettings,
                       align, explore, flow_hwc, format_terms, loss_terms)
from .explorer_inputs import EXPLORER_PAIR, ExplorerCache, ExplorerInputs


if TYPE_CHECKING:
    import ipywidgets
    from matplotlib.figure import Figure


#: Gap between the panels of the explorer's mosaic and height of a title band, pixels.
_GAP, _TITLE = 8, 34


def _mosaic(panels: list[np.ndarray], ncols: int) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Equal-size ``(h, w, 3)`` uint8 panels laid out on white with a title band above each
    row; returns the image and the (x, y) pixel position of each panel's title (bottom centre)."""
    h, w = panels[0].shape[:2]
    nrows = -(-len(panels) // ncols)
    out = np.full((nrows * (h + _TITLE), ncols * w + (ncols - 1) * _GAP, 3), 255, np.uint8)
    anchors = []
    for i, panel in enumerate(panels):
        top, left = (i // ncols) * (h + _TITLE) + _TITLE, (i % ncols) * (w + _GAP)
        out[top:top + h, left:left + w] = panel
        anchors.append((left + w / 2, top - 3))
    return out, anchors


def explorer_figure(inputs: ExplorerInputs, result: ExplorerResult,
                    max_error: float = 10.0) -> "Figure":
    """The explorer's figure: ``M1`` over the moving cars, region ``R``, the refined rigid flow,
    the end-point-error maps of ``F_opt``, ``F_rig``, ``F_rig'`` (black = 0, yellow >=
    ``max_error`` px, grey where the ground truth is invalid) and the weighted loss terms.

    The six maps are one mosaic in one axes (drawing is what an update waits for; one axes
    draws several times faster than six).

    Returns:
        A matplotlib ``Figure`` made with ``pyplot`` (``plt.show()`` displays it).
    """
    import matplotlib.pyplot as plt

    from ..viz import error_to_color, flow_to_color, mask_overlay

    s, al, L1 = result.settings, result.alignment, inputs.left1[0]
    moving, valid = inputs.gt_moving, inputs.gt_valid_occ
    max_flow = float(np.linalg.norm(inputs.gt_flow, axis=2)[valid].max(initial=1.0))
    cars = mask_overlay(L1, moving, (255, 40, 40), 0.35)
    t_err, r_err = al.pose_errors["refined"]
    panels = [
        (mask_overlay(cars, result.motion[0, 0], (40, 255, 40), 0.55),
         f"M1 (green) over moving cars (red), δ = {s.delta:g} px\n"
         f"mean IoU with the cars {result.mask_scores['mean_iou']:.2f}"),
        (mask_overlay(cars, al.region[0, 0], (40, 90, 255), 0.55),
         f"region R: {100 * s.fraction:.0f} % of the visible points\n"
         f"moving-car pixels in R: {100 * al.moving_in_region:.1f} %"),
        (flow_to_color(flow_hwc(al.flows["rigid_refined"]), max_flow),
         f"F_rig' (refined pose)\npose error {100 * t_err:.1f} cm, {r_err:.2f}°"),
    ]
    for name in ("optical", "rigid", "rigid_refined"):
        m = al.flow_metrics[name]
        img = error_to_color(np.nan_to_num(al.epe[name]), max_error)
        img[~valid] = 128
        panels.append((img, f"EPE {FLOW_TITLES[name]}\nstatic {m['epe_static']:.2f} px, "
                            f"moving {m['epe_move']:.2f} px"))
    mosaic, anchors = _mosaic([p for p, _ in panels], 3)
    fig = plt.figure(figsize=(13.0, 5.4))
    ax = fig.add_axes((0.01, 0.36, 0.98, 0.63))
    ax.imshow(mosaic, interpolation="nearest")
    ax.axis("off")
    for (x, y), (_, title) in zip(anchors, panels):
        ax.text(x, y, title, ha="center", va="bottom", fontsize=9)
    ax = fig.add_axes((0.07, 0.06, 0.9, 0.22))
    names = [k for k, _ in WEIGHTED_TERMS]
    values = [result.weighted[k] for k in names]
    bars = ax.barh(names, values, color="#4c72b0")
    for bar, (k, w) in zip(bars, WEIGHTED_TERMS):
        weight = 1.0 if w is None else getattr(s, w)
        ax.text(bar.get_width(), bar.get_y() + bar.get_height() / 2,
                f" {weight:g} x {result.terms[k]:.4f}", va="center", fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, max(max(values), 1e-6) * 1.35)
    ax.set_title(f"stage-3 loss {result.total:.4f} (weighted terms; α = {s.alpha:g}, "
                 f"β = {s.beta:g})", fontsize=9)
    ax.tick_params(labelsize=8)
    return fig


def explorer_sliders(settings: ExplorerSettings = ExplorerSettings(), index: int = EXPLORER_PAIR,
                     count: int = 1) -> dict[str, "ipywidgets.Widget"]:
    """One slider per field of :class:`ExplorerSettings` plus ``pair`` (which sample), all with
    ``continuous_update=False`` (they fire on release). Loss weights use log sliders."""
    import ipywidgets as w

    common = {"continuous_update": False, "style": {"description_width": "8em"},
              "layout": w.Layout(width="30em")}

    def log(name: str, label: str, lo: int, hi: int) -> "ipywidgets.Widget":
        return w.FloatLogSlider(value=getattr(settings, name), base=10, min=lo, max=hi,
                                step=0.1, description=label, readout_format=".3g", **common)

    return {
        "pair": w.IntSlider(value=index, min=0, max=max(count - 1, 0), description="pair",
                            **common),
        "delta": w.FloatSlider(value=settings.delta, min=0.25, max=10.0, step=0.25,
                               description="δ (px)", **common),
        "fraction": w.FloatSlider(value=settings.fraction, min=0.05, max=1.0, step=0.05,
                                  description="region fraction", **common),
        "lambda_sm": log("lambda_sm", "λ_sm", -2, 2),
        "lambda_st": log("lambda_st", "λ_st", -2, 1),
        "lambda_rig": log("lambda_rig", "λ_rig", -2, 2),
        "lambda_con": log("lambda_con", "λ_con", -4, 0),
        "alpha": w.FloatSlider(value=settings.alpha, min=0.0, max=1.0, step=0.05,
                               description="α (SSIM)", **common),
        "beta": w.FloatSlider(value=settings.beta, min=0.0, max=30.0, step=0.5,
                              description="β (edges)", **common),
    }


def explorer_widget(cache: ExplorerCache, index: int = EXPLORER_PAIR,
                    settings: ExplorerSettings = ExplorerSettings(),
                    memo_size: int = 64) -> "ipywidgets.interactive":
    """The explorer: :func:`explorer_sliders` wired to :func:`explore` and
    :func:`explorer_figure` with ``ipywidgets.interactive``; each update draws the figure into
    the widget's ``Output`` (``plt.show()``) and prints :func:`format_terms`.

    The networks' outputs come from ``cache`` (once per pair); :func:`align` is memoised per
    ``(pair, fraction)`` and :func:`loss_terms` per ``(pair, fraction, delta, alpha, beta)``, so
    moving a loss weight only re-weights the terms and redraws. The returned widget's
    ``result`` is the latest :class:`ExplorerResult` (``interactive`` sets it), which makes the
    wiring testable without a browser.
    """
    import ipywidgets as w
    import matplotlib.pyplot as plt

    if not 0 <= index < len(cache):
        raise IndexError(f"explorer_widget: pair index {index} out of range 0..{len(cache) - 1}")

    @functools.lru_cache(maxsize=memo_size)
    def aligned(pair: int, fraction: float) -> Alignment:
        return align(cache.get(pair), fraction)

    @functools.lru_cache(maxsize=memo_size)
    def terms(pair: int, fraction: float, delta: float, alpha: float, beta: float
              ) -> dict[str, float]:
        return loss_terms(cache.get(pair), aligned(pair, fraction),
                          ExplorerSettings(fraction=fraction, delta=delta, alpha=alpha,
                                           beta=beta))

    def update(pair: int, **values: float) -> ExplorerResult:
        s = ExplorerSettings(**values)
        inputs = cache.get(pair)
        result = explore(inputs, s, aligned(pair, s.fraction),
                         terms(pair, s.fraction, s.delta, s.alpha, s.beta))
        fig = explorer_figure(inputs, result)
        plt.show()
        plt.close(fig)
        print(f"pair {inputs.frame_id}: {format_terms(result)}")
        return result

    return w.interactive(update, **explorer_sliders(settings, index, len(cache)))
