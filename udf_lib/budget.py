"""Planning a training stage to a time budget, from the step times of the machine at hand.

A schedule (:class:`~udf_lib.train_config.StageConfig`) counts steps; a class counts minutes.
On a CPU without bf16 units a step takes 2-3 times as long as on one with them, so a stage cut
off by the clock ends wherever the clock stops it: before its resolution curriculum reaches the
full size, before its learning rate cools down, with the checkpoint of a half-run. A *plan*
keeps the recipe's shape and shrinks it: every step count of the stage (its length, the phase
starts, the warm-up and cool-down, the validation and checkpoint intervals) is multiplied by one
factor ``f`` (:meth:`~udf_lib.train_config.TrainConfig.scaled_schedule`), chosen so that the
predicted time fits the budget:

    predicted(f) = f * sum_p n_p * t_p + V * t_val  <=  margin * budget

with ``n_p`` the steps of curriculum phase ``p``, ``t_p`` its measured seconds per step (batch
loading included), ``V`` the number of validations (the same for every ``f``: the interval
scales too) and ``t_val`` the measured seconds of one validation. ``f`` is at most 1: a plan
never trains longer than the recipe.

:func:`plan_factor` is that formula; ``udf_lib.train`` measures ``t_p`` and ``t_val``
(:func:`udf_lib.train.measure_stage`) and applies the plan (``run_stage(..., plan=True)``,
``udf train --minutes M``, ``udf demo``).

A plan is measured once, in a few steps, and a shared machine changes speed: it may slow down
later, or have been busy while the plan measured it. So a planned run also compares its recent
steps with the planned times as it goes; where the rest of the schedule would overrun what is
left of the budget, or would leave much of it unused, it rescales the rest by the factor of
:func:`replan_factor` (:meth:`~udf_lib.train_config.StageConfig.rest_scaled`: the steps done
stay, the later phase starts, the cool-down and the end move), records it (:class:`Replan`,
``replans.json``) and goes on. It never grows beyond the recipe's own steps.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping

from .train_config import Phase, StageConfig

__all__ = ["MARGIN", "REPLAN_BELOW", "REPLAN_ABOVE", "phase_key", "phase_steps", "validations",
           "predicted_seconds", "remaining_seconds", "plan_factor", "replan_factor", "StagePlan",
           "Replan"]

#: Share of the budget a plan fills: the rest absorbs the noise of step times on a shared CPU
#: and the checkpoint writes.
MARGIN = 0.92
#: A run re-plans (:func:`replan_factor`) only when the rest of its schedule must shrink below
#: ``REPLAN_BELOW`` or can grow above ``REPLAN_ABOVE`` of its length: smaller corrections are
#: left to the margin.
REPLAN_BELOW = 0.97
REPLAN_ABOVE = 1.05


def phase_key(phase: Phase) -> str:
    """``"WxHxB"``, the name of a phase's step time."""
    return f"{phase.width}x{phase.height}x{phase.batch_size}"


def phase_steps(sched: StageConfig) -> list[tuple[Phase, int]]:
    """Each curriculum phase with its number of steps in ``sched``."""
    starts = [p.start_step for p in sched.phases] + [sched.steps]
    return [(p, max(0, min(b, sched.steps) - min(a, sched.steps)))
            for p, a, b in zip(sched.phases, starts, starts[1:])]


def validations(sched: StageConfig, at_start: bool = False) -> int:
    """How many validations a full run of ``sched`` does: every ``val_every`` steps and at the
    end (once if they coincide), plus one at step 0 with ``at_start``."""
    if not sched.val_every:
        return 1 + int(at_start)
    return sched.steps // sched.val_every + int(sched.steps % sched.val_every != 0) \
        + int(at_start)


def predicted_seconds(sched: StageConfig, step_seconds: Mapping[str, float],
                      validation_seconds: float, at_start: bool = False) -> float:
    """The time a full run of ``sched`` takes: steps times their phase's seconds plus the
    validations (the module docstring's ``predicted(1)`` for this schedule)."""
    train = sum(n * step_seconds[phase_key(p)] for p, n in phase_steps(sched))
    return train + validations(sched, at_start) * validation_seconds


def remaining_seconds(sched: StageConfig, step: int, step_seconds: Mapping[str, float],
                      validation_seconds: float) -> tuple[float, float]:
    """``(training, validation)`` seconds that the steps ``step .. steps - 1`` of ``sched`` and
    the validations after ``step`` take at the planned times."""
    train = sum(max(0, min(n, p.start_step + n - step)) * step_seconds[phase_key(p)]
                for p, n in phase_steps(sched))
    done = step // sched.val_every if sched.val_every else 0   # validations before the rest
    return train, max(validations(sched) - done, 1) * validation_seconds


def replan_factor(sched: StageConfig, step: int, step_seconds: Mapping[str, float],
                  validation_seconds: float, slowdown: float, seconds_left: float,
                  scheduled_steps: int, margin: float = MARGIN) -> float:
    """The factor by which a run whose recent steps took ``slowdown`` times what its plan
    measured rescales the rest of its schedule (:meth:`StageConfig.rest_scaled`), so that the
    rest fills ``margin * seconds_left``:

        slowdown * (f * T_rest + V_rest * t_val) = margin * seconds_left

    with ``T_rest`` the planned seconds of the steps ahead and ``V_rest`` the validations ahead
    (counted as if the schedule kept its length: a shortened one has fewer, so this errs on the
    safe side). A plan is measured once, in a few steps, and a shared machine changes speed:
    a 10-minute stage 1 of ``udf demo`` measured 0.543 s per 416x128 step and then took 0.731
    s, so the clock stopped it at 722 of 860 steps, in its cool-down; a plan measured while
    another program ran got 1.31 s for a step that then took 0.30 s, and planned a third of the
    steps it had time for. ``f > 1`` lengthens the rest, up to the recipe's own
    ``scheduled_steps`` (a run never trains longer than its recipe). Returns ``f > 0``, at
    least one step's worth.
    """
    if slowdown <= 0 or not 0 < margin <= 1:
        raise ValueError(f"replan_factor: slowdown must be > 0 and margin in (0, 1], got "
                         f"{slowdown}, {margin}")
    ahead = sched.steps - step
    if ahead <= 1:
        return 1.0
    train, val = remaining_seconds(sched, step, step_seconds, validation_seconds)
    if train <= 0:
        return 1.0
    f = (margin * max(seconds_left, 0.0) / slowdown - val) / train
    longest = max(1.0, (scheduled_steps - step) / ahead)
    return float(min(longest, max(f, 1.0 / ahead)))


def plan_factor(sched: StageConfig, budget_seconds: float, step_seconds: Mapping[str, float],
                validation_seconds: float, at_start: bool = False,
                margin: float = MARGIN) -> float:
    """The largest ``f <= 1`` with ``predicted(f) <= margin * budget`` (module docstring).

    Args:
        sched: the recipe's schedule of the stage.
        budget_seconds: wall time the stage may take.
        step_seconds: seconds per step of each phase, keyed by :func:`phase_key`.
        validation_seconds: seconds of one validation.
        at_start: the stage also validates at step 0.
        margin: share of the budget to fill.

    Returns:
        ``f`` in ``(0, 1]``; at least one step's worth (``1 / sched.steps``) even when the
        validations alone exceed the budget.
    """
    if budget_seconds <= 0 or not 0 < margin <= 1:
        raise ValueError(f"plan_factor: budget must be > 0 and margin in (0, 1], got "
                         f"{budget_seconds}, {margin}")
    missing = [phase_key(p) for p, n in phase_steps(sched) if n and
               phase_key(p) not in step_seconds]
    if missing:
        raise ValueError(f"plan_factor: no step time for phases {missing}")
    train = predicted_seconds(sched, step_seconds, 0.0)
    fixed = validations(sched, at_start) * validation_seconds
    if train <= 0:
        return 1.0
    f = (margin * budget_seconds - fixed) / train
    return float(min(1.0, max(f, 1.0 / sched.steps)))


@dataclass(frozen=True)
class StagePlan:
    """What a plan decided and why: written to ``RUN/stageN/plan.json`` and into the report."""

    stage: int
    budget_s: float
    factor: float
    scheduled_steps: int
    planned_steps: int
    step_seconds: dict[str, float]
    validation_s: float
    validations: int
    predicted_s: float
    measure_s: float

    def summary(self) -> str:
        """One line for the log and the demo report."""
        steps = ", ".join(f"{k} {v:.3f} s" for k, v in self.step_seconds.items())
        return (f"stage {self.stage}: plan {self.planned_steps} of {self.scheduled_steps} "
                f"scheduled steps (x{self.factor:.2f}) for a budget of {self.budget_s:.0f} s: "
                f"measured steps {steps}, validation {self.validation_s:.1f} s x "
                f"{self.validations}; predicted {self.predicted_s:.0f} s")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Replan:
    """One re-plan of a running stage (:func:`replan_factor`), kept in ``replans.json`` beside
    ``plan.json``: at ``step`` the recent steps ran ``slowdown`` times the planned time, so the
    rest of the schedule was rescaled by ``factor``, from ``steps_before`` to ``steps_after``
    steps."""

    step: int
    slowdown: float
    seconds_left: float
    factor: float
    steps_before: int
    steps_after: int

    def summary(self, stage: int) -> str:
        verb = "shrinks" if self.factor < 1 else "grows"
        return (f"stage {stage} step {self.step}: steps take {self.slowdown:.2f}x the planned "
                f"time; the rest of the schedule {verb} x{self.factor:.2f} "
                f"({self.steps_before} -> {self.steps_after} steps) to end its cool-down within "
                f"the {self.seconds_left:.0f} s left")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
