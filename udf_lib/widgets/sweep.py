"""The runs of a sweep side by side (notebook 15): each run's learned flow on one validation
pair, next to the image and the ground truth (:func:`sweep_flows`, :func:`sweep_flow_figure`),
and a slider over the pairs (:func:`sweep_widget`)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence, Union

import numpy as np

if TYPE_CHECKING:
    import ipywidgets
    from matplotlib.figure import Figure

    from ..sweep import RunRecord

__all__ = ["SweepFlows", "sweep_flows", "sweep_flow_figure", "sweep_widget"]

PathLike = Union[str, os.PathLike]


class SweepFlows:
    """Each finished run's best stage-1 flow network (``stage1/best.pt``, else ``last.pt``) on
    the pairs of a KITTI-2015-layout folder ``val``, loaded once."""

    def __init__(self, records: Sequence["RunRecord"], val: PathLike) -> None:
        from ..data.datasets import Kitti2015Eval
        from ..evaluate import load_predictor

        self.val = Path(val)
        self.predictors = {}
        for r in records:
            stage = r.folder / "stage1"
            ckpt = stage / "best.pt" if (stage / "best.pt").is_file() else stage / "last.pt"
            if ckpt.is_file():
                self.predictors[r.run.label] = load_predictor(ckpt, align=False, rigid=False)
        self.dataset = Kitti2015Eval(self.val, None)
        self.inputs = {p.size: Kitti2015Eval(self.val, p.size) for p in self.predictors.values()}

    def __len__(self) -> int:
        return len(self.dataset)

    def pair(self, index: int) -> dict[str, np.ndarray]:
        """Pair ``index``: ``"L1"`` (the image, ``(H, W, 3)`` uint8-range float), ``"ground
        truth"`` and one flow ``(H, W, 2)`` per run label (pixels of the image's resolution,
        predicted at each network's input size and resized as the evaluation does), and
        ``"valid"`` ``(H, W)`` bool (where the ground truth is)."""
        from ..data.datasets import Kitti2015Eval
        from ..evaluate import flow_to_original
        from ..viz import to_numpy_image

        item = self.dataset[index]
        gt, valid = item["flow_occ"], item["flow_occ_valid"]
        h, w = gt.shape[:2]
        out = {"L1": to_numpy_image(item["L1"]), "ground truth": gt, "valid": valid}
        for label, predictor in self.predictors.items():
            batch = Kitti2015Eval.collate([self.inputs[predictor.size][index]])
            flow = predictor.predict(batch)[""].flow[0].permute(1, 2, 0).numpy()
            out[label] = flow_to_original(flow, (w, h))
        return out


def sweep_flows(records: Sequence["RunRecord"], val: PathLike, index: int
                ) -> dict[str, np.ndarray]:
    """:meth:`SweepFlows.pair` without keeping the networks."""
    return SweepFlows(records, val).pair(index)


def sweep_flow_figure(pair: dict[str, np.ndarray]) -> "Figure":
    """The image, the ground-truth flow and each run's flow, in one row (one colour scale: the
    largest true motion), each run titled with its end-point error on the valid pixels (px)."""
    from matplotlib.figure import Figure

    from ..viz import flow_to_color

    gt, valid = pair["ground truth"], pair["valid"]
    scale = float(np.abs(gt[valid]).max()) if valid.any() else None
    runs = [k for k in pair if k not in ("L1", "ground truth", "valid")]
    fig = Figure(figsize=(3.2 * (2 + len(runs)), 1.6))
    axes = fig.subplots(1, 2 + len(runs))
    panels = [(pair["L1"], "$L_1$"), (flow_to_color(gt, scale), "ground truth")]
    for label in runs:
        epe = np.linalg.norm(pair[label] - gt, axis=-1)[valid].mean() if valid.any() else np.nan
        panels.append((flow_to_color(pair[label], scale), f"{label}\nEPE {epe:.2f} px"))
    for ax, (picture, title) in zip(axes, panels):
        ax.imshow(picture)
        ax.set_title(title, fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    return fig


def sweep_widget(flows: SweepFlows, index: int = 0,
                 show: Callable[["Figure"], None] | None = None) -> "ipywidgets.interactive":
    """A slider over the pairs of ``flows``; each move draws :func:`sweep_flow_figure` (with
    ``show``, default IPython's ``display``). The widget's ``result`` is the pair shown."""
    import ipywidgets as w

    if show is None:
        from IPython.display import display as show

    def update(pair: int) -> dict[str, np.ndarray]:
        shown = flows.pair(pair)
        show(sweep_flow_figure(shown))
        return shown

    slider = w.IntSlider(value=index, min=0, max=len(flows) - 1, description="pair",
                         continuous_update=False)
    return w.interactive(update, pair=slider)
