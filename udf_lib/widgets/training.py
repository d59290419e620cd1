"""The live training view of the course notebooks 09-11: :func:`train_live` plans a stage to
a time budget, runs it in short chunks and, after each, redraws its loss curves from ``log.csv``
(:func:`draw_log`).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence, Union

import numpy as np

from ..train import StageResult, read_log, run_stage
from ..train_config import TrainConfig

__all__ = ["draw_log", "train_live"]

PathLike = Union[str, os.PathLike]


def draw_log(rows: Sequence[Mapping[str, float]], axes: Sequence[Any], terms: Sequence[str],
             stage: int) -> None:
    """Draw a stage's ``log.csv`` rows (:func:`~udf_lib.train.read_log`) on two matplotlib
    axes: the total loss per step (and its running mean over a twentieth of the steps) on
    ``axes[0]``, the unweighted loss ``terms`` that the rows hold on ``axes[1]``; dashed lines
    where the curriculum switches resolution. The axes are cleared first."""
    steps = np.array([r["step"] for r in rows])
    for ax in axes:
        ax.clear()
    total = np.array([r["total"] for r in rows])
    k = max(1, len(rows) // 20)
    axes[0].plot(steps, total, lw=0.6, alpha=0.5, label="total")
    if k > 1:
        axes[0].plot(steps[k - 1:], np.convolve(total, np.ones(k) / k, "valid"),
                     label=f"mean of {k} steps")
    for name in (t for t in terms if t in rows[-1]):   # the terms this config logs
        axes[1].plot(steps, [r[name] for r in rows], lw=0.8, label=name)
    for r0, r1 in zip(rows, rows[1:]):
        if r0["width"] != r1["width"]:
            for ax in axes:
                ax.axvline(r1["step"], color="grey", ls="--", lw=0.8)
    axes[0].set_title(f"stage {stage}: total loss")
    axes[1].set_title("unweighted terms")
    for ax in axes:
        ax.set_xlabel("step")
        ax.legend(fontsize=8)


def _planned_steps(folder: Path, scheduled: int) -> int:
    """The steps of a stage's plan (``plan.json``, :mod:`udf_lib.budget`), else ``scheduled``."""
    plan = folder / "plan.json"
    return int(json.loads(plan.read_text())["planned_steps"]) if plan.is_file() else scheduled


def _plan_messages(message: str) -> None:
    """Print what :func:`~udf_lib.train.run_stage` says of its plan and re-plans, nothing else."""
    if ": plan " in message or "of the schedule" in message:
        print(message)


def train_live(stage: int, config: TrainConfig, data: PathLike, run: PathLike,
               budget_s: float | None, chunk: int, terms: Sequence[str],
               init: PathLike | None = None, plan: bool = True) -> StageResult | None:
    """:func:`~udf_lib.train.run_stage` of ``stage`` from the training folder ``data`` into
    the run folder ``run`` (without validation), in chunks of ``chunk`` steps (each resumes
    from ``last.pt``: the same steps as one call), until the stage is done or ``budget_s``
    seconds (None: no limit) are spent.

    With ``plan`` and a budget, a stage that starts afresh is first planned to ``budget_s``
    (``run_stage(plan=True)``, as ``udf train`` does: the preset's schedule, curriculum and
    cool-down scaled by one factor to fit; the plan is printed and kept in ``plan.json``), so the
    budget ends the planned schedule instead of cutting the preset short. A stage resumed from
    ``last.pt`` keeps the plan it started with. A progress bar and the figure of
    :func:`draw_log` (``terms``) are redrawn in the notebook (IPython) after each chunk.
    Returns the last chunk's result (None when the budget allowed none); ``init`` as for
    ``run_stage``."""
    import matplotlib.pyplot as plt
    from IPython.display import display
    from tqdm.auto import tqdm

    fig, axes = plt.subplots(1, 2, figsize=(11, 3))
    handle = display(fig, display_id=True)
    bar = tqdm(total=config.stage(stage).steps, desc=f"stage {stage}", unit="step")
    start, result = time.monotonic(), None
    while True:
        left = None if budget_s is None else budget_s - (time.monotonic() - start)
        if left is not None and left <= 0:
            break
        step = 0 if result is None else result.step
        result = run_stage(stage, config, data, None, run, init=init, resume=True,
                           max_steps=step + chunk, seconds=left, progress=False,
                           plan=plan and left is not None, log=_plan_messages)
        bar.total = _planned_steps(result.folder, config.stage(stage).steps)
        bar.n = result.step
        bar.set_postfix(loss=f"{result.last_terms.get('total', float('nan')):.4f}")
        bar.refresh()
        draw_log(read_log(result.folder / "log.csv"), axes, terms, stage)
        if handle is not None:   # None outside IPython: nothing to redraw
            handle.update(fig)
        if result.finished:
            break
    bar.close()
    plt.close(fig)
    return result
