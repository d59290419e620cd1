"""One training stage from a run folder (:func:`run_stage`), and the stages in sequence
(:func:`run_all`); see :mod:`udf_lib.train` for what a run folder holds.
"""
from __future__ import annotations

import json
import os
import time
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence, Union

import torch
from torch import nn
from tqdm.auto import tqdm

from .. import budget
from ..checkpoints import (CheckpointError, Networks, build_networks, load_checkpoint,
                           networks_from_checkpoint, save_checkpoint)
from ..data.datasets import Kitti2015Eval, RawPairs, training_pairs
from ..fileio import atomic_write_bytes
from ..models.pwc_disp import init_from_flow
from ..folders import remove_stale_temps
from ..train_config import STAGES, VAL_METRICS, StageConfig, TrainConfig, config_to_dict
from .distributed import Distributed, _barrier, _broadcast_flag, init_distributed
from .objective import StageObjective, set_trainable, trainable_networks
from .planning import plan_stage
from .records import _checkpoint, _CsvLog, _tensorboard
from .step import load_batch, make_optimizer, set_rng_state, stream_items, train_step
from .validation import (DIAGNOSED_STAGES, _write_png, diagnosis_line, validate,
                         validation_picture, zero_flow_metrics)

__all__ = ["NonFiniteLossError", "StageResult", "run_stage", "run_all"]

PathLike = Union[str, os.PathLike]

#: A planned run compares its last :data:`REPLAN_WINDOW` steps with the plan's step times, every
#: :data:`REPLAN_EVERY` steps, and re-plans when they ran slower or faster (:func:`_replanned`).
REPLAN_WINDOW = 50
REPLAN_EVERY = 25


class NonFiniteLossError(RuntimeError):
    """Training stopped after too many consecutive non-finite losses."""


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


def _replanned(sched: StageConfig, step: int, plan: budget.StagePlan,
               recent: deque, seconds_left: float
               ) -> tuple[StageConfig, budget.Replan] | None:
    """The rest of ``sched`` rescaled when the last :data:`REPLAN_WINDOW` steps (``recent``:
    ``(seconds taken, seconds planned)`` each) ran so much slower than ``plan`` measured that
    the rest would not fit the ``seconds_left``, or so much faster that it would leave much of
    them unused (:func:`udf_lib.budget.replan_factor`; never beyond the recipe's steps); None
    when it fits, or when it is not yet time to look (after the warm-up and a full window,
    every :data:`REPLAN_EVERY` steps).

    The seconds taken are the optimizer step's alone, without loading the batch: the plan
    measured the loading with every frame already decoded, and the first epoch of each phase
    decodes its frames, which would otherwise read as a slower host."""
    if (step % REPLAN_EVERY or step < sched.warmup_steps or len(recent) < REPLAN_WINDOW
            or step >= sched.steps - REPLAN_EVERY):
        return None
    slowdown = sum(taken for taken, _ in recent) / max(sum(p for _, p in recent), 1e-9)
    factor = budget.replan_factor(sched, step, plan.step_seconds, plan.validation_s, slowdown,
                                  seconds_left, plan.scheduled_steps)
    if budget.REPLAN_BELOW <= factor <= budget.REPLAN_ABOVE:
        return None
    new = sched.rest_scaled(step, factor)
    if new.steps == sched.steps:
        return None
    return new, budget.Replan(step=step, slowdown=round(slowdown, 4),
                              seconds_left=round(seconds_left, 2), factor=round(factor, 4),
                              steps_before=sched.steps, steps_after=new.steps)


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
        elif stage == 2 and config.disp_pyramid_init == "flow_net":
            init_from_flow(nets.disp, nets.flow)
        return nets, None, config, names
    return nets, None, config, ()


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
            scaled schedule is the run's config (a resume keeps it). While it runs, every
            :data:`REPLAN_EVERY` steps it compares its recent steps with the plan's times; where
            the host's speed has changed so that the rest would overrun the budget or leave
            much of it unused, the rest of the schedule is rescaled
            (:meth:`StageConfig.rest_scaled`, at most to the recipe's steps), so the curriculum
            and the cool-down still end inside the budget. Each change is logged and kept in
            ``replans.json``.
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
    stage_plan: budget.StagePlan | None = None
    if plan and seconds is not None and ckpt is None and not env.enabled:
        at_start = bool(config.stage(stage).val_every) and val is not None and \
            set(trainable_networks(stage)) <= set(restored)
        config, stage_plan = plan_stage(nets, stage, config, data, val, dev, seconds, at_start)
        if env.is_main:
            (folder / "replans.json").unlink(missing_ok=True)   # of an earlier plan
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
    recent: deque = deque(maxlen=REPLAN_WINDOW)   # (seconds taken, planned) of the last steps
    replans: list[dict[str, Any]] = []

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
            if stage_plan is not None:
                recent.append((dt, stage_plan.step_seconds.get(budget.phase_key(phase), dt)))
                change = _replanned(sched, step, stage_plan, recent,
                                    seconds - (time.monotonic() - start))
                if change is not None:
                    # the checkpoints carry the rescaled schedule, so a resumed run keeps it;
                    # config.json keeps the plan (what a resume compares), replans.json the rest
                    sched, record = change
                    config = replace(config, **{f"stage{stage}": sched})
                    target = sched.steps if max_steps is None else min(sched.steps, max_steps)
                    bar.total = sched.steps
                    replans.append(record.to_dict())
                    if main:
                        atomic_write_bytes(folder / "replans.json",
                                           json.dumps(replans, indent=1).encode())
                        bar.write(record.summary(stage))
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
