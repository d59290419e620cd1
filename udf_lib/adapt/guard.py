"""The guard of an adaptation: which weights each network keeps (:class:`Guard`).

Fine-tuning on a few frames can make a network worse on them while its training loss falls: the
occlusion-aware loss scores only the pixels it believes visible, so a flow that marks the hard
part of a large motion as occluded pays nothing for it. The guard scores what the loss cannot
hide: the census distance (:func:`udf_lib.losses.census_distance`) of frame 1 against frame 2
warped by ``F12``, and of the left image against the right one warped by ``(-d, 0)``, on a
**fixed** set of pixels -- those where the networks' output *before* adapting stays inside the
other image, away from the census band. A pixel whose sample has left the other image since
costs what it cost before adapting: leaving is neither rewarded nor punished. (Punishing it
with the largest distance, 1, rejects the right answer where it matters most: in fast driving
the adapted flow grows and the pixels near the image border truly leave frame 2, so that
census rose while the EPE fell: ``benchmarks/README.md``, ``adapt.py``, ``grey_fast``.) Every
``guard_every`` steps the guard scores the networks on the guard pairs (the inputs themselves,
not augmented) and keeps,
per part (flow; disparity with the pose), the weights of the lowest score so far that is also
below the start by a margin (``margins``, relative); at the end they are restored. A part whose
score never falls below its start by that margin keeps its original weights: no input is made
worse by this measure. The disparity has a margin (2 % by default,
:class:`~udf_lib.adapt.loop.AdaptConfig`) because its census ranks small changes of the
disparity less well than D1-all does: a disparity whose census fell by a little can have a
higher D1-all (``benchmarks/README.md``, ``adapt.py``: pairs made worse in D1-all).
"""
from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor

from ..losses import census_distance
from ..pipeline import Figure2Plan, run_figure2
from ..warp import backward_warp

__all__ = ["PARTS", "census_map", "flow_score", "stereo_score", "Guard"]

Batch = Mapping[str, Tensor]
#: The parts the guard keeps apart, and the networks of each (the pose goes with the disparity:
#: both learn from the depth).
PARTS = {"flow": ("flow",), "disp": ("disp", "pose")}


def census_map(target: Tensor, source: Tensor, flow: Tensor) -> tuple[Tensor, Tensor]:
    """``(distance, inside)``, both ``(B, 1, H, W)``: the census distance of ``target`` against
    ``source`` warped by ``flow`` (images ``(B, C, H, W)``, flow ``(B, 2, H, W)`` px), and 1
    where the sample lies inside ``source``."""
    recon, inside = backward_warp(source, flow)
    distance, _ = census_distance(target, recon)
    return distance, inside


def _census_on(target: Tensor, source: Tensor, flow: Tensor, mask: Tensor,
               base: Tensor | None = None) -> float:
    """Mean census distance of ``target`` against ``source`` warped by ``flow`` over ``mask``
    (all ``(B, C, H, W)``; ``mask`` ``(B, 1, H, W)`` of 0/1). A pixel whose sample leaves
    ``source`` costs ``base`` there (``(B, 1, H, W)``: the distance before adapting), or the
    largest distance 1 where ``base`` is None."""
    distance, inside = census_map(target, source, flow)
    fallback = torch.ones_like(distance) if base is None else base
    distance = torch.where(inside > 0.5, distance, fallback)
    return float((distance * mask).sum().detach() / mask.sum().clamp_min(1.0))


def _disparity_flow(disp: Tensor) -> Tensor:
    """``(B, 1, H, W)`` left disparity -> ``(B, 2, H, W)`` flow ``(-d, 0)`` into the right."""
    return torch.cat([-disp, torch.zeros_like(disp)], dim=1)


def _scored(target: Tensor, source: Tensor, flow: Tensor) -> Tensor:
    """``(B, 1, H, W)`` pixels whose match under ``flow`` lies in ``source``, off the census
    band."""
    inside = backward_warp(source, flow)[1]
    _, interior = census_distance(target, target)
    return inside * interior


def flow_score(batch: Batch, flow: Tensor, mask: Tensor, base: Tensor | None = None) -> float:
    """Census distance of ``L1`` against ``L2`` warped by ``flow`` ``(B, 2, H, W)`` on ``mask``;
    a sample out of ``L2`` costs ``base`` (:func:`_census_on`)."""
    return _census_on(batch["L1"], batch["L2"], flow, mask, base)


def stereo_score(batch: Batch, disp: Tensor, mask: Tensor, base: Tensor | None = None
                 ) -> float:
    """Census distance of ``L1`` against ``R1`` warped by the left disparity ``disp``
    ``(B, 1, H, W)`` on ``mask``; a sample out of ``R1`` costs ``base``."""
    return _census_on(batch["L1"], batch["R1"], _disparity_flow(disp), mask, base)


def _outputs(nets, batch: Batch, parts: Sequence[str]) -> dict[str, Tensor]:
    """The finest ``F12`` and left disparity of ``batch`` (one Figure 2 pass, no gradient)."""
    plan = Figure2Plan(flows="forward" if "flow" in parts else "none",
                       disparities="left" if "disp" in parts else "none", pose=False)
    with torch.no_grad():
        out = run_figure2(nets, {k: v for k, v in batch.items() if k not in ("K", "baseline")},
                          plan)
    return {"flow": out.flow12[0] if out.flow12 else None,
            "disp": out.disp1[0][:, :1] if out.disp1 else None}


@dataclass
class Guard:
    """Keeps, per part, the weights with the lowest guard score (module docstring).

    Attributes:
        pairs: the guard's batches, ``L1, L2`` (flow) and ``L1, R1`` (disparity), ``(1, 3, H,
            W)`` at the networks' size.
        parts: ``"flow"`` and / or ``"disp"`` (:data:`PARTS`): the parts being adapted.
        margins: per part, how far below its start (a fraction of it) a score must fall to be
            kept (a part not named: 0).
        masks: per part, one fixed ``(1, 1, H, W)`` mask per pair.
        bases: per part, one ``(1, 1, H, W)`` census distance per pair before adapting (what a
            pixel whose sample leaves the other image costs).
        start: per part, the score before adapting (mean over the pairs).
        best: per part, the lowest score so far; ``kept``: the step it was reached at (0: the
            original weights).
        history: ``{"step", "flow", "disp"}`` of every check.
    """

    pairs: Sequence[Batch]
    parts: Sequence[str]
    margins: Mapping[str, float] = field(default_factory=dict)
    masks: dict[str, list[Tensor]] = field(default_factory=dict)
    bases: dict[str, list[Tensor]] = field(default_factory=dict)
    start: dict[str, float] = field(default_factory=dict)
    best: dict[str, float] = field(default_factory=dict)
    kept: dict[str, int] = field(default_factory=dict)
    history: list[dict[str, float]] = field(default_factory=list)
    _states: dict[str, dict] = field(default_factory=dict, repr=False)

    def begin(self, nets) -> None:
        """Fix the scored pixels from ``nets`` as they are, and take their scores as the start."""
        self.masks = {p: [] for p in self.parts}
        self.bases = {p: [] for p in self.parts}
        for batch in self.pairs:
            out = _outputs(nets, batch, self.parts)
            for part, source, flow in (("flow", "L2", out["flow"]),
                                       ("disp", "R1", _disparity_flow(out["disp"])
                                        if out["disp"] is not None else None)):
                if part in self.parts:
                    self.masks[part].append(_scored(batch["L1"], batch[source], flow))
                    self.bases[part].append(census_map(batch["L1"], batch[source], flow)[0])
        scores = self.scores(nets)
        self.start, self.best = dict(scores), dict(scores)
        self.kept = {p: 0 for p in self.parts}
        self.history = [{"step": 0, **scores}]
        self._states = {p: self._copy(nets, p) for p in self.parts}

    def scores(self, nets) -> dict[str, float]:
        """Per part, the mean guard score of ``nets`` over the guard pairs."""
        sums = {p: 0.0 for p in self.parts}
        for i, batch in enumerate(self.pairs):
            out = _outputs(nets, batch, self.parts)
            if "flow" in self.parts:
                sums["flow"] += flow_score(batch, out["flow"], self.masks["flow"][i],
                                           self.bases["flow"][i])
            if "disp" in self.parts:
                sums["disp"] += stereo_score(batch, out["disp"], self.masks["disp"][i],
                                             self.bases["disp"][i])
        return {p: s / len(self.pairs) for p, s in sums.items()}

    def check(self, nets, step: int) -> dict[str, float]:
        """Score ``nets`` after ``step`` steps; keep a part's weights where it improved."""
        scores = self.scores(nets)
        self.history.append({"step": step, **scores})
        for part, score in scores.items():
            if score < self.best[part] and \
                    score < self.start[part] * (1.0 - self.margins.get(part, 0.0)):
                self.best[part], self.kept[part] = score, step
                self._states[part] = self._copy(nets, part)
        return scores

    def restore(self, nets) -> None:
        """Load each part's kept weights into ``nets``."""
        for part, states in self._states.items():
            for name, state in states.items():
                getattr(nets, name).load_state_dict(state)

    @staticmethod
    def _copy(nets, part: str) -> dict[str, dict[str, Tensor]]:
        return {name: copy.deepcopy(getattr(nets, name).state_dict()) for name in PARTS[part]}
