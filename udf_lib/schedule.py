"""Training schedules: a stage's steps, learning rate, warm-up, cool-down and resolution
curriculum (:class:`StageConfig`, a tuple of :class:`Phase`), and how a schedule is scaled or
re-planned part-way (:meth:`StageConfig.rest_scaled`)."""
from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ["Phase", "StageConfig"]


@dataclass(frozen=True)
class Phase:
    """One phase of a resolution curriculum: from ``start_step`` on, train on ``width x height``
    images (both divisible by 8, for the four loss scales) in batches of ``batch_size``."""

    start_step: int
    width: int
    height: int
    batch_size: int

    def __post_init__(self) -> None:
        if self.start_step < 0 or self.batch_size < 1:
            raise ValueError(f"Phase: start_step must be >= 0 and batch_size >= 1, got {self}")
        if self.width < 8 or self.height < 8 or self.width % 8 or self.height % 8:
            raise ValueError(f"Phase: width and height must be multiples of 8 (four loss scales),"
                             f" got {self.width}x{self.height}")


@dataclass(frozen=True)
class StageConfig:
    """Schedule of one stage.

    Attributes:
        steps: optimizer steps of the stage (paper: about 200K).
        lr: Adam learning rate after the warm-up (paper: 1e-4, constant).
        warmup_steps: linear warm-up from ``lr / warmup_steps`` to ``lr`` (0: none, the paper).
        cooldown_steps: over the last this many steps of the stage the rate falls linearly from
            ``lr`` to ``lr * cooldown_factor`` (reached at the last step; 0: none, the paper's
            constant rate).
        cooldown_factor: the final fraction of ``lr`` at the end of the cool-down.
        phases: the resolution curriculum, :class:`Phase` tuples sorted by ``start_step``, the
            first at step 0.
        val_every: validate (and write ``best.pt`` when the score improves) every this many steps
            and at the end of the stage; 0 validates only at the end.
        checkpoint_every: write ``last.pt`` every this many steps (and at every stop).
    """

    steps: int
    phases: tuple[Phase, ...]
    lr: float = 1e-4
    warmup_steps: int = 0
    val_every: int = 2500
    checkpoint_every: int = 2500
    cooldown_steps: int = 0
    cooldown_factor: float = 0.1

    def __post_init__(self) -> None:
        if self.steps < 1 or self.lr <= 0 or self.warmup_steps < 0:
            raise ValueError(f"StageConfig: steps >= 1, lr > 0 and warmup_steps >= 0 needed, "
                             f"got steps={self.steps}, lr={self.lr}, warmup={self.warmup_steps}")
        if not 0 <= self.cooldown_steps <= self.steps or not 0 < self.cooldown_factor <= 1:
            raise ValueError(f"StageConfig: 0 <= cooldown_steps <= steps and 0 < cooldown_factor"
                             f" <= 1 needed, got cooldown_steps={self.cooldown_steps}, "
                             f"cooldown_factor={self.cooldown_factor}, steps={self.steps}")
        if self.val_every < 0 or self.checkpoint_every < 1:
            raise ValueError("StageConfig: val_every must be >= 0 and checkpoint_every >= 1")
        phases = tuple(p if isinstance(p, Phase) else Phase(*p) for p in self.phases)
        object.__setattr__(self, "phases", phases)
        starts = [p.start_step for p in phases]
        if not phases or starts[0] != 0 or starts != sorted(set(starts)):
            raise ValueError(f"StageConfig: phases must start at step 0 with increasing "
                             f"start_step, got {starts}")

    def phase_at(self, step: int) -> Phase:
        """The curriculum phase of (0-based) step ``step``."""
        return [p for p in self.phases if p.start_step <= step][-1]

    def lr_at(self, step: int) -> float:
        """The learning rate of (0-based) step ``step``: linear warm-up, constant, then the
        linear cool-down of the last ``cooldown_steps`` steps (to ``lr * cooldown_factor`` at
        step ``steps - 1``)."""
        lr = self.lr
        if self.warmup_steps and step < self.warmup_steps:
            lr = self.lr * (step + 1) / self.warmup_steps
        into = step - (self.steps - self.cooldown_steps) + 1
        if self.cooldown_steps and into > 0:
            lr *= 1.0 - (1.0 - self.cooldown_factor) * min(into, self.cooldown_steps) \
                / self.cooldown_steps
        return lr

    def rest_scaled(self, step: int, factor: float) -> "StageConfig":
        """This schedule with its part after (0-based) step ``step`` shortened (``factor < 1``)
        or lengthened (``factor > 1``): what a run does when the host turns out slower or
        faster than its plan measured (:func:`udf_lib.budget.replan_factor`). The steps done
        stay as they were. Every count that lies ahead is mapped by ``s -> step + factor (s -
        step)``: the end of the stage, the later phase starts and the start of the cool-down,
        whose length is ``factor`` times its old length. So the curriculum still reaches its
        last phase, the rate still cools down to ``lr * cooldown_factor`` by the new last step,
        and ``lr_at(step)`` is the same in both schedules (to the rounding of one step of the
        cool-down). Intervals (validation, checkpoints) stay; the warm-up stays (a run re-plans
        only after it).
        """
        if not factor > 0 or not 0 <= step < self.steps:
            raise ValueError(f"StageConfig.rest_scaled: factor must be > 0 and step in "
                             f"[0, {self.steps}), got factor={factor}, step={step}")
        ahead = self.steps - step
        steps = step + max(1, round(factor * ahead))
        phases, starts = [], set()
        for p in self.phases:
            start = p.start_step if p.start_step <= step else \
                min(step + round(factor * (p.start_step - step)), steps - 1)
            if start not in starts:
                starts.add(start)
                phases.append(replace(p, start_step=start))
            else:   # two phases moved onto one step: the later one wins
                phases[-1] = replace(p, start_step=start)
        cooldown = min(steps, round(factor * self.cooldown_steps))
        return replace(self, steps=steps, phases=tuple(phases), cooldown_steps=cooldown)
