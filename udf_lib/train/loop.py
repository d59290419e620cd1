"""One training stage from a run folder (:func:`run_stage`), and the stages in sequence
(:func:`run_all`); see :mod:`udf_lib.train` for what a run folder holds.

:func:`run_stage` starts the stage (:mod:`~udf_lib.train.start`, :func:`plan_stage`) and then
loops over named parts, step by step: the *data* (:class:`~udf_lib.train.step.StageBatches`),
the *step* (:func:`_step`, counted in :class:`_Progress`), the *log*
(:class:`~udf_lib.train.records.StageLog`: ``log.csv``, TensorBoard, the progress bar), the
*re-plan* of a planned stage (:class:`_Replanner`), the *validation* (:class:`_Validation`:
``val.csv``, ``val_NNNNNN.png``, ``best.pt``) and the *save* (:func:`_save`: ``last.pt``).
:class:`_Stage` holds what the parts share: the networks, the optimizer and the config, whose
schedule of the stage a re-plan replaces.
"""
from __future__ import annotations

import json
import os
import time
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, Union

import torch
from torch import Tensor, nn

from .. import budget
from ..checkpoints import save_checkpoint
from ..data.datasets import Kitti2015Eval
from ..fileio import atomic_write_bytes, write_png
from ..folders import mark_complete, mark_incomplete
from ..models.networks import Networks
from ..train_config import (STAGES, VAL_METRICS, Phase, StageConfig, TrainConfig,
                            config_to_dict)
from .distributed import Distributed, barrier, broadcast_flag, init_distributed
from .objective import StageObjective, set_trainable, trainable_networks
from .planning import plan_stage
from .records import StageLog, checkpoint_dict
from .start import prepare_folder, stage_start
from .step import StageBatches, StepResult, make_optimizer, set_rng_state, train_step
from .validation import (DIAGNOSED_STAGES, diagnosis_line, validate, validation_picture,
                         zero_flow_metrics)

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


@dataclass
class _Stage:
    """What the parts of a stage's loop share: the stage, its folder, the networks and their
    optimizer, the config (a re-plan replaces its schedule of this stage: :meth:`reschedule`),
    this process's place in the job and the step to stop at (``max_steps``, or None)."""

    stage: int
    folder: Path
    nets: Networks
    optimizer: torch.optim.Optimizer
    config: TrainConfig
    env: Distributed
    max_steps: int | None

    @classmethod
    def begin(cls, stage: int, folder: Path, nets: Networks, config: TrainConfig,
              env: Distributed, max_steps: int | None) -> "_Stage":
        """Write ``config.json`` (rank 0), put the networks on this process's device in
        training mode and make the optimizer of the networks the stage trains."""
        if env.is_main:
            atomic_write_bytes(folder / "config.json",
                               json.dumps(config_to_dict(config), indent=1).encode())
        nets.to(env.device).train()
        if config.runtime.channels_last:
            nets.to(memory_format=torch.channels_last)
        params = set_trainable(nets, stage)
        optimizer = make_optimizer(params, config.stage(stage).lr)
        return cls(stage, folder, nets, optimizer, config, env, max_steps)

    @property
    def sched(self) -> StageConfig:
        """The stage's schedule (as planned, and re-planned)."""
        return self.config.stage(self.stage)

    @property
    def target(self) -> int:
        """The step this call stops at: the schedule's end, or ``max_steps`` before it."""
        steps = self.sched.steps
        return steps if self.max_steps is None else min(steps, self.max_steps)

    @property
    def main(self) -> bool:
        """Whether this process validates, logs and writes (rank 0)."""
        return self.env.is_main

    def reschedule(self, sched: StageConfig) -> None:
        """Replace the stage's schedule by ``sched`` (the checkpoints then carry it)."""
        schedule = replace(self.config.schedule, **{f"stage{self.stage}": sched})
        self.config = replace(self.config, schedule=schedule)


@dataclass
class _Progress:
    """Where a stage stands: the step, the items of the data stream consumed, the skipped
    (non-finite) steps in all and in a row, the training seconds, the best validation (``{}``
    before one), whether the schedule had finished, and the last step's terms."""

    step: int = 0
    position: int = 0
    nonfinite: int = 0
    elapsed: float = 0.0
    best: dict[str, Any] = field(default_factory=dict)
    finished: bool = False
    consecutive: int = 0
    last_terms: dict[str, float] = field(default_factory=dict)

    @classmethod
    def resumed(cls, ckpt: Mapping[str, Any] | None,
                optimizer: torch.optim.Optimizer) -> "_Progress":
        """The progress saved in ``ckpt`` (whose optimizer and RNG states it restores), or the
        start of a stage when there is none."""
        if ckpt is None:
            return cls()
        optimizer.load_state_dict(ckpt["optimizer"])
        set_rng_state(ckpt["rng"])
        return cls(int(ckpt["step"]), int(ckpt["position"]), int(ckpt["nonfinite"]),
                   float(ckpt["elapsed_s"]), dict(ckpt["best"]), bool(ckpt["finished"]))

    def count(self, result: StepResult, seconds: float, batch_size: int) -> None:
        """One more step, of ``batch_size`` items, that took ``seconds``."""
        self.step += 1
        self.position += batch_size
        self.elapsed += seconds
        self.last_terms = result.terms
        if result.skipped:
            self.nonfinite += 1
            self.consecutive += 1
        else:
            self.consecutive = 0


def _plan(nets: Networks, stage: int, config: TrainConfig, data: PathLike,
          val: PathLike | None, folder: Path, env: Distributed, seconds: float,
          restored: Sequence[str], log: Callable[[str], None]
          ) -> tuple[TrainConfig, budget.StagePlan]:
    """``config`` with the stage's schedule planned to ``seconds`` (:func:`plan_stage`; a stage
    whose trainable networks all start trained validates at step 0 too), and the plan, written
    to ``plan.json`` and logged (rank 0)."""
    at_start = bool(config.stage(stage).val_every) and val is not None and \
        set(trainable_networks(stage)) <= set(restored)
    config, stage_plan = plan_stage(nets, stage, config, data, val, env.device, seconds, at_start)
    if env.is_main:
        (folder / "replans.json").unlink(missing_ok=True)   # of an earlier plan
        atomic_write_bytes(folder / "plan.json",
                           json.dumps(stage_plan.to_dict(), indent=1).encode())
        log(stage_plan.summary())
    return config, stage_plan


def _objective(run: _Stage) -> nn.Module:
    """The stage's :class:`StageObjective`, in DistributedDataParallel under ``torchrun``."""
    objective: nn.Module = StageObjective(run.nets, run.stage, run.config)
    if run.env.enabled:
        dev = run.env.device
        objective = nn.parallel.DistributedDataParallel(
            objective, device_ids=[dev.index] if dev.type == "cuda" else None)
    return objective


def _step(run: _Stage, objective: nn.Module, batch: Mapping[str, Tensor], step: int
          ) -> tuple[StepResult, float]:
    """One optimizer step at the schedule's learning rate of ``step``, and its seconds (the
    step alone, without loading the batch)."""
    t0 = time.monotonic()
    result = train_step(objective, run.optimizer, batch, run.sched.lr_at(step), run.env.enabled)
    return result, time.monotonic() - t0


def _check_finite(run: _Stage, state: _Progress) -> None:
    """Raise :class:`NonFiniteLossError` (after saving ``last.pt``) once
    ``config.runtime.max_nonfinite`` consecutive steps were skipped."""
    if state.consecutive >= run.config.runtime.max_nonfinite:
        _save(run, state)
        raise NonFiniteLossError(
            f"stage {run.stage}: {state.consecutive} consecutive non-finite losses (last at "
            f"step {state.step}); stopped and saved {run.folder / 'last.pt'}. Lower the "
            f"learning rate (StageConfig.lr) or try without bf16")


def _log_step(log: StageLog, run: _Stage, state: _Progress, phase: Phase, items: int,
              result: StepResult, seconds: float) -> None:
    """The step just counted in ``state``: a skipped step's message, and its ``log.csv`` row
    (``items``: the dataset's size, for the epoch), scalars and bar."""
    step = state.step
    if result.skipped:
        log.write(f"stage {run.stage} step {step}: non-finite loss "
                  f"({result.terms.get('total')}), step skipped "
                  f"({state.consecutive} in a row, {state.nonfinite} in all)")
    row = {"step": step, "epoch": state.position // items, "samples": state.position,
           "lr": run.sched.lr_at(step - 1), "width": phase.width, "height": phase.height,
           "batch": phase.batch_size, "step_s": round(seconds, 4),
           "elapsed_s": round(state.elapsed, 2), "skipped": int(result.skipped),
           **result.terms}
    log.step(row, result.terms, phase, seconds)


class _Replanner:
    """The re-planning of a planned stage as it runs: the ``(seconds taken, seconds planned)``
    of its last :data:`REPLAN_WINDOW` steps, and each change (:func:`_replanned`) applied to
    the schedule, kept in ``replans.json`` and logged."""

    def __init__(self, plan: budget.StagePlan, seconds: float, start: float) -> None:
        self.plan, self.seconds, self.start = plan, seconds, start
        self.recent: deque = deque(maxlen=REPLAN_WINDOW)
        self.replans: list[dict[str, Any]] = []

    def after_step(self, run: _Stage, step: int, phase: Phase, seconds: float,
                   log: StageLog) -> None:
        """Note the step's ``seconds``; rescale the rest of the schedule where it is time to
        look and the host's speed asks for it."""
        self.recent.append((seconds, self.plan.step_seconds.get(budget.phase_key(phase),
                                                                seconds)))
        change = _replanned(run.sched, step, self.plan, self.recent,
                            self.seconds - (time.monotonic() - self.start))
        if change is None:
            return
        # the checkpoints carry the rescaled schedule, so a resumed run keeps it; config.json
        # keeps the plan (what a resume compares), replans.json the rest
        sched, record = change
        run.reschedule(sched)
        log.set_total(sched.steps)
        self.replans.append(record.to_dict())
        if run.main:
            atomic_write_bytes(run.folder / "replans.json",
                               json.dumps(self.replans, indent=1).encode())
            log.write(record.summary(run.stage))


class _Validation:
    """The validations of a stage (rank 0, with a validation folder ``val``; else nothing):
    the metrics in ``val.csv``, the picture ``val_NNNNNN.png`` of the first validation pair,
    ``best.pt`` when the score is the best so far, and a line in the log."""

    def __init__(self, run: _Stage, val: PathLike | None) -> None:
        self.val = val if run.main else None
        self.sample = (Kitti2015Eval.collate([Kitti2015Eval(val, run.config.data.size)[0]])
                       if self.val is not None else None)
        self.zero: dict[str, float] | None = None   # zero flow's metrics, computed once
        self.done_at = -1   # the step of the last validation

    def __call__(self, run: _Stage, state: _Progress, log: StageLog) -> None:
        """Validate the networks at the current step."""
        if self.val is None:
            return
        stage, step, dev = run.stage, state.step, run.env.device
        self.done_at = step
        if self.zero is None and stage in DIAGNOSED_STAGES:
            self.zero = zero_flow_metrics(self.val, run.config)
        metrics = validate(run.nets, stage, run.config, self.val, dev, self.zero)
        log.validation(step, metrics)
        picture = validation_picture(run.nets, stage, run.config, self.sample, dev)   # RGB
        write_png(run.folder / f"val_{step:06d}.png", picture[:, :, ::-1])
        keys = ", ".join(f"{k} {metrics[k]:.4g}" for k in VAL_METRICS[stage])
        if not state.best or metrics["score"] < state.best["score"]:
            state.best = {"score": metrics["score"], "step": step,
                          **{k: metrics[k] for k in VAL_METRICS[stage]}}
            _save(run, state, "best.pt")
            keys += " (best)"
        diagnosis = diagnosis_line(metrics)
        log.write(f"stage {stage} step {step}: validation {keys}"
                  + (f" ({diagnosis})" if diagnosis else ""))


def _save(run: _Stage, state: _Progress, name: str = "last.pt", finished: bool = False
          ) -> None:
    """Save the stage's checkpoint ``name`` in its folder (rank 0)."""
    if run.main:
        save_checkpoint(run.folder / name,
                        checkpoint_dict(run.nets, run.optimizer, run.config, run.stage,
                                        state.step, state.position, state.best,
                                        state.nonfinite, state.elapsed, finished))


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
            ``config.data.split`` ``"all"`` or ``"paper"``) or, with ``config.data.split ==
            "odometry"``, the odometry layout (:class:`~udf_lib.data.datasets.OdometryPairs`,
            00-08), or with ``"frames"`` a plain folder of stereo frames (``left/``, ``right/``;
            :class:`~udf_lib.data.datasets.FramePairs`, the camera ``config.data.calib`` or
            ``fx`` and ``baseline``).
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
        NonFiniteLossError: ``config.runtime.max_nonfinite`` consecutive non-finite losses (after
            saving ``last.pt``).
        CheckpointError: an unreadable checkpoint to resume or start from.
    """
    env = env or init_distributed(device)
    folder = prepare_folder(Path(out) / f"stage{stage}", env)
    nets, ckpt, config, restored = stage_start(stage, config, Path(out), init, resume)
    start = time.monotonic()   # the plan's measurement counts against the budget
    stage_plan: budget.StagePlan | None = None
    if plan and seconds is not None and ckpt is None and not env.enabled:
        config, stage_plan = _plan(nets, stage, config, data, val, folder, env, seconds,
                                   restored, log)
    run = _Stage.begin(stage, folder, nets, config, env, max_steps)
    state = _Progress.resumed(ckpt, run.optimizer)
    if state.finished:
        return StageResult(stage, folder, state.step, True, state.best, nets,
                           nonfinite=state.nonfinite)
    marker = {"what": f"udf train stage {stage}",
              "redo": f"resume it (udf train --stage {stage} --resume --out {out}) or train "
                      f"it again (--overwrite)"}
    if run.main:      # a stage killed mid-way is known as such (udf_lib.folders.check_complete)
        mark_incomplete(folder, **marker)
    objective = _objective(run)
    batches = StageBatches(data, stage, run.config, env)
    validation = _Validation(run, val)
    records = StageLog(folder, stage, run.sched.steps, state.step, run.main, val is not None,
                       progress)
    replanner = None if stage_plan is None else _Replanner(stage_plan, seconds, start)
    try:
        if (state.step == 0 and run.sched.val_every
                and set(trainable_networks(stage)) <= set(restored)):
            # every network the stage trains starts trained: the start is a candidate for
            # best.pt too, so the stage never hands on weights worse than it was given
            validation(run, state, records)
        while state.step < run.target:
            phase = run.sched.phase_at(state.step)
            dataset, batch = batches.batch(phase, state.position)                # data
            result, dt = _step(run, objective, batch, state.step)                # step
            state.count(result, dt, phase.batch_size)
            _log_step(records, run, state, phase, len(dataset), result, dt)      # log
            _check_finite(run, state)
            if replanner is not None:                                            # re-plan
                replanner.after_step(run, state.step, phase, dt, records)
            if run.sched.val_every and state.step % run.sched.val_every == 0:
                validation(run, state, records)                                  # validate
            if state.step % run.sched.checkpoint_every == 0:
                _save(run, state)                                                # save
            out_of_time = seconds is not None and time.monotonic() - start >= seconds
            if broadcast_flag(out_of_time, env):
                break
        finished = state.step >= run.sched.steps
        if validation.done_at != state.step:
            validation(run, state, records)
        _save(run, state, finished=finished)
        if run.main:
            log(f"stage {stage}: step {state.step}/{run.sched.steps}"
                + (f", best {state.best}" if state.best else "") + f" -> {folder}")
    finally:
        records.close()
    if run.main:
        mark_complete(folder, **marker, step=state.step, finished=finished)
    barrier(env)
    return StageResult(stage, folder, state.step, state.step >= run.sched.steps, state.best,
                       nets, state.last_terms, state.nonfinite, time.monotonic() - start)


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
        minutes = config.schedule.stage_minutes
        shares = ([minutes[s - 1] for s in stages] if minutes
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
        elif plan and config.schedule.stage_minutes:
            budget_s = 60.0 * config.schedule.stage_minutes[stage - 1]
        results.append(run_stage(stage, config, data, val, out, resume=resume, device=device,
                                 max_steps=max_steps, seconds=budget_s, progress=progress,
                                 env=env, plan=plan and budget_s is not None and budget_s > 0,
                                 log=log))
    return results
