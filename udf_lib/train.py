"""The three training stages of the paper ("Training Details"), checkpoints, resume and DDP.

One training step reads as the paper's Figure 2 (:func:`compute_stage_loss`):

* **stage 1** (PWC-Flow): ``F12, F21 = PWC-Flow(L1, L2)`` in one bidirectional pass; ``O1`` from
  ``F21`` (no gradient); loss ``l_opt-ph + lambda_sm l_opt-sm``
  (:func:`~udf_lib.losses.stage1_loss`).
* **stage 2** (PWC-Disp, MotionNet; flow frozen): ``O1`` from the frozen flow network's ``F21``;
  disparities of ``(L1, R1)`` -> depth ``D1 = B fx / d``; pose ``T12``; loss ``lambda_st l_st +
  lambda_rig l_rig^1`` with ``M1 = 0`` (:func:`~udf_lib.losses.stage2_loss`).
* **stage 3** (everything): flows, both frames' depths, ``T12``; the rigid alignment module
  refines the pose at scale 0 (:func:`~udf_lib.alignment.refine_pose`, no gradient); loss
  :func:`~udf_lib.losses.stage3_loss` (motion mask, rigid, consistency terms inside).

Then Adam (``beta = (0.9, 0.999)``) takes a step on the stage's trainable networks
(:func:`train_step`). :func:`run_stage` runs one stage from a run folder ``RUN/stageN/``:

* ``last.pt`` (every ``checkpoint_every`` steps and at every stop) and ``best.pt`` (the best
  validation score so far; the next stage starts from it, as the paper chooses "the model with
  best validation accuracy"; a stage that starts from trained versions of all the networks it
  trains -- stage 3, or stage 1 with ``init`` -- validates them at step 0 too, so its
  ``best.pt`` is never worse than its start); both hold the networks, the optimizer, the step,
  the position in the data stream, the RNG states and the config as a plain dict, written
  atomically and read with ``torch.load(weights_only=True)`` (:func:`save_checkpoint`,
  :func:`load_checkpoint`);
* ``config.json`` (the recipe, :func:`~udf_lib.train_config.load_config` reads it back),
  ``log.csv`` (every loss term of every step), ``val.csv`` (every validation), ``val_NNNNNN.png``
  (flow, disparity and motion mask of a fixed validation pair), TensorBoard events when
  ``tensorboard`` is installed.

Data order: step ``k`` of a stage takes the next ``batch_size`` items of an endless stream whose
epoch ``e`` is a permutation of the dataset seeded by ``(seed, stage, e)``
(:func:`stream_items`); the position in the stream is saved, so a resumed run sees exactly the
batches the uninterrupted run would have seen. Under ``torchrun`` each of the ``N`` processes
takes every ``N``-th item of the global batch (the sharding of ``DistributedSampler``, which
cannot resume mid-epoch) and DistributedDataParallel averages the gradients; rank 0 alone
validates, logs and writes checkpoints.

A non-finite loss skips the step (no update, in every process), is counted and logged; after
``max_nonfinite`` consecutive ones the stage stops with :class:`NonFiniteLossError`.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, Union

import cv2
import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor, nn
from tqdm.auto import tqdm

from . import budget, losses
from .alignment import refine_pose
from .checkpoints import (CHECKPOINT_FORMAT, TRAINED, CheckpointError, Networks,
                          build_networks, find_checkpoint, load_checkpoint,
                          networks_from_checkpoint, save_checkpoint)
from .data.datasets import Kitti2015Eval, RawPairs, training_pairs
from .evaluate import ModelPredictor, ZeroPredictor, evaluate_kitti2015
from .evaluate.diagnostics import epe_vs_zero, flow_diagnostics
from .fileio import atomic_write_bytes
from .folders import remove_stale_temps
from .geometry import disparity_to_depth, pose_vec_to_mat
from .train_config import (STAGES, VAL_METRICS, StageConfig, TrainConfig,
                           config_to_dict)
from .viz import disparity_to_color, flow_to_color, mask_overlay, to_numpy_image
from .warp import backward_warp, occlusion_mask

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "NonFiniteLossError",
    "Networks",
    "build_networks",
    "trainable_networks",
    "set_trainable",
    "compute_stage_loss",
    "StageObjective",
    "make_optimizer",
    "StepResult",
    "train_step",
    "stream_items",
    "load_batch",
    "rng_state",
    "set_rng_state",
    "save_checkpoint",
    "load_checkpoint",
    "networks_from_checkpoint",
    "find_checkpoint",
    "validation_score",
    "validate",
    "StageResult",
    "run_stage",
    "run_all",
    "Distributed",
    "init_distributed",
    "shutdown_distributed",
]

PathLike = Union[str, os.PathLike]
class NonFiniteLossError(RuntimeError):
    """Training stopped after too many consecutive non-finite losses."""


# --------------------------------------------------------------------------------------------
# networks


def trainable_networks(stage: int) -> tuple[str, ...]:
    """Names of the networks stage ``stage`` trains: 1 ``flow``; 2 ``disp, pose``; 3 all."""
    if stage not in STAGES:
        raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
    return TRAINED[stage]


def set_trainable(nets: Networks, stage: int) -> list[nn.Parameter]:
    """Freeze every network that stage ``stage`` does not train; return the trainable
    parameters (flow, disp, pose order)."""
    names = trainable_networks(stage)
    params: list[nn.Parameter] = []
    for name in ("flow", "disp", "pose"):
        for p in getattr(nets, name).parameters():
            p.requires_grad_(name in names)
            if name in names:
                params.append(p)
    return params


# --------------------------------------------------------------------------------------------
# census photometric term (UnFlow; an option of the tutorial preset, not in the paper)


def _census_term(img1: Sequence[Tensor], img2: Sequence[Tensor], flows: Sequence[Tensor],
                 visible: Sequence[Tensor]) -> Tensor:
    """Sum over the scales of :func:`~udf_lib.losses.census_loss`; scales smaller than the
    census window (tiny test images) are left out."""
    total = torch.zeros((), device=img1[0].device)
    for a, b, f, v in zip(img1, img2, flows, visible):
        if min(a.shape[-2:]) > 2 * losses.CENSUS_RADIUS:
            total = total + losses.census_loss(a, backward_warp(b, f)[0], v)
    return total


# --------------------------------------------------------------------------------------------
# one training step


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` runs bfloat16 matrix products in hardware: CUDA with bf16 support, or
    a CPU with AVX512-BF16 or AMX tiles. Elsewhere bf16 autocast is emulated and slower than
    float32, so :attr:`TrainConfig.bf16_stages <udf_lib.train_config.TrainConfig>` leaves
    such devices in float32 (``--bf16`` still forces it)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        return any(getattr(torch.cpu, name, lambda: False)()
                   for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"))
    return False


def _autocast(device: torch.device, enabled: bool):
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=enabled)


def _as_float(xs: Sequence[Tensor]) -> list[Tensor]:
    return [x.float() for x in xs]


def _depth_gate(config: TrainConfig, left1: Tensor, left2: Tensor, depth1: Tensor, T12: Tensor,
                K: Tensor, flow12: Sequence[Tensor] | None, visible1: Tensor) -> Tensor:
    """``(B,)`` bool: the samples whose rigid terms may move the depth (``config.rigid_depth_gate``,
    finest scale, no gradient)."""
    if config.rigid_depth_gate == "pose_rivals_flow":
        return losses.pose_rivals_flow(left1, left2, depth1.detach(), T12.detach(), K,
                                       flow12[0].detach().float(), visible1)
    return losses.pose_beats_identity(left1, left2, depth1.detach(), T12.detach(), K, visible1)


def compute_stage_loss(nets: Networks, batch: Mapping[str, Tensor], stage: int,
                       config: TrainConfig) -> tuple[Tensor, dict[str, Tensor]]:
    """The loss of one training step of stage 1, 2 or 3 (see the module docstring).

    The networks run under bfloat16 autocast when ``config.uses_bf16(stage,
    native_bf16(device))``; their outputs are cast to float32 and the losses computed in float32.

    Args:
        nets: the three networks (a frozen network is run under ``no_grad``).
        batch: ``L1, R1, L2, R2`` ``(B, 3, H, W)`` on the networks' device, ``K`` ``(B, 3, 3)``
            at ``H x W``, ``baseline`` ``(B,)`` metres; ``H, W`` divisible by 8.
        stage: 1, 2 or 3.
        config: loss weights (``config.loss``) and the flow options of the preset.

    Returns:
        ``(total, terms)``: the scalar loss and every unweighted term of
        :func:`~udf_lib.losses.stage1_loss` etc. (plus ``census``, ``opt_ph_bw``, ``opt_sm_bw``
        where enabled; ``census`` is :func:`~udf_lib.losses.census_loss` of the flow's
        reconstructions, summed over scales).
    """
    if stage not in STAGES:
        raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
    L1, R1, L2, R2 = (batch[k] for k in ("L1", "R1", "L2", "R2"))
    device = L1.device
    cfg = config.loss
    p1, p2 = losses.image_pyramid(L1), losses.image_pyramid(L2)
    bf16 = config.uses_bf16(stage, native_bf16(device))
    with _autocast(device, bf16):
        if stage == 2:
            with torch.no_grad():
                if config.rigid_depth_gate == "pose_rivals_flow":
                    f12, f21 = nets.flow.bidirectional(L1, L2)
                else:
                    f12, f21 = None, nets.flow(L2, L1)
        else:
            f12, f21 = nets.flow.bidirectional(L1, L2)
    f21 = _as_float(f21)
    visible = [occlusion_mask(f.detach()) for f in f21]
    if stage == 1:
        f12 = _as_float(f12)
        total, terms = losses.stage1_loss(p1, p2, f12, visible, cfg)
        if config.flow_both_directions:
            visible2 = [occlusion_mask(f.detach()) for f in f12]
            back, back_terms = losses.stage1_loss(p2, p1, f21, visible2, cfg)
            total = total + back
            terms.update(opt_ph_bw=back_terms["opt_ph"], opt_sm_bw=back_terms["opt_sm"])
        if config.census_weight:
            terms["census"] = _census_term(p1, p2, f12, visible)
            if config.flow_both_directions:
                terms["census"] = terms["census"] + _census_term(p2, p1, f21, visible2)
            total = total + config.census_weight * terms["census"]
        terms["total"] = total
        return total, terms
    K = losses.intrinsics_pyramid(batch["K"].float())
    baseline = batch["baseline"].float()
    with _autocast(device, bf16):
        disp1 = nets.disp(L1, R1)
        pose = nets.pose(L1, L2)
    disp1 = _as_float(disp1)
    T12 = pose_vec_to_mat(pose.float())
    depth1 = losses.depth_pyramid(disp1, K, baseline)
    pr1 = losses.image_pyramid(R1)
    if stage == 2:
        if config.rigid_depth_gate == "none":
            return losses.stage2_loss(p1, pr1, p2, disp1, depth1, K, T12, visible, cfg)
        gate = _depth_gate(config, p1[0], p2[0], depth1[0], T12, K[0], f12, visible[0])
        total, terms = losses.stage2_loss(p1, pr1, p2, disp1, losses.gate_gradient(depth1, gate),
                                          K, T12, visible, cfg)
        terms["depth_gate"] = gate.float().mean()
        return total, terms
    f12 = _as_float(f12)
    with torch.no_grad(), _autocast(device, bf16):
        disp2 = nets.disp.left_disparity(L2, R2)[0].float()   # no right decoder needed
    depth2 = disparity_to_depth(disp2, K[0][:, 0, 0], baseline)
    T_refined, _ = refine_pose(depth1[0], depth2, T12, K[0], f12[0], visible[0],
                               selection=config.align_selection)
    gate = None
    if config.rigid_depth_gate != "none":
        gate = _depth_gate(config, p1[0], p2[0], depth1[0], T_refined, K[0], f12, visible[0])
        depth1 = losses.gate_gradient(depth1, gate)
    total, terms = losses.stage3_loss(p1, pr1, p2, f12, disp1, depth1, K, T12, T_refined,
                                      visible, cfg)
    if gate is not None:
        terms["depth_gate"] = gate.float().mean()
    if config.census_weight:
        terms["census"] = _census_term(p1, p2, f12, visible)
        total = total + config.census_weight * terms["census"]
        terms["total"] = total
    return total, terms


class StageObjective(nn.Module):
    """``forward(batch) -> (total, terms)`` = :func:`compute_stage_loss` of ``nets``: the module
    that DistributedDataParallel wraps (its forward must be the whole step's forward)."""

    def __init__(self, nets: Networks, stage: int, config: TrainConfig) -> None:
        super().__init__()
        self.nets, self.stage, self.config = nets, stage, config

    def forward(self, batch: Mapping[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        return compute_stage_loss(self.nets, batch, self.stage, self.config)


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
               batch: Mapping[str, Tensor], lr: float, distributed: bool = False) -> StepResult:
    """One optimizer step: loss, backward, Adam update at learning rate ``lr``.

    ``objective(batch) -> (total, terms)`` is a :class:`StageObjective`, possibly wrapped in
    DistributedDataParallel (then ``distributed=True``: the finiteness check is agreed by every
    process, so that all skip together). A non-finite loss skips the backward pass and the
    update; a non-finite gradient skips the update.
    """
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
    grad_ok = torch.stack([torch.isfinite(x).all() for x in grads]).all() if grads else torch.tensor(True)
    if not _all_finite(torch.where(grad_ok, 0.0, float("nan")), distributed):
        optimizer.zero_grad(set_to_none=True)
        return StepResult(values, skipped=True)
    optimizer.step()
    return StepResult(values, skipped=False)


# --------------------------------------------------------------------------------------------
# data order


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


# --------------------------------------------------------------------------------------------
# RNG states and checkpoints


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


def _checkpoint(nets: Networks, optimizer: torch.optim.Optimizer, config: TrainConfig,
                stage: int, step: int, position: int, best: dict[str, Any],
                nonfinite: int, elapsed: float, finished: bool) -> dict[str, Any]:
    return {
        "format": CHECKPOINT_FORMAT,
        "stage": stage,
        "step": step,
        "position": position,
        "finished": finished,
        "trained": sorted({n for s in range(1, stage + 1) for n in TRAINED[s]}),
        "models": {n: getattr(nets, n).state_dict() for n in ("flow", "disp", "pose")},
        "optimizer": optimizer.state_dict(),
        "rng": rng_state(),
        "config": config_to_dict(config),
        "best": dict(best),
        "nonfinite": nonfinite,
        "elapsed_s": elapsed,
    }


# --------------------------------------------------------------------------------------------
# validation


def validation_score(stage: int, metrics: Mapping[str, float]) -> float:
    """The stage's validation score (lower is better): the sum of :data:`VAL_METRICS`; infinite
    when that sum is not a number (a diverged network must never become ``best.pt``)."""
    score = float(sum(metrics[k] for k in VAL_METRICS[stage]))
    return score if math.isfinite(score) else math.inf


def _predictor(nets: Networks, stage: int, config: TrainConfig,
               device: torch.device) -> ModelPredictor:
    if stage == 1:
        return ModelPredictor(flow_net=nets.flow, size=config.size, device=device,
                              delta=config.loss.delta, name=f"stage {stage}")
    return ModelPredictor(nets.flow, nets.disp, nets.pose, align=stage == 3,
                          delta=config.loss.delta, selection=config.align_selection,
                          size=config.size, device=device, name=f"stage {stage}")


#: Stages whose validation adds the learning diagnostics (the stages that train the flow).
DIAGNOSED_STAGES = (1, 3)


def zero_flow_metrics(val_root: PathLike, config: TrainConfig) -> dict[str, float]:
    """The metrics of zero flow (and zero disparity) on ``val_root`` at ``config.size``: the
    reference of :func:`validate`'s ``flow.epe_noc_vs_zero``."""
    return evaluate_kitti2015(ZeroPredictor(), val_root, size=config.size, progress=False)


def validate(nets: Networks, stage: int, config: TrainConfig, val_root: PathLike,
             device: torch.device, zero: Mapping[str, float] | None = None
             ) -> dict[str, float]:
    """Every KITTI 2015 metric of the stage's networks on ``val_root`` at ``config.size``
    (:func:`~udf_lib.evaluate.evaluate_kitti2015`), plus ``score``
    (:func:`validation_score`). The networks are back in training mode afterwards.

    In the stages that train the flow (:data:`DIAGNOSED_STAGES`) also the learning diagnostics
    of :mod:`udf_lib.evaluate.diagnostics`: ``flow.mag_pred``, ``flow.mag_true``,
    ``flow.grad_fraction`` and, given ``zero`` (:func:`zero_flow_metrics`),
    ``flow.epe_noc_vs_zero``."""
    predictor = _predictor(nets, stage, config, device)
    metrics = evaluate_kitti2015(predictor, val_root, size=config.size, progress=False)
    if stage in DIAGNOSED_STAGES:
        metrics.update(flow_diagnostics(predictor, val_root, config.size))
        if zero is not None:
            metrics["flow.epe_noc_vs_zero"] = epe_vs_zero(metrics, zero)
    nets.train()
    metrics["score"] = validation_score(stage, metrics)
    return metrics


def diagnosis_line(metrics: Mapping[str, float]) -> str:
    """The diagnostics of :func:`validate` in words (empty when there are none)."""
    parts = []
    if "flow.epe_noc_vs_zero" in metrics:
        parts.append(f"EPE-noc {metrics['flow.epe_noc_vs_zero']:.2f} of zero flow's")
    if "flow.mag_pred" in metrics:
        parts.append(f"|F| predicted {metrics['flow.mag_pred']:.2f} px vs true "
                     f"{metrics['flow.mag_true']:.2f} px")
    if "flow.grad_fraction" in metrics:
        parts.append(f"photometric gradient on {100 * metrics['flow.grad_fraction']:.0f}% of "
                     f"pixels")
    return "; ".join(parts)


def _grey(h: int, w: int) -> np.ndarray:
    return np.full((h, w, 3), 128, np.uint8)


def validation_picture(nets: Networks, stage: int, config: TrainConfig,
                       sample: Mapping[str, Any], device: torch.device) -> np.ndarray:
    """A 2 x 2 uint8 RGB picture of validation pair ``sample`` (a collated
    :class:`Kitti2015Eval` batch of one): ``L1``, the flow, the left disparity and the motion
    mask over ``L1`` (grey where the stage predicts no such thing yet)."""
    rows = _predictor(nets, stage, config, device).predict(sample)
    nets.train()
    main = rows[""]
    image = to_numpy_image(sample["L1"][0])
    h, w = image.shape[:2]
    flow = flow_to_color(main.flow[0].cpu()) if main.flow is not None else _grey(h, w)
    disp = disparity_to_color(main.disp[0, 0].cpu()) if main.disp is not None else _grey(h, w)
    mask = (mask_overlay(image, main.mask[0, 0].cpu(), (255, 0, 0))
            if main.mask is not None else _grey(h, w))
    return np.concatenate([np.concatenate([image, flow], 1), np.concatenate([disp, mask], 1)], 0)


def _write_png(path: Path, rgb: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError(f"{path}: PNG encoding failed")
    atomic_write_bytes(path, data.tobytes())


# --------------------------------------------------------------------------------------------
# logs


class _CsvLog:
    """A CSV file with one row per call; the header comes from the first row's keys. Opening an
    existing log keeps only the rows with ``step <= keep_until`` (rewritten atomically), so a
    resumed run continues the curve without duplicate steps."""

    def __init__(self, path: Path, keep_until: int) -> None:
        self.path = path
        self.fields: list[str] | None = None
        if path.exists():
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                self.fields = reader.fieldnames and list(reader.fieldnames)
                rows = [r for r in reader if int(r["step"]) <= keep_until]
            buf = io.StringIO()
            if self.fields:
                writer = csv.DictWriter(buf, self.fields)
                writer.writeheader()
                writer.writerows(rows)
            atomic_write_bytes(path, buf.getvalue().encode())
        self._file = open(path, "a", newline="")

    def write(self, row: Mapping[str, Any]) -> None:
        if self.fields is None:
            self.fields = list(row)
            csv.DictWriter(self._file, self.fields).writeheader()
        csv.DictWriter(self._file, self.fields, extrasaction="ignore").writerow(
            {k: row.get(k, "") for k in self.fields})
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _tensorboard(folder: Path) -> Any:
    """A ``SummaryWriter`` when ``tensorboard`` is installed, else None."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(folder / "tensorboard"))


# --------------------------------------------------------------------------------------------
# distributed


@dataclass(frozen=True)
class Distributed:
    """This process's place in a ``torchrun`` job (``world_size = 1``: not distributed)."""

    rank: int = 0
    world_size: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str | torch.device | None = None) -> Distributed:
    """Join the process group when started by ``torchrun`` (``WORLD_SIZE > 1`` in the
    environment): ``nccl`` on CUDA (one GPU per ``LOCAL_RANK``), ``gloo`` on CPU. Without
    torchrun: one process on ``device`` (default CUDA when available)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(device)
    if world <= 1:
        return Distributed(0, 1, device)
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if device.type == "cuda":
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Distributed(rank, world, device)


def shutdown_distributed() -> None:
    """Leave the process group, if this process joined one."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def _broadcast_flag(flag: bool, env: Distributed) -> bool:
    if not env.enabled:
        return flag
    t = torch.tensor([1.0 if flag else 0.0])
    dist.broadcast(t, 0)
    return bool(t.item() > 0)


def _barrier(env: Distributed) -> None:
    if env.enabled:
        dist.barrier()


# --------------------------------------------------------------------------------------------
# one stage


@dataclass
class StageResult:
    """What :func:`run_stage` did: the stage, its folder, the step reached, whether the schedule
    finished, the best validation (``{}`` without validation), the networks as they are at the
    end (this process's copy), the last logged terms, skipped steps, and the training seconds of
    this call."""

    stage: int
    folder: Path
    step: int
    finished: bool
    best: dict[str, Any]
    networks: Networks | None = None
    last_terms: dict[str, float] = field(default_factory=dict)
    nonfinite: int = 0
    seconds: float = 0.0

    @property
    def best_checkpoint(self) -> Path:
        """``best.pt`` when a validation wrote one, else ``last.pt``: where the next stage
        starts."""
        best = self.folder / "best.pt"
        return best if best.exists() else self.folder / "last.pt"


def _stage_state(stage: int, config: TrainConfig, out: Path, init: PathLike | None,
                 resume: bool
                 ) -> tuple[Networks, dict[str, Any] | None, TrainConfig, tuple[str, ...]]:
    """Networks (and the checkpoint to resume from) at the start of a stage, and the names of
    the networks restored from the ``init`` checkpoint."""
    last = out / f"stage{stage}" / "last.pt"
    if resume and last.exists():
        ckpt = load_checkpoint(last)
        if ckpt.get("exported") or "optimizer" not in ckpt:
            raise CheckpointError(f"{last}: an exported checkpoint (udf export: no optimizer, "
                                  f"RNG state or data position) cannot be resumed; resume from "
                                  f"the training checkpoint, or start this stage afresh from it "
                                  f"(--init {last}, another --out)")
        nets, config = networks_from_checkpoint(ckpt)
        return nets, ckpt, config, ()
    nets = build_networks(config, seed=config.seed + stage)
    if stage > 1 or init is not None:
        if init is None:
            init = out / f"stage{stage - 1}" / "best.pt"
            if not init.exists():
                init = out / f"stage{stage - 1}" / "last.pt"
        if not Path(init).is_file():
            raise CheckpointError(f"{init}: stage {stage} starts from a stage-{max(stage - 1, 1)} "
                                  f"checkpoint; train stage {max(stage - 1, 1)} first or pass "
                                  f"init (udf train --init)")
        prev = load_checkpoint(init)
        # Stage 2 restores only the flow network (disparity and pose start from scratch, as the
        # original); stage 3 restores all three networks but not the optimizer. Stage 1 with an
        # init continues training a flow network with a fresh optimizer (ablations).
        names = ("flow",) if stage < 3 else ("flow", "disp", "pose")
        absent = [n for n in names if not prev["models"][n]]   # an export keeps the trained
        if absent:
            raise CheckpointError(
                f"{init}: holds no {' or '.join(absent)} network (an export of a "
                f"stage-{prev['stage']} checkpoint, trained: {', '.join(prev['trained'])}); "
                f"stage {stage} starts from a stage-{stage - 1} checkpoint: train stage "
                f"{stage - 1} first or pass its best.pt as --init")
        for name in names:
            try:
                getattr(nets, name).load_state_dict(prev["models"][name])
            except RuntimeError as e:
                raise CheckpointError(f"{init}: its {name} network does not fit the config "
                                      f"{config.name!r} ({str(e).splitlines()[0]})") from None
        if stage == 2 and config.disp_pyramid_init == "flow":
            nets.disp.pyramid.load_state_dict(nets.flow.pyramid.state_dict())
        return nets, None, config, names
    return nets, None, config, ()


def measure_stage(nets: Networks, stage: int, config: TrainConfig, data: PathLike,
                  val: PathLike | None, device: torch.device, steps: int = 3
                  ) -> tuple[dict[str, float], float]:
    """The machine's seconds per step of each curriculum phase of ``stage`` (batch loading from
    the dataset's image cache included, as after the first epoch; the median of ``steps`` steps
    after one warm-up step) and of one validation
    (0 without ``val``), measured on a copy of ``nets`` with its own optimizer: the networks,
    the data order and the random state of the run are left as they were."""
    import copy

    state = rng_state()
    trial = copy.deepcopy(nets).to(device).train()
    if config.channels_last:
        trial.to(memory_format=torch.channels_last)
    try:
        params = set_trainable(trial, stage)
        optimizer = make_optimizer(params, config.stage(stage).lr)
        objective = StageObjective(trial, stage, config)
        times: dict[str, float] = {}
        for phase, n in budget.phase_steps(config.stage(stage)):
            key = budget.phase_key(phase)
            if not n or key in times:
                continue
            dataset = training_pairs(data, config.split, (phase.width, phase.height),
                                     augment=config.augment, seed=config.seed,
                                     time_swap=stage in config.time_swap_stages,
                                     photometric=config.photometric_augment)
            items = stream_items(len(dataset), config.seed + 1, stage, 0,
                                 phase.batch_size * (steps + 1))
            seconds = []
            for k in range(steps + 1):
                chosen = items[k * phase.batch_size:(k + 1) * phase.batch_size]
                load_batch(dataset, chosen, device)   # decoded once: the steady state, where
                t0 = time.monotonic()                 # the dataset's cache holds every frame
                batch = load_batch(dataset, chosen, device, config.channels_last)
                train_step(objective, optimizer, batch, config.stage(stage).lr_at(0))
                seconds.append(time.monotonic() - t0)
            times[key] = float(np.median(seconds[1:]))
        validation = 0.0
        if val is not None:
            t0 = time.monotonic()
            validate(trial, stage, config, val, device)
            validation = time.monotonic() - t0
    finally:
        set_rng_state(state)
    return times, validation


def plan_stage(nets: Networks, stage: int, config: TrainConfig, data: PathLike,
               val: PathLike | None, device: torch.device, seconds: float,
               at_start: bool = False) -> tuple[TrainConfig, budget.StagePlan]:
    """``config`` with stage ``stage``'s schedule scaled to fit ``seconds`` on this machine
    (:mod:`udf_lib.budget`; the measurement's own time counts against the budget), and the
    plan."""
    t0 = time.monotonic()
    times, validation = measure_stage(nets, stage, config, data, val, device)
    spent = time.monotonic() - t0
    sched = config.stage(stage)
    left = max(seconds - spent, 1e-3)
    val_s = validation if val is not None else 0.0
    factor = budget.plan_factor(sched, left, times, val_s, at_start)

    def scaled(f: float) -> TrainConfig:
        factors = [1.0, 1.0, 1.0]
        factors[stage - 1] = f
        return config.scaled_schedule(tuple(factors)) if f < 1 else config

    planned = scaled(factor)
    # the step counts are rounded (and the validation interval with them): shrink a little
    # more until the rounded schedule's prediction fits too
    while (factor > 1 / sched.steps and budget.predicted_seconds(
            planned.stage(stage), times, val_s, at_start) > budget.MARGIN * left):
        factor = max(factor * 0.97, 1 / sched.steps)
        planned = scaled(factor)
    new = planned.stage(stage)
    plan = budget.StagePlan(
        stage=stage, budget_s=float(seconds), factor=factor, scheduled_steps=sched.steps,
        planned_steps=new.steps, step_seconds=times, validation_s=validation,
        validations=budget.validations(new, at_start) if val is not None else 0,
        predicted_s=spent + budget.predicted_seconds(new, times, val_s, at_start),
        measure_s=spent)
    return planned, plan


def run_stage(stage: int, config: TrainConfig, data: PathLike, val: PathLike | None,
              out: PathLike, *, init: PathLike | None = None, resume: bool = False,
              device: str | torch.device | None = None, max_steps: int | None = None,
              seconds: float | None = None, progress: bool = True,
              env: Distributed | None = None, plan: bool = False,
              log: Callable[[str], None] = print) -> StageResult:
    """Train stage ``stage`` into ``out/stageN/``.

    Args:
        stage: 1, 2 or 3.
        config: the recipe (on resume, the checkpoint's own config is used).
        data: training folder: KITTI raw layout (:class:`~udf_lib.data.datasets.RawPairs`;
            ``config.split`` ``"all"`` or ``"paper"``) or, with ``config.split == "odometry"``,
            the odometry layout (:class:`~udf_lib.data.datasets.OdometryPairs`, 00-08).
        val: KITTI-2015-layout validation folder, or None (no validation: ``best.pt`` is not
            written and the next stage starts from ``last.pt``).
        out: the run folder.
        init: checkpoint to start stages 2 and 3 from (default ``out/stage{N-1}/best.pt``, or
            its ``last.pt``); for stage 1 (default none) a checkpoint whose flow network this
            stage trains further, with a fresh optimizer.
        resume: continue from ``out/stageN/last.pt`` if it exists (a finished stage returns at
            once).
        device: default CUDA when available, else CPU (under torchrun: this rank's GPU).
        max_steps: stop (and save) once the stage's step counter reaches this.
        seconds: stop (and save) after this many seconds of training in this call.
        plan: with ``seconds``, a stage that starts afresh first measures this machine's step
            and validation times and scales its schedule to fit ``seconds``
            (:func:`plan_stage`, :mod:`udf_lib.budget`): the curriculum, the cool-down and the
            validations then all happen within the budget instead of the clock cutting the
            recipe short. The plan is written to ``out/stageN/plan.json`` and logged; the
            scaled schedule is the run's config (a resume keeps it).
        progress: show a tqdm bar (rank 0).
        env: the distributed context (default: :func:`init_distributed`).
        log: where messages go (rank 0).

    Raises:
        NonFiniteLossError: ``config.max_nonfinite`` consecutive non-finite losses (after
            saving ``last.pt``).
        CheckpointError: an unreadable checkpoint to resume or start from.
    """
    env = env or init_distributed(device)
    dev = env.device
    out = Path(out)
    folder = out / f"stage{stage}"
    if env.is_main:
        folder.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(folder)   # of saves a kill interrupted (before anything is written)
    _barrier(env)
    nets, ckpt, config, restored = _stage_state(stage, config, out, init, resume)
    clock = time.monotonic()
    if plan and seconds is not None and ckpt is None and not env.enabled:
        at_start = bool(config.stage(stage).val_every) and val is not None and \
            set(trainable_networks(stage)) <= set(restored)
        config, stage_plan = plan_stage(nets, stage, config, data, val, dev, seconds, at_start)
        if env.is_main:
            atomic_write_bytes(folder / "plan.json",
                               json.dumps(stage_plan.to_dict(), indent=1).encode())
            log(stage_plan.summary())
    sched: StageConfig = config.stage(stage)
    if env.is_main:
        atomic_write_bytes(folder / "config.json",
                      json.dumps(config_to_dict(config), indent=1).encode())
    nets.to(dev).train()
    if config.channels_last:
        nets.to(memory_format=torch.channels_last)
    params = set_trainable(nets, stage)
    optimizer = make_optimizer(params, sched.lr)
    step = position = nonfinite_total = 0
    elapsed = 0.0
    best: dict[str, Any] = {}
    if ckpt is not None:
        optimizer.load_state_dict(ckpt["optimizer"])
        set_rng_state(ckpt["rng"])
        step, position = int(ckpt["step"]), int(ckpt["position"])
        best, nonfinite_total = dict(ckpt["best"]), int(ckpt["nonfinite"])
        elapsed = float(ckpt["elapsed_s"])
        if ckpt["finished"]:
            return StageResult(stage, folder, step, True, best, nets, nonfinite=nonfinite_total)
    objective: nn.Module = StageObjective(nets, stage, config)
    if env.enabled:
        objective = nn.parallel.DistributedDataParallel(
            objective, device_ids=[dev.index] if dev.type == "cuda" else None)
    datasets: dict[tuple[int, int], RawPairs] = {}
    val_sample = (Kitti2015Eval.collate([Kitti2015Eval(val, config.size)[0]])
                  if val is not None and env.is_main else None)
    main = env.is_main
    train_log = _CsvLog(folder / "log.csv", step) if main else None
    val_log = _CsvLog(folder / "val.csv", step) if main and val is not None else None
    board = _tensorboard(folder) if main else None
    target = sched.steps if max_steps is None else min(sched.steps, max_steps)
    bar = tqdm(total=sched.steps, initial=step, desc=f"stage {stage}", unit="step",
               disable=not (progress and main), dynamic_ncols=True)
    start = clock   # the plan's measurement counts against the budget
    consecutive = 0
    last_terms: dict[str, float] = {}
    validated_at = -1
    zero: dict[str, float] | None = None

    def save(finished: bool) -> None:
        if main:
            save_checkpoint(folder / "last.pt",
                            _checkpoint(nets, optimizer, config, stage, step, position, best,
                                        nonfinite_total, elapsed, finished))

    def validate_now() -> None:
        nonlocal best, validated_at, zero
        if not main or val is None:
            return
        validated_at = step
        if zero is None and stage in DIAGNOSED_STAGES:
            zero = zero_flow_metrics(val, config)
        metrics = validate(nets, stage, config, val, dev, zero)
        val_log.write({"step": step, **metrics})
        if board is not None:
            for k, v in metrics.items():
                board.add_scalar(f"val/{k}", v, step)
        _write_png(folder / f"val_{step:06d}.png",
                   validation_picture(nets, stage, config, val_sample, dev))
        keys = ", ".join(f"{k} {metrics[k]:.4g}" for k in VAL_METRICS[stage])
        if not best or metrics["score"] < best["score"]:
            best = {"score": metrics["score"], "step": step,
                    **{k: metrics[k] for k in VAL_METRICS[stage]}}
            save_checkpoint(folder / "best.pt",
                            _checkpoint(nets, optimizer, config, stage, step, position, best,
                                        nonfinite_total, elapsed, False))
            keys += " (best)"
        diagnosis = diagnosis_line(metrics)
        bar.write(f"stage {stage} step {step}: validation {keys}"
                  + (f" ({diagnosis})" if diagnosis else ""))

    try:
        if step == 0 and sched.val_every and set(trainable_networks(stage)) <= set(restored):
            # every network the stage trains starts trained: the start is a candidate for
            # best.pt too, so the stage never hands on weights worse than it was given
            validate_now()
        while step < target:
            phase = sched.phase_at(step)
            if phase.batch_size % env.world_size:
                raise ValueError(f"batch size {phase.batch_size} of stage {stage} is not "
                                 f"divisible by the {env.world_size} processes")
            size = (phase.width, phase.height)
            if size not in datasets:
                datasets[size] = training_pairs(data, config.split, size, augment=config.augment,
                                                seed=config.seed,
                                                time_swap=stage in config.time_swap_stages,
                                                photometric=config.photometric_augment)
            dataset = datasets[size]
            items = stream_items(len(dataset), config.seed, stage, position, phase.batch_size)
            batch = load_batch(dataset, items[env.rank::env.world_size], dev,
                               config.channels_last)
            t0 = time.monotonic()
            result = train_step(objective, optimizer, batch, sched.lr_at(step), env.enabled)
            dt = time.monotonic() - t0
            step += 1
            position += phase.batch_size
            elapsed += dt
            last_terms = result.terms
            if result.skipped:
                nonfinite_total += 1
                consecutive += 1
                if main:
                    bar.write(f"stage {stage} step {step}: non-finite loss "
                              f"({result.terms.get('total')}), step skipped "
                              f"({consecutive} in a row, {nonfinite_total} in all)")
            else:
                consecutive = 0
            if main:
                row = {"step": step, "epoch": position // len(dataset), "samples": position,
                       "lr": sched.lr_at(step - 1), "width": phase.width,
                       "height": phase.height, "batch": phase.batch_size,
                       "step_s": round(dt, 4), "elapsed_s": round(elapsed, 2),
                       "skipped": int(result.skipped), **result.terms}
                train_log.write(row)
                if board is not None:
                    for k, v in result.terms.items():
                        board.add_scalar(f"train/{k}", v, step)
                bar.set_postfix(loss=f"{result.terms.get('total', float('nan')):.4f}",
                                px=f"{phase.width}x{phase.height}",
                                samples_s=f"{phase.batch_size / max(dt, 1e-9):.1f}")
                bar.update(1)
            if consecutive >= config.max_nonfinite:
                save(False)
                raise NonFiniteLossError(
                    f"stage {stage}: {consecutive} consecutive non-finite losses (last at step "
                    f"{step}); stopped and saved {folder / 'last.pt'}. Lower the learning rate "
                    f"(StageConfig.lr) or try without bf16")
            if sched.val_every and step % sched.val_every == 0:
                validate_now()
            if step % sched.checkpoint_every == 0:
                save(False)
            out_of_time = seconds is not None and time.monotonic() - start >= seconds
            if _broadcast_flag(out_of_time, env):
                break
        finished = step >= sched.steps
        if validated_at != step:
            validate_now()
        save(finished)
        if main:
            log(f"stage {stage}: step {step}/{sched.steps}"
                + (f", best {best}" if best else "") + f" -> {folder}")
    finally:
        bar.close()
        for handle in (train_log, val_log, board):
            if handle is not None:
                handle.close()
    _barrier(env)
    return StageResult(stage, folder, step, step >= sched.steps, best, nets, last_terms,
                       nonfinite_total, time.monotonic() - start)


def run_all(config: TrainConfig, data: PathLike, val: PathLike | None, out: PathLike,
            stages: Sequence[int] = STAGES, *, resume: bool = False,
            device: str | torch.device | None = None, max_steps: int | None = None,
            seconds: float | None = None, progress: bool = True, plan: bool = False,
            shares: Sequence[float] | None = None,
            log: Callable[[str], None] = print) -> list[StageResult]:
    """Stages ``stages`` in sequence, each starting from the previous one's best checkpoint.

    ``seconds`` is the budget of the whole call: each stage gets a share of what is left, in
    proportion to ``shares`` (one weight per stage of ``stages``; default: the config's
    ``stage_minutes`` where set, else the scheduled steps), so time a stage does not use passes
    to the next. Without ``seconds``, a config with ``stage_minutes`` gives each stage its own
    budget when ``plan`` is set. ``plan``: each stage plans its schedule to its budget
    (:func:`run_stage`).
    """
    env = init_distributed(device)
    if shares is None:
        shares = ([config.stage_minutes[s - 1] for s in stages] if config.stage_minutes
                  else [float(config.stage(s).steps) for s in stages])
    weights = [float(w) for w in shares]
    if len(weights) != len(stages) or min(weights) <= 0:
        raise ValueError(f"run_all: shares must be one positive weight per stage {tuple(stages)}"
                         f", got {shares!r}")
    results = []
    start = time.monotonic()
    for i, stage in enumerate(stages):
        budget_s = None
        if seconds is not None:
            left = seconds - (time.monotonic() - start)
            budget_s = max(0.0, left * weights[i] / sum(weights[i:]))
        elif plan and config.stage_minutes:
            budget_s = 60.0 * config.stage_minutes[stage - 1]
        results.append(run_stage(stage, config, data, val, out, resume=resume, device=device,
                                 max_steps=max_steps, seconds=budget_s, progress=progress,
                                 env=env, plan=plan and budget_s is not None and budget_s > 0,
                                 log=log))
    return results
