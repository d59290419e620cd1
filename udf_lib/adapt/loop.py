"""Adapting the networks to the user's frames (:func:`adapt_networks`): the paper's unsupervised
losses, the ones the frames allow (:func:`adapt_objective`), on those frames, under the
:class:`~udf_lib.adapt.guard.Guard`.

What the frames allow, with what the checkpoint has trained:

=============================== =========================================== ===================
frames                          terms                                       networks adapted
=============================== =========================================== ===================
two frames                      stage 1: ``l_opt-ph + lambda_sm l_opt-sm``  PWC-Flow
one stereo pair                 the stereo term ``lambda_st l_st``          PWC-Disp
two stereo pairs, no camera     stage 1 + the stereo term                   PWC-Flow, PWC-Disp
two stereo pairs with a camera  stage 3: every term of the paper            all three
=============================== =========================================== ===================

Each step takes ``batch_size`` pairs at random, applies the paper's augmentation (the stereo
mirror swap and the time-order swap, each with p = 0.5) and takes one Adam step
(:func:`udf_lib.train.train_step`). Every ``guard_every`` steps, and after the last, the guard
scores the networks on the unaugmented guard pairs; at the end each part keeps its best weights.
On a video or a folder the guard's pairs are held out of the training draws
(:func:`guard_split`); on a pair or two it watches the pairs trained on.
"""
from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor, nn
from tqdm.auto import tqdm

from ..data.datasets import mirror_intrinsics
from ..models.networks import Networks
from ..train import make_optimizer, train_step
from ..train.objective import stage1_objective, stage3_objective, stereo_objective
from ..train_config import TrainConfig
from .guard import PARTS, Guard

__all__ = ["AdaptConfig", "AdaptRecord", "adapt_objective", "augment", "guard_split",
           "adapt_networks"]

Batch = Mapping[str, Tensor]


@dataclass(frozen=True)
class AdaptConfig:
    """How long and how fast ``udf adapt`` trains.

    Attributes:
        seconds: wall-clock budget of the steps (the guard's checks included); None: no limit.
        steps: number of steps; None: as many as ``seconds`` allows. One of the two is needed.
        lr: Adam's learning rate (constant) of PWC-Flow and MotionNet.
        disp_lr: PWC-Disp's (None: ``lr``). The two defaults were chosen on four pairs of
            ``grey_fast`` (``benchmarks/adapt.py``, which scores them on other pairs and
            worlds).
        batch_size: pairs per step (drawn with replacement from the inputs).
        augment: the paper's mirror and time-order swaps.
        guard_every: steps between two checks of the guard.
        guard_pairs: how many input pairs (spread over the inputs) the guard scores.
        flow_margin, disp_margin: how far (a fraction of the start) the guard's flow and
            stereo scores must fall below their start for new weights to be kept
            (:class:`~udf_lib.adapt.guard.Guard`); chosen on the pairs of two shifted worlds
            (``benchmarks/adapt.py``).
        seed: seed of the draws and the augmentation.
    """

    seconds: float | None = 60.0
    steps: int | None = None
    lr: float = 5e-5
    disp_lr: float | None = 2e-4
    batch_size: int = 1
    augment: bool = True
    guard_every: int = 5
    guard_pairs: int = 4
    flow_margin: float = 0.0
    disp_margin: float = 0.02
    seed: int = 0

    def __post_init__(self) -> None:
        if self.seconds is None and self.steps is None:
            raise ValueError("AdaptConfig: give seconds or steps")
        if self.seconds is not None and not self.seconds > 0:
            raise ValueError(f"AdaptConfig.seconds must be > 0, got {self.seconds}")
        for name in ("steps", "batch_size", "guard_every", "guard_pairs"):
            value = getattr(self, name)
            if value is not None and (int(value) != value or value < 1):
                raise ValueError(f"AdaptConfig.{name} must be a whole number >= 1, got {value}")
        for name in ("lr", "disp_lr"):
            value = getattr(self, name)
            if value is not None and not (0 < value < float("inf")):
                raise ValueError(f"AdaptConfig.{name} must be > 0, got {value}")
        for name in ("flow_margin", "disp_margin"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"AdaptConfig.{name} must be in [0, 1), got "
                                 f"{getattr(self, name)}")


@dataclass
class AdaptRecord:
    """What :func:`adapt_networks` did.

    Attributes:
        objective: the terms' name (``"stage 1"``, ``"stereo"``, ``"stage 1 + stereo"``,
            ``"stage 3"``); networks: the networks adapted.
        steps, seconds: steps taken and their wall time.
        losses: ``{"step", "total", ...terms}`` of every step.
        guard: the guard's checks ``{"step", "flow", "disp"}``; kept: per part the step whose
            weights it kept (0: the original); start, best: per part the guard scores.
    """

    objective: str
    networks: tuple[str, ...]
    steps: int = 0
    seconds: float = 0.0
    losses: list[dict[str, float]] = field(default_factory=list)
    guard: list[dict[str, float]] = field(default_factory=list)
    kept: dict[str, int] = field(default_factory=dict)
    start: dict[str, float] = field(default_factory=dict)
    best: dict[str, float] = field(default_factory=dict)


def adapt_objective(batch: Batch, trained: Sequence[str]) -> tuple[str, tuple[str, ...]]:
    """The terms the frames of ``batch`` allow and the networks they adapt (module docstring).

    Args:
        batch: ``L1`` and any of ``L2``, ``R1``, ``R2``, ``K`` + ``baseline``.
        trained: the networks the checkpoint has trained (a stage-1 checkpoint: flow only).

    Raises:
        ValueError: nothing to adapt (one image, or a stereo pair for a flow-only checkpoint).
    """
    motion, stereo = "L2" in batch, "R1" in batch
    flow = motion and "flow" in trained
    disp = stereo and "disp" in trained
    if flow and disp and "R2" in batch and "K" in batch and "pose" in trained:
        return "stage 3", ("flow", "disp", "pose")
    if flow and disp and "R2" in batch:
        return "stage 1 + stereo", ("flow", "disp")
    if flow:
        return "stage 1", ("flow",)
    if disp:
        return "stereo", ("disp",)
    raise ValueError("nothing to adapt: the frames and the checkpoint allow no loss (two frames "
                     "adapt PWC-Flow, a stereo pair PWC-Disp of a stage-2 or stage-3 checkpoint)")


def _loss(nets: Networks, batch: Batch, config: TrainConfig, objective: str
          ) -> tuple[Tensor, dict[str, Tensor]]:
    if objective == "stage 3":
        return stage3_objective(nets, batch, config)
    if objective == "stereo":
        return stereo_objective(nets, batch, config)
    total, terms = stage1_objective(nets, batch, config)
    if objective == "stage 1 + stereo":
        st_total, st_terms = stereo_objective(nets, batch, config)
        total = total + st_total
        terms = {**terms, **{k: v for k, v in st_terms.items() if k != "total"}, "total": total}
    return total, terms


class _Objective(nn.Module):
    """``forward(batch) -> (total, terms)`` of :func:`_loss`, for :func:`train_step`."""

    def __init__(self, nets: Networks, config: TrainConfig, objective: str) -> None:
        super().__init__()
        self.nets, self.config, self.objective = nets, config, objective

    def forward(self, batch: Batch) -> tuple[Tensor, dict[str, Tensor]]:
        return _loss(self.nets, batch, self.config, self.objective)


def augment(batch: Batch, rng: np.random.Generator) -> dict[str, Tensor]:
    """The paper's augmentation of whatever ``batch`` holds, each with p = 0.5: the mirror swap
    (every image flipped; with right images left and right swap, so that disparities stay
    positive; ``K`` mirrored) and, with a second frame, the time-order swap."""
    out = dict(batch)
    if rng.random() < 0.5:
        width = batch["L1"].shape[-1]
        for t in ("1", "2"):
            left, right = batch.get(f"L{t}"), batch.get(f"R{t}")
            if right is not None:
                out[f"L{t}"], out[f"R{t}"] = right.flip(-1), left.flip(-1)
            elif left is not None:
                out[f"L{t}"] = left.flip(-1)
        if "K" in batch:
            out["K"] = mirror_intrinsics(batch["K"], width)
    if "L2" in out and rng.random() < 0.5:
        out["L1"], out["L2"] = out["L2"], out["L1"]
        if "R2" in out:
            out["R1"], out["R2"] = out["R2"], out["R1"]
    return out


def _stack(batches: Sequence[Batch]) -> dict[str, Tensor]:
    return {k: torch.cat([b[k] for b in batches]) for k in batches[0]}


def spread(n: int, k: int) -> list[int]:
    """``min(n, k)`` indices spread evenly over ``range(n)``."""
    return sorted(set(np.linspace(0, n - 1, min(n, k)).round().astype(int).tolist()))


def guard_split(pairs: Sequence[Batch], guard_pairs: int
                ) -> tuple[list[Batch], list[Batch]]:
    """``(the guard's pairs, the pairs to train on)``. With at least ``3 * guard_pairs`` pairs
    (a video, a folder) the guard watches ``guard_pairs`` of them, spread over the input, that
    are left out of the training draws: its scores then say whether adapting generalises along
    the video. With fewer (a pair or two: test-time training) it watches them all, and they are
    trained on."""
    watched = spread(len(pairs), guard_pairs)
    if len(pairs) < 3 * guard_pairs:
        return [pairs[i] for i in watched], list(pairs)
    return ([pairs[i] for i in watched],
            [p for i, p in enumerate(pairs) if i not in set(watched)])


def _optimizer(nets: Networks, names: Sequence[str], cfg: AdaptConfig) -> torch.optim.Adam:
    """Adam (:func:`udf_lib.train.make_optimizer`) with one parameter group per network
    adapted: PWC-Disp at ``cfg.disp_lr``, the others at ``cfg.lr``."""
    groups = [{"params": list(getattr(nets, n).parameters()),
               "lr": cfg.disp_lr if n == "disp" and cfg.disp_lr is not None else cfg.lr}
              for n in names]
    optimizer = make_optimizer(groups[0]["params"], groups[0]["lr"])
    optimizer.param_groups[0]["lr"] = groups[0]["lr"]
    for group in groups[1:]:
        optimizer.add_param_group(group)
    return optimizer


def adapt_networks(nets: Networks, config: TrainConfig, pairs: Sequence[Batch],
                   trained: Sequence[str], cfg: AdaptConfig = AdaptConfig(),
                   progress: bool = True) -> AdaptRecord:
    """Fine-tune ``nets`` in place on ``pairs`` (module docstring); returns the record.

    Args:
        nets: the three networks, float32 (those not adapted are left untouched).
        config: the checkpoint's config: loss weights, options, alignment.
        pairs: batches of one pair each, ``(1, 3, H, W)`` images at the networks' size, ``K``
            ``(1, 3, 3)`` scaled to it, ``baseline`` ``(1,)``; all with the same keys.
        trained: the networks the checkpoint has trained.
        cfg: budget, learning rate and guard.
    """
    objective, names = adapt_objective(pairs[0], trained)
    record = AdaptRecord(objective, names)
    watched, pairs = guard_split(pairs, cfg.guard_pairs)
    guard = Guard(watched, [p for p in PARTS if any(n in names for n in PARTS[p])],
                  {"flow": cfg.flow_margin, "disp": cfg.disp_margin})
    guard.begin(nets)
    params = []
    for name in ("flow", "disp", "pose"):
        for p in getattr(nets, name).parameters():
            p.requires_grad_(name in names)
            if name in names:
                params.append(p)
    optimizer = _optimizer(nets, names, cfg)
    module = _Objective(nets, config, objective)
    rng = np.random.default_rng(cfg.seed)
    start = time.perf_counter()
    bar = tqdm(total=cfg.steps, desc=f"adapt ({objective})", unit="step", disable=not progress)
    while True:
        elapsed = time.perf_counter() - start
        if (cfg.steps is not None and record.steps >= cfg.steps) or \
                (cfg.seconds is not None and elapsed >= cfg.seconds):
            break
        chosen = [pairs[i] for i in rng.integers(0, len(pairs), cfg.batch_size)]
        batch = _stack([augment(b, rng) if cfg.augment else b for b in chosen])
        result = train_step(module, optimizer, batch, None)
        record.steps += 1
        record.losses.append({"step": record.steps, **result.terms})
        if record.steps % cfg.guard_every == 0:
            guard.check(nets, record.steps)
        bar.update(1)
        bar.set_postfix(loss=f"{result.terms.get('total', float('nan')):.4f}")
    bar.close()
    if record.steps % cfg.guard_every:
        guard.check(nets, record.steps)
    guard.restore(nets)
    for p in params:
        p.requires_grad_(False)
    record.seconds = time.perf_counter() - start
    record.guard, record.kept = guard.history, guard.kept
    record.start, record.best = guard.start, guard.best
    return record
