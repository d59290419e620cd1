"""Configuration of a training run (paper, "Training Details"): one dataclass tree.

:class:`TrainConfig` has seven groups, each a frozen dataclass; every field is reachable by its
dotted path (:mod:`udf_lib.config_paths`) in a JSON file, on the command line (``udf train --set
loss.lambda_sm=5``) and in ``udf config show``:

* ``data`` (:class:`DataConfig`): input size, training split, the paper's augmentations;
* ``networks`` (:class:`NetworksConfig`): the three networks' configurations;
* ``loss`` (:class:`~udf_lib.losses.LossConfig`): the paper's weights, and where the original
  code differs from the paper;
* ``alignment`` (:class:`AlignmentConfig`): the rigid alignment module's region rule and rounds;
* ``schedule`` (:class:`ScheduleConfig`): each stage's steps, learning rate and curriculum;
* ``runtime`` (:class:`RuntimeConfig`): seed, bf16, memory format, non-finite guard;
* ``options`` (:class:`OptionsConfig`): the training options beyond the paper, all off in the
  ``paper`` preset (:mod:`udf_lib.train.options` applies them).

Two presets (:meth:`TrainConfig.preset`): ``paper`` is exactly the paper's recipe (832 x 256,
Adam at a constant 1e-4, batch 4, about 200K iterations per stage, validation and a checkpoint
every 2500, the paper split of KITTI raw). ``tutorial`` is the same method sized for a 2-core
laptop CPU, written as its differences from ``paper`` (:data:`TUTORIAL_CHANGES`; ``udf config
diff paper tutorial`` prints them).

Configs convert to plain dicts (:func:`config_to_dict`, :func:`config_from_dict`) so that they
live inside checkpoints that load with ``torch.load(weights_only=True)``; the flat dicts of
older runs and of the shipped checkpoints are read too (:mod:`udf_lib.config_upgrade`).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping, Optional

from .alignment import SELECTIONS, check_iterations
from .config_paths import ConfigError, build, set_path, to_plain
from .config_upgrade import upgrade_config_dict
from .data.splits import TRAIN_SPLITS
from .losses import LossConfig
from .models.config import MotionNetConfig, PWCDispConfig, PWCFlowConfig
from .schedule import Phase, StageConfig

__all__ = ["Phase", "StageConfig", "DataConfig", "NetworksConfig", "AlignmentConfig",
           "ScheduleConfig", "RuntimeConfig", "OptionsConfig", "TrainConfig", "TRAIN_PRESETS",
           "TUTORIAL_CHANGES", "STAGES", "VAL_METRICS", "config_to_dict", "config_from_dict",
           "load_config"]

#: The preset names of :meth:`TrainConfig.preset`.
TRAIN_PRESETS = ("paper", "tutorial")
#: The stages: 1 flow, 2 disparity + pose (flow frozen), 3 everything.
STAGES = (1, 2, 3)
#: Validation score of each stage (lower is better), as the paper's tables rank methods: stage 1
#: the flow's EPE on non-occluded pixels; stage 2 the disparity outlier rate D1-all; stage 3 the
#: sum of the two KITTI headline outlier rates Fl-all + D1-all.
VAL_METRICS: Mapping[int, tuple[str, ...]] = {1: ("flow.epe_noc",), 2: ("disp.d1_all",),
                                             3: ("flow.fl_all", "disp.d1_all")}


def _stages(values: tuple[int, ...], name: str) -> tuple[int, ...]:
    stages = tuple(int(s) for s in values)
    if not set(stages) <= set(STAGES):
        raise ValueError(f"{name} must be among {STAGES}, got {stages}")
    return stages


@dataclass(frozen=True)
class DataConfig:
    """What the networks see.

    Attributes:
        size: ``(W, H)`` of validation and of the last curriculum phase (multiples of 8).
        split: the training frames of the data folder
            (:func:`udf_lib.data.datasets.training_pairs`): ``"all"`` drives, ``"paper"``
            without the raw drives that hold a KITTI 2015 training frame, ``"odometry"``
            sequences 00-08, ``"frames"`` every consecutive pair of a plain folder of stereo
            frames (the user's own, or a video's; ``udf train`` picks it for such a folder).
        augment: the paper's left-right mirror swap and time-order swap, each with p = 0.5.
        time_swap_stages: the stages whose augmentation includes the time-order swap (paper:
            all).
        standing: the share of training items made a standing camera in a static scene, the
            second stereo pair a copy of the first (zero flow, pose and rigid flow;
            :func:`~udf_lib.data.datasets.training.standing_pair`); udf's option beyond the
            paper (0: off).
        calib: split ``"frames"``: the camera's KITTI calibration file (``calib_cam_to_cam.txt``
            or ``calib.txt``, at the frames' resolution; an absolute path), or None.
        fx: split ``"frames"``: instead of ``calib``, the focal length in pixels of the frames
            (principal point at the image centre), with ``baseline``; or None.
        baseline: the stereo baseline in metres, with ``fx``; or None.
    """

    size: tuple[int, int]
    split: str = "all"
    augment: bool = True
    time_swap_stages: tuple[int, ...] = (1, 2, 3)
    standing: float = 0.0
    calib: Optional[str] = None
    fx: Optional[float] = None
    baseline: Optional[float] = None

    def __post_init__(self) -> None:
        w, h = self.size
        if w % 8 or h % 8 or w < 8 or h < 8:
            raise ValueError(f"data.size must be multiples of 8, got {self.size}")
        object.__setattr__(self, "size", (int(w), int(h)))
        object.__setattr__(self, "time_swap_stages",
                           _stages(self.time_swap_stages, "data.time_swap_stages"))
        if self.split not in TRAIN_SPLITS:
            raise ValueError(f"data.split must be one of {TRAIN_SPLITS}, got {self.split!r}")
        if not 0.0 <= self.standing < 1.0:
            raise ValueError(f"data.standing must be a probability in [0, 1), got "
                             f"{self.standing!r}")
        if self.calib is not None and not str(self.calib).strip():
            raise ValueError("data.calib must be a calibration file or null, got ''")
        for name in ("fx", "baseline"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"data.{name} must be a positive number or null, got {value!r}")

    def camera(self) -> dict[str, Any]:
        """``calib``, ``fx``, ``baseline`` as keyword arguments of
        :func:`udf_lib.data.datasets.training_pairs`."""
        return {"calib": self.calib, "fx": self.fx, "baseline": self.baseline}


@dataclass(frozen=True)
class NetworksConfig:
    """The three networks (:mod:`udf_lib.models.config` documents every field).

    Attributes:
        flow: PWC-Flow; disp: PWC-Disp; pose: MotionNet.
    """

    flow: PWCFlowConfig
    disp: PWCDispConfig
    pose: MotionNetConfig

    @classmethod
    def preset(cls, name: str, width: Optional[float] = None,
               normalize_features: bool = False) -> "NetworksConfig":
        """The ``paper`` or ``tutorial`` networks; ``width`` replaces every channel multiplier
        (tests and benchmarks use small ones), ``normalize_features`` is set on both PWCs."""
        size = {} if width is None else {"width": width}
        pwc = dict(size, normalize_features=True) if normalize_features else size
        return cls(replace(PWCFlowConfig.preset(name), **pwc),
                   replace(PWCDispConfig.preset(name), **pwc),
                   replace(MotionNetConfig.preset(name), **size))


@dataclass(frozen=True)
class AlignmentConfig:
    """The rigid alignment module in stage 3, validation and evaluation.

    Attributes:
        selection: the region rule (:data:`udf_lib.alignment.SELECTIONS`: ``"paper"``,
            ``"original"``, or ``"relative"``, ranked by the distance relative to the depth).
        iterations: how many times it chooses its region and transform (1: the paper; ``k >
            1`` chooses ``R`` again with the pose refined so far).
    """

    selection: str = "paper"
    iterations: int = 1

    def __post_init__(self) -> None:
        check_iterations(self.iterations, "alignment.iterations")
        if self.selection not in SELECTIONS:
            raise ValueError(f"alignment.selection must be one of {SELECTIONS}, got "
                             f"{self.selection!r}")


@dataclass(frozen=True)
class ScheduleConfig:
    """The three stages' schedules.

    Attributes:
        stage1, stage2, stage3: :class:`StageConfig` (steps, learning rate, warm-up,
            cool-down, curriculum, validation and checkpoint intervals).
        stage_minutes: the class-time budget of each stage, or None (the paper: steps only).
            ``udf train`` plans each stage to it on the machine at hand (:mod:`udf_lib.budget`):
            the schedule keeps its shape and shrinks where a step is slower than the recipe
            assumes; it never grows. ``--minutes`` overrides it.
    """

    stage1: StageConfig
    stage2: StageConfig
    stage3: StageConfig
    stage_minutes: Optional[tuple[float, float, float]] = None

    def __post_init__(self) -> None:
        if self.stage_minutes is not None:
            minutes = tuple(float(m) for m in self.stage_minutes)
            if len(minutes) != 3 or not all(m > 0 for m in minutes):
                raise ValueError(f"schedule.stage_minutes must be three positive numbers "
                                 f"(stages 1, 2, 3) or null, got {self.stage_minutes!r}")
            object.__setattr__(self, "stage_minutes", minutes)


@dataclass(frozen=True)
class RuntimeConfig:
    """How the run computes; none of it is the method.

    Attributes:
        seed: seeds the initial weights, the data order and the augmentations.
        bf16: run the networks under bfloat16 autocast in every stage (losses stay float32).
        bf16_stages: stages under bf16 autocast where the device has native bf16 matrix units
            (CUDA; CPUs with AVX512-BF16 or AMX) even when ``bf16`` is off.
        channels_last: the networks' weights and the images in channels-last memory format
            (same numbers to float rounding, faster convolutions on CPUs).
        max_nonfinite: stop after this many consecutive non-finite losses (each is skipped).
    """

    seed: int = 0
    bf16: bool = False
    bf16_stages: tuple[int, ...] = ()
    channels_last: bool = False
    max_nonfinite: int = 20

    def __post_init__(self) -> None:
        object.__setattr__(self, "bf16_stages", _stages(self.bf16_stages, "runtime.bf16_stages"))
        if self.seed < 0:
            raise ValueError(f"runtime.seed must be >= 0, got {self.seed}")
        if self.max_nonfinite < 1:
            raise ValueError(f"runtime.max_nonfinite must be >= 1, got {self.max_nonfinite}")


@dataclass(frozen=True)
class OptionsConfig:
    """The training options beyond the paper (all off: the paper). What each was measured to
    do: ``benchmarks/README.md``, "Options tried and what they did".

    Attributes:
        flow_both_directions: stage 1 also scores ``F21`` (frames swapped, ``O2`` from ``F12``).
        stage3_flow_backward: stage 3 does the same (nothing else trains the ``F21`` of ``O1``).
        census_weight: weight of a census photometric term on the flow (UnFlow), stages 1, 3.
        stereo_census_weight: the same on the two stereo reconstructions, stages 2, 3.
        lambda_move: weight of ``l_opt-ph^M = Psi(L1, L~1, O1 M1)``, the flow's photometric
            error on the moving region alone, stage 3.
        rigid_depth_gate: the rigid terms move the depth only for the samples whose rigid flow
            reconstructs frame 1 within 10 % of the optical flow
            (:func:`udf_lib.train.options.pose_rivals_flow`), stages 2 and 3; logged as
            ``depth_gate``.
        disp_from_flow: stage 2 starts PWC-Disp as the stage-1 PWC-Flow restricted to
            horizontal matching (:func:`udf_lib.models.pwc_disp.init_from_flow`); the paper
            starts it at random.
        photometric_augment: brightness, contrast, gamma, colour and noise on the four images
            (:mod:`udf_lib.data.augment`; commented out in the original code).
    """

    flow_both_directions: bool = False
    stage3_flow_backward: bool = False
    census_weight: float = 0.0
    stereo_census_weight: float = 0.0
    lambda_move: float = 0.0
    rigid_depth_gate: bool = False
    disp_from_flow: bool = False
    photometric_augment: bool = False

    def __post_init__(self) -> None:
        for name in ("census_weight", "stereo_census_weight", "lambda_move"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"options.{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs besides the data folders (see the module docstring).

    Attributes:
        name: the preset this config came from (informative; names the predictors in tables).
        data, networks, loss, alignment, schedule, runtime, options: the groups.
    """

    name: str
    data: DataConfig
    networks: NetworksConfig
    schedule: ScheduleConfig
    loss: LossConfig = field(default_factory=LossConfig)
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    options: OptionsConfig = field(default_factory=OptionsConfig)

    def uses_bf16(self, stage: int, native: bool = True) -> bool:
        """Whether ``stage`` runs its networks under bfloat16 autocast: always with
        ``runtime.bf16``; for the stages in ``runtime.bf16_stages`` only where the device has
        ``native`` bf16 matrix units (:func:`udf_lib.train.native_bf16`)."""
        return self.runtime.bf16 or (native and stage in self.runtime.bf16_stages)

    def stage(self, stage: int) -> StageConfig:
        """The schedule of stage 1, 2 or 3."""
        if stage not in STAGES:
            raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
        return getattr(self.schedule, f"stage{stage}")

    def with_stage(self, stage: int, **changes: Any) -> "TrainConfig":
        """A copy with fields of one stage's :class:`StageConfig` replaced."""
        schedule = replace(self.schedule, **{f"stage{stage}": replace(self.stage(stage),
                                                                      **changes)})
        return replace(self, schedule=schedule)

    def set(self, path: str, value: Any) -> "TrainConfig":
        """A copy with the field at dotted ``path`` set to ``value`` (plain JSON values or a
        dataclass; :func:`udf_lib.config_paths.set_path`).

        Raises:
            udf_lib.config_paths.ConfigError: an unknown path or a value of the wrong type.
        """
        return set_path(self, path, value)

    def scaled_schedule(self, factor: float | tuple[float, float, float]) -> "TrainConfig":
        """A copy with every stage's steps, phase starts, warm-up and intervals times
        ``factor`` (at least 1 step): the same recipe, shorter or longer. A tuple gives one
        factor per stage (1, 2, 3)."""
        factors = tuple(factor) if isinstance(factor, (tuple, list)) else (factor,) * 3
        if len(factors) != 3 or not all(f > 0 for f in factors):
            raise ValueError(f"scaled_schedule: factor must be > 0, or three of them (one per "
                             f"stage), got {factor!r}")
        scaled = {f"stage{s}": _scale_stage(self.stage(s), f) for s, f in zip(STAGES, factors)}
        return replace(self, schedule=replace(self.schedule, **scaled))

    @classmethod
    def preset(cls, name: str) -> "TrainConfig":
        """``"paper"`` or ``"tutorial"`` (see the module docstring)."""
        if name == "paper":
            stage = StageConfig(200_000, (Phase(0, 832, 256, 4),))
            return cls(name="paper", data=DataConfig(size=(832, 256), split="paper"),
                       networks=NetworksConfig.preset("paper"),
                       schedule=ScheduleConfig(stage, stage, stage))
        if name == "tutorial":
            config = cls.preset("paper")
            for path, value in TUTORIAL_CHANGES.items():
                config = config.set(path, value)
            return config
        raise ValueError(f"unknown training preset {name!r}; expected one of {TRAIN_PRESETS}")


def _scale_stage(s: StageConfig, factor: float) -> StageConfig:
    """``s`` with its steps, phase starts, warm-up, cool-down and intervals times ``factor``."""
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


#: The tutorial preset as its differences from the paper preset, applied in order. Why each:
#: ``benchmarks/README.md``, "Options tried and what they did".
#:
#: * 416 x 128, the tutorial networks (width 0.375, five levels, He initialisation, centred
#:   and normalised features) and the original code's loss choices (:meth:`LossConfig.original`:
#:   its flow smoothness is 1/40 of the paper's formula taken literally);
#: * stage 1: 208 x 64 in batches of 8 for the first half, then 416 x 128; lr 1e-3 with a
#:   20-step warm-up and a linear cool-down; the loss on both flow directions;
#: * stage 2: the full size from its first step, lr 2e-4 with a cool-down over its last third;
#:   PWC-Disp started from the stage-1 PWC-Flow; the rigid terms' depth gradient gated;
#: * stage 3: a warm-up over its first 30 % (its fresh Adam at 1e-4 otherwise threw the depth
#:   off after stage 2 cooled to 2e-5);
#: * each stage planned to 10 minutes on the machine at hand; the time-order swap in stage 1
#:   only (with it, the photometric rigid loss's gradient on MotionNet's translation averages
#:   to zero); bf16 in stage 1 where the CPU has bf16 units; channels-last memory.
TUTORIAL_CHANGES: Mapping[str, Any] = {
    "name": "tutorial",
    "data.size": (416, 128),
    "data.split": "all",
    "data.time_swap_stages": (1,),
    "networks": NetworksConfig.preset("tutorial", normalize_features=True),
    "loss": LossConfig.original(),
    "schedule.stage1": StageConfig(1600, (Phase(0, 208, 64, 8), Phase(800, 416, 128, 4)),
                                   lr=1e-3, warmup_steps=20, val_every=320,
                                   checkpoint_every=100, cooldown_steps=600),
    "schedule.stage2": StageConfig(1500, (Phase(0, 416, 128, 4),), lr=2e-4, warmup_steps=50,
                                   val_every=300, checkpoint_every=100, cooldown_steps=500),
    "schedule.stage3": StageConfig(1000, (Phase(0, 416, 128, 4),), lr=1e-4, warmup_steps=300,
                                   val_every=500, checkpoint_every=100),
    "schedule.stage_minutes": (10.0, 10.0, 10.0),
    "runtime.bf16_stages": (1,),
    "runtime.channels_last": True,
    "options.flow_both_directions": True,
    "options.rigid_depth_gate": True,
    "options.disp_from_flow": True,
}


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """A plain nested dict (numbers, strings, bools, None, lists, dicts) of ``config``."""
    return to_plain(config)


def config_from_dict(d: Mapping[str, Any]) -> TrainConfig:
    """The inverse of :func:`config_to_dict`; also reads the flat dicts of older runs and of
    the shipped checkpoints (:func:`udf_lib.config_upgrade.upgrade_config_dict`).

    Raises:
        ValueError: a key is missing or unknown, or a value has the wrong type (the message
            names it).
    """
    try:
        return build(TrainConfig, upgrade_config_dict(d))
    except (ConfigError, ValueError) as e:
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
