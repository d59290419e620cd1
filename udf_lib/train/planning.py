"""A stage planned to a time budget: the machine's step and validation times measured on a copy
of the networks (:func:`measure_stage`), then the schedule scaled to fit (:func:`plan_stage`,
:mod:`udf_lib.budget`).
"""
from __future__ import annotations

import copy
import os
import time
from typing import Union

import numpy as np
import torch

from .. import budget
from ..models.networks import Networks
from ..train_config import TrainConfig
from .objective import StageObjective, set_trainable
from .step import (load_batch, make_optimizer, rng_state, set_rng_state, stage_dataset,
                   stream_items, train_step)
from .validation import validate

__all__ = ["measure_stage", "plan_stage"]

PathLike = Union[str, os.PathLike]


def measure_stage(nets: Networks, stage: int, config: TrainConfig, data: PathLike,
                  val: PathLike | None, device: torch.device, steps: int = 3
                  ) -> tuple[dict[str, float], float]:
    """The machine's seconds per step of each curriculum phase of ``stage`` (batch loading from
    the dataset's image cache included, as after the first epoch; the median of ``steps`` steps
    after one warm-up step) and of one validation
    (0 without ``val``), measured on a copy of ``nets`` with its own optimizer: the networks,
    the data order and the random state of the run are left as they were."""
    state = rng_state()
    trial = copy.deepcopy(nets).to(device).train()
    if config.runtime.channels_last:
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
            dataset = stage_dataset(data, stage, config, (phase.width, phase.height))
            items = stream_items(len(dataset), config.runtime.seed + 1, stage, 0,
                                 phase.batch_size * (steps + 1))
            seconds = []
            for k in range(steps + 1):
                chosen = items[k * phase.batch_size:(k + 1) * phase.batch_size]
                load_batch(dataset, chosen, device)   # decoded once: the steady state, where
                t0 = time.monotonic()                 # the dataset's cache holds every frame
                batch = load_batch(dataset, chosen, device, config.runtime.channels_last)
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
