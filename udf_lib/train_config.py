"""Configuration of the three training stages (paper, "Training Details"), as dataclasses.

Two presets, :meth:`TrainConfig.preset`:

* ``paper``: exactly the paper's recipe. 832 x 256 images, the paper-size networks, Adam with
  ``beta = (0.9, 0.999)`` and a constant learning rate of 1e-4, batch 4, about 200K iterations
  per stage (the original README), validation and a checkpoint every 2500 iterations (the
  original ``main.py``), the paper's loss formulas (:class:`~udf_lib.losses.LossConfig`), the
  paper's split of KITTI raw (``split="paper"``: no drive of a KITTI 2015 training frame).
* ``tutorial``: the same method sized for a 2-core laptop CPU: 416 x 128, the tutorial networks,
  and the levers that make it learn in class time, each a field below (resolution curriculum,
  higher learning rate with a linear warm-up and a linear cool-down, larger batches at low
  resolution, loss on both flow directions, optional census photometric term, bf16 autocast,
  the rigid terms' depth gradient gated by :func:`~udf_lib.losses.pose_rivals_flow`). Each stage
  is planned to 10 minutes on the machine at hand (:attr:`TrainConfig.stage_minutes`), and runs
  under bf16 autocast where the CPU has bf16 matrix units (:attr:`TrainConfig.bf16_stages`);
  stages 2 and 3 stay float32 (``--bf16`` forces bf16 everywhere: 2-2.5x faster steps, but
  MotionNet's gradients overflowed in stage 2 in a smoke test; such steps are skipped). The loss
  uses the original code's weighting of the flow smoothness (:meth:`LossConfig.original` -- the
  paper's formula taken literally is 40x stronger and keeps the flow near zero at the start; see
  ``benchmarks/train_step.py`` and the training report).

Schedules are per stage (:class:`StageConfig`): a number of steps, the learning rate and its
warm-up, and a resolution curriculum: a tuple of :class:`Phase` ``(start_step, width, height,
batch_size)``, the first starting at step 0. A stage validates every ``val_every`` steps and
keeps the checkpoint with the best validation score for the next stage (paper: "choose the model
with best validation accuracy for the start of training next stage").

Configs convert to plain dicts of numbers, strings, tuples and lists (:func:`config_to_dict`,
:func:`config_from_dict`), so that they live inside checkpoints that load with
``torch.load(weights_only=True)``.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from .alignment import SELECTIONS, check_iterations
from .data.splits import TRAIN_SPLITS
from .losses import CONSISTENCY_GATES, LossConfig

__all__ = ["Phase", "StageConfig", "TrainConfig", "TRAIN_PRESETS", "STAGES", "VAL_METRICS",
           "config_to_dict", "config_from_dict", "load_config"]

#: The preset names of :meth:`TrainConfig.preset`.
TRAIN_PRESETS = ("paper", "tutorial")
#: The choices of :attr:`TrainConfig.rigid_depth_gate`.
RIGID_DEPTH_GATES = ("none", "pose_beats_identity", "pose_rivals_flow", "closed")
#: The choices of :attr:`TrainConfig.disp_pyramid_init`.
DISP_PYRAMID_INITS = ("random", "flow", "flow_net")
#: The stages: 1 flow, 2 disparity + pose (flow frozen), 3 everything.
STAGES = (1, 2, 3)
#: Validation score of each stage (lower is better), chosen as the paper's tables rank methods:
#: stage 1 the flow's EPE on non-occluded pixels; stage 2 the disparity outlier rate D1-all;
#: stage 3 the sum of the two KITTI headline outlier rates Fl-all + D1-all (both fractions of
#: pixels, so the sum weighs flow and stereo equally).
VAL_METRICS: Mapping[int, tuple[str, ...]] = {1: ("flow.epe_noc",), 2: ("disp.d1_all",),
                                             3: ("flow.fl_all", "disp.d1_all")}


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


def _single(steps: int, width: int, height: int, batch: int, **kw: Any) -> StageConfig:
    return StageConfig(steps, (Phase(0, width, height, batch),), **kw)


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs besides the data folders.

    Attributes:
        name: the preset this config came from (informative).
        size: ``(W, H)`` of validation and of the final curriculum phase.
        networks: network preset of :mod:`udf_lib.models` (``"paper"`` or ``"tutorial"``).
        network_width: if set, overrides the channel width multiplier of all three networks
            (tests and benchmarks use small values).
        loss: the loss weights and variants.
        stage1, stage2, stage3: the schedules (:class:`StageConfig`).
        flow_both_directions: stage 1 also scores the backward flow ``F21`` (photometric +
            smoothness, terms ``*_bw``, masked by the visibility from ``F12``). The original code
            scores only ``F12`` (``False``); the bidirectional forward pass computes ``F21``
            anyway (for the occlusion mask), so this doubles the supervision at little cost.
        census_weight: weight of a census-transform photometric term on the flow (UnFlow; not in
            the paper: 0). Added to stages 1 (both directions where enabled) and 3 (``F12``) as
            ``census`` (:func:`udf_lib.losses.census_loss`, summed over scales).
        stereo_census_weight: weight of the same census term on the stereo reconstructions of
            ``l_st`` (not in the paper: 0): per scale, the left image against the right one warped
            by ``(-d_L, 0)`` and the mirrored pair, each masked by its occlusion mask as in
            :func:`udf_lib.losses.stereo_loss`. Added to stages 2 and 3 as ``st_census``.
        bf16: run the networks under bfloat16 autocast (CPU and CUDA) in every stage; losses
            stay float32.
        bf16_stages: stages that run under bfloat16 autocast where the device has native bf16
            matrix units (CUDA; CPUs with AVX512-BF16 or AMX), even when ``bf16`` is off
            (:meth:`uses_bf16`). The tutorial preset uses it for stage 1: on this machine's CPU
            10 minutes of the earlier stage-1 schedule ran 2513 steps instead of 1829, with the
            same validation curve per step within noise (``benchmarks/stage1_budget.py --table-only``,
            ``previous_bf16`` vs ``previous_fp32``).
        channels_last: keep the networks' weights and the batches' images in the channels-last
            memory format (same numbers to float rounding; on this 2-core CPU a stage-3 step
            is 14% faster, 0.86 vs 1.00 s: ``benchmarks/train_step.py --dtypes
            fp32,fp32_contiguous``). The tutorial preset turns it on.
        seed: seeds the initial weights, the data order and the augmentations.
        augment: the paper's left-right mirror swap and time-order swap, each with p = 0.5.
        photometric_augment: brightness, contrast, gamma, colour and noise on the four images
            (:mod:`udf_lib.data.augment`; the original code has it commented out, so off in
            the ``paper`` preset; off in ``tutorial`` too until a measurement shows it helps).
        time_swap_stages: the stages whose augmentation includes the time-order swap (paper:
            all). The tutorial preset keeps it for stage 1 only: with it, half of the pairs
            move forward and half backward, so the gradient of the photometric rigid loss on
            MotionNet's translation averages to zero until the network tells the two apart
            from the images -- measured once (a one-off check of that checkpoint, not a
            repository command): after 1000 steps of stage 2 it still predicted
            ``t_z = 0.001 m`` (truth -1.0 m per frame) for every pair and ``l_rig^1`` had not
            fallen (``RESULTS.md``, "What we changed" and claim 4).
        align_selection: the rigid alignment's region rule in stage 3 and in evaluation
            (:data:`udf_lib.alignment.SELECTIONS`: ``"paper"``, ``"original"``, or
            ``"relative"``, ranked by the distance relative to the point's depth).
        align_iterations: how many times the rigid alignment chooses its region and transform
            (:func:`udf_lib.alignment.refine_pose`): 1 is the paper; ``k > 1`` chooses ``R``
            again with the pose refined so far (the claims-2 and 5 lever).
        max_nonfinite: stop after this many consecutive non-finite losses (each is skipped).
        stage_minutes: the class-time budget of each stage (1, 2, 3), or None (the paper:
            steps only). ``udf train`` and :func:`udf_lib.train.run_all` plan each stage to its
            budget on the machine at hand (:mod:`udf_lib.budget`): the schedule keeps its shape
            (curriculum, warm-up, cool-down, validations) and shrinks where a step is slower
            than the recipe's step counts assume; it never grows. ``--minutes`` overrides it.
        rigid_depth_gate: whether the rigid terms (stage 2 ``l_rig^1``, stage 3 ``l_rig``) move
            the depth: ``"none"`` (the paper: always) or ``"pose_beats_identity"``: only for the
            samples where the pose (MotionNet's in stage 2, the refined one in stage 3), with the
            current depth, reconstructs frame 1 at least 10 % better than no motion
            (:func:`udf_lib.losses.pose_beats_identity`, measured per sample and step; the rigid
            terms always train the pose); or ``"pose_rivals_flow"``: only where that rigid
            reconstruction is within 10 % of the optical flow's own
            (:func:`udf_lib.losses.pose_rivals_flow`; stage 2 then also computes the frozen
            flow network's ``F12``, in the same no-grad bidirectional pass as ``F21``); or
            ``"closed"`` (an ablation): never, so the depth learns from the stereo loss alone
            while the rigid terms train the pose (and, in stage 3, mask the flow). The share of
            open samples is logged as ``depth_gate``.
        consistency_gate: which samples ``l_con`` of stage 3 teaches: ``"none"`` (the paper:
            all) or ``"rigid_beats_flow"``: only those whose refined rigid flow reconstructs
            frame 1 on the static region ``O1 (1 - M1)`` better than the optical flow does
            (:func:`udf_lib.losses.rigid_beats_flow`, finest scale, per sample and step; not
            in the paper). The share of open samples is logged as ``con_gate``. Or
            ``"rigid_beats_flow_else_smooth"``: the same, and the closed samples keep stage 1's
            flow smoothness on the whole image (the paper's stage 3 smooths ``M1`` alone,
            leaving the static region to ``l_con``).
        stage3_flow_backward: stage 3 also scores the backward flow ``F21`` with stage 1's loss
            (photometric + whole-image smoothness, masked by the visibility from ``F12``; terms
            ``opt_ph_bw``, ``opt_sm_bw``), as stage 1 does with ``flow_both_directions``. The
            paper's stage 3 scores ``F12`` alone, so nothing trains the ``F21`` that gives the
            occlusion mask ``O1`` of every stage-3 term (``False``; not in the paper).
        disp_pyramid_init: how stage 2 starts PWC-Disp's feature pyramid: ``"random"`` (the
            paper and the original code: disparity and pose start from scratch) or ``"flow"``:
            a copy of the stage-1 PWC-Flow's pyramid (the two pyramids have the same layers;
            features trained to match frames are a start for matching a stereo pair). Only the
            pyramid is copied: the decoders see a 9-channel horizontal cost volume instead of
            the flow's 2-D one, and stay random; or ``"flow_net"``: the whole stage-1 PWC-Flow
            restricted to horizontal matching (:func:`udf_lib.models.pwc_disp.init_from_flow`:
            pyramid, decoders and context network, keeping the cost volume's ``dy = 0`` row and
            the horizontal flow channel), so that PWC-Disp matches from its first step. Started
            at random, PWC-Disp learns the scene's layout from the left image and ignores the
            right one. Stage 2 trains the copy; the flow network keeps its own.
        normalize_features: PWC-Flow and PWC-Disp divide their (centred) features by their
            scale before each cost volume (:attr:`udf_lib.models.PWCConfig.normalize_features`,
            UFlow's normalisation; not in the paper). A checkpoint written before this field
            existed loads with it off, as it was trained.
        split: the training frames of the data folder (:func:`udf_lib.data.datasets.training_pairs`):
            ``"all"`` drives of a raw-layout folder; ``"paper"`` (the paper preset): without
            the raw drives that hold a KITTI 2015 training frame; ``"odometry"``: sequences
            00-08 of an odometry-layout folder.
    """

    name: str
    size: tuple[int, int]
    networks: str
    stage1: StageConfig
    stage2: StageConfig
    stage3: StageConfig
    loss: LossConfig = field(default_factory=LossConfig)
    network_width: float | None = None
    flow_both_directions: bool = False
    census_weight: float = 0.0
    stereo_census_weight: float = 0.0
    bf16: bool = False
    bf16_stages: tuple[int, ...] = ()
    channels_last: bool = False
    seed: int = 0
    augment: bool = True
    photometric_augment: bool = False
    time_swap_stages: tuple[int, ...] = (1, 2, 3)
    align_selection: str = "paper"
    align_iterations: int = 1
    max_nonfinite: int = 20
    split: str = "all"
    stage_minutes: tuple[float, float, float] | None = None
    rigid_depth_gate: str = "none"
    consistency_gate: str = "none"
    stage3_flow_backward: bool = False
    disp_pyramid_init: str = "random"
    normalize_features: bool = False

    def __post_init__(self) -> None:
        w, h = self.size
        if w % 8 or h % 8:
            raise ValueError(f"TrainConfig.size must be multiples of 8, got {self.size}")
        object.__setattr__(self, "size", (int(w), int(h)))
        for name in ("time_swap_stages", "bf16_stages"):
            stages = tuple(int(s) for s in getattr(self, name))
            object.__setattr__(self, name, stages)
            if not set(stages) <= set(STAGES):
                raise ValueError(f"TrainConfig.{name} must be among {STAGES}, got {stages}")
        if self.networks not in ("paper", "tutorial"):
            raise ValueError(f"TrainConfig.networks must be 'paper' or 'tutorial', got "
                             f"{self.networks!r}")
        if (self.census_weight < 0 or self.stereo_census_weight < 0 or self.max_nonfinite < 1
                or self.seed < 0):
            raise ValueError("TrainConfig: census_weight >= 0, stereo_census_weight >= 0, "
                             "max_nonfinite >= 1, seed >= 0")
        if self.stage_minutes is not None:
            minutes = tuple(float(m) for m in self.stage_minutes)
            if len(minutes) != 3 or not all(m > 0 for m in minutes):
                raise ValueError(f"TrainConfig.stage_minutes must be three positive numbers "
                                 f"(stages 1, 2, 3) or None, got {self.stage_minutes!r}")
            object.__setattr__(self, "stage_minutes", minutes)
        if self.rigid_depth_gate not in RIGID_DEPTH_GATES:
            raise ValueError(f"TrainConfig.rigid_depth_gate must be one of "
                             f"{RIGID_DEPTH_GATES}, got {self.rigid_depth_gate!r}")
        if self.consistency_gate not in CONSISTENCY_GATES:
            raise ValueError(f"TrainConfig.consistency_gate must be one of "
                             f"{CONSISTENCY_GATES}, got {self.consistency_gate!r}")
        if self.disp_pyramid_init not in DISP_PYRAMID_INITS:
            raise ValueError(f"TrainConfig.disp_pyramid_init must be one of "
                             f"{DISP_PYRAMID_INITS}, got {self.disp_pyramid_init!r}")
        if self.split not in TRAIN_SPLITS:
            raise ValueError(f"TrainConfig.split must be one of {TRAIN_SPLITS}, got "
                             f"{self.split!r}")
        check_iterations(self.align_iterations, "TrainConfig.align_iterations")
        if self.align_selection not in SELECTIONS:
            raise ValueError(f"TrainConfig.align_selection must be one of {SELECTIONS}, got "
                             f"{self.align_selection!r}")

    def uses_bf16(self, stage: int, native: bool = True) -> bool:
        """Whether ``stage`` runs its networks under bfloat16 autocast: always with ``bf16``;
        for the stages in ``bf16_stages`` only where the device has ``native`` bf16 matrix
        units (:func:`udf_lib.train.native_bf16`)."""
        return self.bf16 or (native and stage in self.bf16_stages)

    def stage(self, stage: int) -> StageConfig:
        """The schedule of stage 1, 2 or 3."""
        if stage not in STAGES:
            raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
        return (self.stage1, self.stage2, self.stage3)[stage - 1]

    def with_stage(self, stage: int, **changes: Any) -> "TrainConfig":
        """A copy with fields of one stage's :class:`StageConfig` replaced."""
        return replace(self, **{f"stage{stage}": replace(self.stage(stage), **changes)})

    def scaled_schedule(self, factor: float | tuple[float, float, float]) -> "TrainConfig":
        """A copy with every stage's steps, phase starts, warm-up and intervals times
        ``factor`` (at least 1 step): the same recipe, shorter or longer. A tuple gives one
        factor per stage (1, 2, 3)."""
        factors = tuple(factor) if isinstance(factor, (tuple, list)) else (factor,) * 3
        if len(factors) != 3 or not all(f > 0 for f in factors):
            raise ValueError(f"scaled_schedule: factor must be > 0, or three of them (one per "
                             f"stage), got {factor!r}")

        def scale(s: StageConfig, factor: float) -> StageConfig:
            n = max(1, round(s.steps * factor))
            phases, starts = [], set()
            for p in s.phases:
                start = min(round(p.start_step * factor), n - 1) if p.start_step else 0
                if start not in starts:
                    starts.add(start)
                    phases.append(replace(p, start_step=start))
            return replace(s, steps=n, phases=tuple(phases),
                           warmup_steps=round(s.warmup_steps * factor),
                           cooldown_steps=min(n, round(s.cooldown_steps * factor)),
                           val_every=max(1, round(s.val_every * factor)) if s.val_every else 0,
                           checkpoint_every=max(1, round(s.checkpoint_every * factor)))
        return replace(self, stage1=scale(self.stage1, factors[0]),
                       stage2=scale(self.stage2, factors[1]), stage3=scale(self.stage3, factors[2]))

    @classmethod
    def preset(cls, name: str) -> "TrainConfig":
        """``"paper"`` or ``"tutorial"`` (see the module docstring)."""
        if name == "paper":
            w, h = 832, 256
            stage = _single(200_000, w, h, 4)
            return cls(name="paper", size=(w, h), networks="paper", stage1=stage, stage2=stage,
                       stage3=stage, loss=LossConfig(), split="paper")
        if name == "tutorial":
            # Stage 1, sized for the KITTI-like world on a CPU without bf16 units (AVX2, float32):
            # 208 x 64 in batches of 8 (motions halved, steps ~2x cheaper), then the tutorial
            # size for the second half (benchmarks/README.md, "Stage-1 levers by steps": at equal
            # compute, switching at half the steps beat switching at three quarters on two seeds,
            # EPE-noc 3.62 / 4.22 against 3.75 / 4.72; at a quarter 3.96, never 5.27); lr 1e-3
            # with a 20-step warm-up and a linear cool-down;
            # the loss on both flow directions (benchmarks/README.md, "Stage 1 on the KITTI-like
            # world": EPE-noc 8.31 / 7.63 at steps 125 / 250 with it, 9.76 / 8.58 without;
            # census instead of SSIM was worse, 8.52 / 7.70 at 250 / 500 and 40 % slower steps).
            # udf train plans it to 10 minutes (stage_minutes) on the machine at hand.
            # Both PWC networks normalise their features before each cost volume
            # (normalize_features, UFlow's): at equal steps on kitti_like, EPE-noc 3.36 / 3.19
            # (seeds 0 / 1; 3.41 seed 2) against 3.62 / 4.22 without, at the same step time
            # (benchmarks/README.md, "Stage-1 levers by steps on kitti_like (session 14)").
            stage1 = StageConfig(
                1600, (Phase(0, 208, 64, 8), Phase(800, 416, 128, 4)), lr=1e-3,
                warmup_steps=20, val_every=320, checkpoint_every=100, cooldown_steps=600)
            # Stages 2 and 3 validate less often than before (300 / 500 steps): a stage-3
            # validation (alignment and mask included) takes ~10 s on an AVX2 laptop, and a plan
            # keeps the number of validations, so each one is a share of the 10 minutes.
            # Stage 2 cools down over its last third as stage 1 does: at a constant rate its
            # validation D1-all swung by 0.1-0.35 between neighbouring validations near the end
            # of a 10-minute run (benchmarks/README.md, "rigid depth gate").
            # The rigid terms move the depth only where the rigid flow already explains the pair
            # within 10 % of the optical flow (pose_rivals_flow): the paper's ungated rigid term
            # pulls the depth towards whatever fits MotionNet's still-wrong pose (RESULTS.md,
            # claim 4). Stage 2 runs at the full size from its first step: a 208 x 64 phase
            # first was slower per second of training. benchmarks/README.md, "Stage 2: the depth
            # gate against the flow": at 480 steps D1-all 20.4 % gated against 27.7 % ungated;
            # planned to 10 minutes, best D1-all 20.3 % at the full size against 21.9 % with a
            # 208 x 64 phase first (0.28 against 0.52 after ~140 steps).
            # PWC-Disp starts as the stage-1 PWC-Flow restricted to horizontal matching
            # (disp_pyramid_init="flow_net"): started at random, it learnt the layout from the
            # left image and ignored the right one (its output moved by 0.04 px on average when
            # the right image was replaced by the left); started as a matcher, Stereo-only reached
            # validation D1-all 11.3 % at step 150 against 30.0 % (benchmarks/README.md,
            # "PWC-Disp ignores the right image").
            stage2 = _single(1500, 416, 128, 4, lr=2e-4, warmup_steps=50, val_every=300,
                             checkpoint_every=100, cooldown_steps=500)
            # Stage 3 warms up over its first 30 %: its fresh Adam at 1e-4, after stage 2 cooled
            # to 2e-5, first threw the depth off (demo: D1-all 0.28 -> 0.46 in 14 steps); with
            # the long warm-up the stage beat its start from step 30 of 60 instead of step 60
            # (benchmarks/README.md, "Stage 3's start").
            stage3 = _single(1000, 416, 128, 4, lr=1e-4, warmup_steps=300, val_every=500,
                             checkpoint_every=100)
            return cls(name="tutorial", size=(416, 128), networks="tutorial", stage1=stage1,
                       stage2=stage2, stage3=stage3, loss=LossConfig.original(),
                       flow_both_directions=True, bf16=False, bf16_stages=(1,),
                       channels_last=True, time_swap_stages=(1,), stage_minutes=(10.0, 10.0, 10.0),
                       rigid_depth_gate="pose_rivals_flow", disp_pyramid_init="flow_net",
                       normalize_features=True)
        raise ValueError(f"unknown training preset {name!r}; expected one of {TRAIN_PRESETS}")


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """A plain dict (numbers, strings, bools, None, tuples, lists, dicts) of ``config``."""
    return asdict(config)


def _stage_from_dict(d: Mapping[str, Any]) -> StageConfig:
    d = dict(d)
    d["phases"] = tuple(Phase(**p) if isinstance(p, Mapping) else Phase(*p) for p in d["phases"])
    return StageConfig(**d)


def config_from_dict(d: Mapping[str, Any]) -> TrainConfig:
    """The inverse of :func:`config_to_dict`.

    Raises:
        ValueError: a key is missing or unknown (the message names it).
    """
    names = {f.name for f in fields(TrainConfig)}
    unknown = set(d) - names
    if unknown:
        raise ValueError(f"training config: unknown keys {sorted(unknown)}")
    try:
        values = dict(d)
        values["size"] = tuple(values["size"])
        for s in STAGES:
            values[f"stage{s}"] = _stage_from_dict(values[f"stage{s}"])
        if "loss" in values:
            values["loss"] = LossConfig(**values["loss"])
        return TrainConfig(**values)
    except (KeyError, TypeError) as e:
        raise ValueError(f"training config: {e}") from None


def load_config(name_or_path: str) -> TrainConfig:
    """A preset by name (:data:`TRAIN_PRESETS`) or a JSON file of :func:`config_to_dict` (as every
    run writes to ``RUN/stageN/config.json``).

    Raises:
        ValueError: neither a preset nor a readable JSON config (the message names it).
    """
    if name_or_path in TRAIN_PRESETS:
        return TrainConfig.preset(name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(f"{name_or_path}: neither a training preset {TRAIN_PRESETS} nor a JSON "
                         f"config file")
    try:
        return config_from_dict(json.loads(path.read_text()))
    except (json.JSONDecodeError, ValueError) as e:
        raise ValueError(f"{path}: not a training config ({e})") from None
