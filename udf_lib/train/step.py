"""One optimizer step (:func:`train_step`), the order of the training data
(:func:`stream_items`, :func:`load_batch`, a stage's batches: :class:`StageBatches`) and the
random state a resumed run restores (:func:`rng_state`, :func:`set_rng_state`).

Data order: step ``k`` of a stage takes the next ``batch_size`` items of an endless stream whose
epoch ``e`` is a permutation of the dataset seeded by ``(seed, stage, e)``; the position in the
stream is saved, so a resumed run sees exactly the batches the uninterrupted run would have seen.
"""
from __future__ import annotations

import os
import random
from dataclasses import dataclass
from typing import Any, Mapping, Sequence, Union

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor, nn

from ..data.datasets import RawPairs, training_pairs
from ..train_config import Phase, TrainConfig
from .distributed import Distributed

__all__ = ["make_optimizer", "StepResult", "train_step", "stream_items", "load_batch",
           "stage_dataset", "StageBatches", "rng_state", "set_rng_state"]

PathLike = Union[str, os.PathLike]


def make_optimizer(params: Sequence[nn.Parameter], lr: float) -> torch.optim.Adam:
    """Adam with the paper's ``beta = (0.9, 0.999)`` (and TF's default eps = 1e-8), no weight
    decay (the original declares 4e-4 but never applies it)."""
    return torch.optim.Adam(params, lr=lr, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.0)


@dataclass
class StepResult:
    """Outcome of :func:`train_step`: every loss term as a float, and whether the step was
    skipped because the loss (in any process) was not finite."""

    terms: dict[str, float]
    skipped: bool


def _all_finite(total: Tensor, distributed: bool) -> bool:
    ok = torch.isfinite(total.detach()).to(torch.float32).reshape(1)
    if distributed:
        dist.all_reduce(ok, op=dist.ReduceOp.MIN)
    return bool(ok.item() > 0)


def train_step(objective: nn.Module, optimizer: torch.optim.Optimizer,
               batch: Mapping[str, Tensor], lr: float | None, distributed: bool = False
               ) -> StepResult:
    """One optimizer step: loss, backward, Adam update at learning rate ``lr``.

    ``objective(batch) -> (total, terms)`` is a :class:`StageObjective`, possibly wrapped in
    DistributedDataParallel (then ``distributed=True``: the finiteness check is agreed by every
    process, so that all skip together). A non-finite loss skips the backward pass and the
    update; a non-finite gradient skips the update.
    """
    if lr is not None:        # None: each parameter group keeps its own rate
        for group in optimizer.param_groups:
            group["lr"] = lr
    optimizer.zero_grad(set_to_none=True)
    total, terms = objective(batch)
    values = {k: float(v.detach()) if isinstance(v, Tensor) else float(v)
              for k, v in terms.items()}
    if not _all_finite(total, distributed):
        return StepResult(values, skipped=True)
    total.backward()
    # A finite loss can still give a non-finite gradient (a bf16 overflow in the backward
    # pass): an Adam step would then write Inf/NaN into the weights silently. Skip it too.
    grads = [p.grad for g in optimizer.param_groups for p in g["params"] if p.grad is not None]
    grad_ok = (torch.stack([torch.isfinite(x).all() for x in grads]).all() if grads
               else torch.tensor(True))
    if not _all_finite(torch.where(grad_ok, 0.0, float("nan")), distributed):
        optimizer.zero_grad(set_to_none=True)
        return StepResult(values, skipped=True)
    optimizer.step()
    return StepResult(values, skipped=False)


def stream_items(n: int, seed: int, stage: int, start: int, count: int
                 ) -> list[tuple[int, int]]:
    """Items ``start .. start + count - 1`` of the endless training stream: ``(index, epoch)``
    pairs, epoch ``e`` being the permutation of ``range(n)`` seeded by ``(seed, stage, e)``."""
    if n < 1 or start < 0 or count < 0:
        raise ValueError(f"stream_items: n >= 1, start >= 0, count >= 0 needed, got {n}, "
                         f"{start}, {count}")
    out: list[tuple[int, int]] = []
    perms: dict[int, np.ndarray] = {}
    for pos in range(start, start + count):
        epoch = pos // n
        if epoch not in perms:
            perms[epoch] = np.random.default_rng((seed, stage, epoch)).permutation(n)
        out.append((int(perms[epoch][pos % n]), epoch))
    return out


def load_batch(dataset: RawPairs, items: Sequence[tuple[int, int]],
               device: torch.device, channels_last: bool = False) -> dict[str, Tensor]:
    """Stack the dataset items ``(index, epoch)`` (each with the augmentation of its epoch) into
    a batch on ``device``: ``L1, R1, L2, R2`` ``(B, 3, H, W)`` (in the channels-last memory
    format when ``channels_last``), ``K`` ``(B, 3, 3)``, ``baseline`` ``(B,)``."""
    samples = []
    for index, epoch in items:
        dataset.set_epoch(epoch)
        samples.append(dataset[index])
    keys = ("L1", "R1", "L2", "R2", "K", "baseline")
    batch = {k: torch.stack([s[k] for s in samples]).to(device) for k in keys}
    if channels_last:
        for k in ("L1", "R1", "L2", "R2"):
            batch[k] = batch[k].contiguous(memory_format=torch.channels_last)
    return batch


def stage_dataset(data: PathLike, stage: int, config: TrainConfig, size: tuple[int, int]
                  ) -> RawPairs:
    """The training set of ``stage`` at ``size = (W, H)``: the folder ``data`` read by
    :func:`~udf_lib.data.datasets.training_pairs` with the config's split, camera and
    augmentations (the swaps, the time-order swap where the stage has it, the photometric
    option, standing cameras)."""
    return training_pairs(data, config.data.split, size, augment=config.data.augment,
                          seed=config.runtime.seed,
                          time_swap=stage in config.data.time_swap_stages,
                          photometric=config.options.photometric_augment,
                          standing=config.data.standing, **config.data.camera())


class StageBatches:
    """The training data of stage ``stage``: one dataset of the folder ``data`` per curriculum
    size (kept, with its cache of decoded frames), and this process's share of each batch of
    the seeded stream (every ``world_size``-th item from its ``rank``)."""

    def __init__(self, data: PathLike, stage: int, config: TrainConfig, env: Distributed
                 ) -> None:
        self.data, self.stage, self.config, self.env = data, stage, config, env
        self.datasets: dict[tuple[int, int], RawPairs] = {}

    def batch(self, phase: Phase, position: int) -> tuple[RawPairs, dict[str, Tensor]]:
        """The dataset of ``phase``'s size, and this process's items of the
        ``phase.batch_size`` items of the stream from ``position`` on, as a batch on its
        device (:func:`load_batch`: ``L1, R1, L2, R2`` ``(B / world_size, 3, H, W)``, ...)."""
        config, env = self.config, self.env
        if phase.batch_size % env.world_size:
            raise ValueError(f"batch size {phase.batch_size} of stage {self.stage} is not "
                             f"divisible by the {env.world_size} processes")
        size = (phase.width, phase.height)
        if size not in self.datasets:
            self.datasets[size] = stage_dataset(self.data, self.stage, config, size)
        dataset = self.datasets[size]
        items = stream_items(len(dataset), config.runtime.seed, self.stage, position,
                             phase.batch_size)
        return dataset, load_batch(dataset, items[env.rank::env.world_size], env.device,
                                   config.runtime.channels_last)


def rng_state() -> dict[str, Any]:
    """The torch (CPU and CUDA), numpy and Python RNG states as tensors and plain values."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": str(kind), "keys": torch.from_numpy(keys.astype(np.int64)),
                  "pos": int(pos), "has_gauss": int(has_gauss), "gauss": float(gauss)},
        "python": {"version": int(version), "state": torch.tensor(internal, dtype=torch.int64),
                   "gauss_next": gauss_next},
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Mapping[str, Any]) -> None:
    """Restore what :func:`rng_state` captured."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"],
                         n["has_gauss"], n["gauss"]))
    p = state["python"]
    random.setstate((p["version"], tuple(int(x) for x in p["state"].tolist()), p["gauss_next"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
