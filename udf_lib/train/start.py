"""Where a stage starts (:func:`stage_start`): its folder prepared (:func:`prepare_folder`), and
its networks resumed from its own ``last.pt``, restored from the previous stage's checkpoint
(or ``init``), or fresh. :func:`check_inputs` refuses, before anything is written, the data,
validation folder and start checkpoints that the stages would refuse once running.

Stage 2 restores only the flow network (disparity and pose start from scratch, as the
original); stage 3 restores all three networks but not the optimizer. Stage 1 with an ``init``
continues training a flow network with a fresh optimizer (ablations).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence, Union

from ..checkpoints import CheckpointError, load_checkpoint, networks_from_checkpoint
from ..data.datasets import DatasetError, Kitti2015Eval, training_pairs
from ..folders import check_complete, remove_stale_temps
from ..models.networks import Networks, build_networks
from ..models.pwc_disp import init_from_flow
from ..train_config import TrainConfig
from .distributed import Distributed, barrier

__all__ = ["prepare_folder", "stage_start", "check_inputs"]

PathLike = Union[str, os.PathLike]


def prepare_folder(folder: Path, env: Distributed) -> Path:
    """``folder`` created (rank 0, without the temporary files of saves a kill interrupted),
    once every process has got here."""
    if env.is_main:
        folder.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(folder)   # of saves a kill interrupted (before anything is written)
    barrier(env)
    return folder


def check_inputs(config: TrainConfig, data: PathLike | None, val: PathLike | None, out: PathLike,
                 stages: Sequence[int], init: PathLike | None = None, resume: bool = False
                 ) -> None:
    """Refuse what :func:`~udf_lib.train.run_stage` would refuse only once it runs, reading
    folder listings and checkpoint headers: the training folder ``data`` (None: not checked,
    e.g. a video decoded later) for ``config.data.split`` and camera, the kitti2015-layout
    validation folder ``val`` (None: none), and the checkpoint the first of ``stages`` starts
    from (``init``, else the previous stage's ``best.pt`` / ``last.pt`` in ``out``) unless it
    resumes its own ``last.pt`` or the previous stage is trained in this call.

    Raises:
        DatasetError: a data or validation folder that is missing or not in its layout, or
            holds no frames.
        CheckpointError: a start checkpoint that is missing or lacks the stage's networks.
    """
    if data is not None:
        training_pairs(data, config.data.split, config.data.size, **config.data.camera())
    if val is not None and len(Kitti2015Eval(val, config.data.size)) == 0:
        raise DatasetError(f"{val}: no validation frames (kitti2015 layout: image_2/"
                           f"NNNNNN_10.png ...)")
    out, first = Path(out), stages[0]
    if resume and (out / f"stage{first}" / "last.pt").exists():
        return
    if init is not None or first > 1:
        _start_checkpoint(first, init if init is not None else _previous(out, first))


def _previous(out: Path, stage: int) -> Path:
    """The checkpoint ``stage`` starts from by default: the previous stage's ``best.pt``,
    else its ``last.pt``; that stage must have ended (:func:`~udf_lib.folders.check_complete`:
    one that was killed is resumed first)."""
    check_complete(out / f"stage{stage - 1}")
    best = out / f"stage{stage - 1}" / "best.pt"
    return best if best.exists() else out / f"stage{stage - 1}" / "last.pt"


def stage_start(stage: int, config: TrainConfig, out: Path, init: PathLike | None,
                resume: bool
                ) -> tuple[Networks, dict[str, Any] | None, TrainConfig, tuple[str, ...]]:
    """Networks (and the checkpoint to resume from) at the start of a stage, the config (on
    resume: the checkpoint's), and the names of the networks restored from the ``init``
    checkpoint (default: the previous stage's ``best.pt``, else its ``last.pt``).

    Raises:
        CheckpointError: an exported ``last.pt`` to resume, a missing ``init``, or one without
            the networks the stage restores or whose networks do not fit ``config``.
    """
    last = out / f"stage{stage}" / "last.pt"
    if resume and last.exists():
        return _resumed(last)
    nets = build_networks(config, seed=config.runtime.seed + stage)
    if stage <= 1 and init is None:
        return nets, None, config, ()
    names = _restore(nets, stage, config, _previous(out, stage) if init is None else init)
    if stage == 2 and config.options.disp_from_flow:
        init_from_flow(nets.disp, nets.flow)
    return nets, None, config, names


def _resumed(last: Path) -> tuple[Networks, dict[str, Any], TrainConfig, tuple[str, ...]]:
    """The networks, checkpoint and config of the training checkpoint ``last``."""
    ckpt = load_checkpoint(last)
    if ckpt.get("exported") or "optimizer" not in ckpt:
        raise CheckpointError(f"{last}: an exported checkpoint (udf export: no optimizer, "
                              f"RNG state or data position) cannot be resumed; resume from "
                              f"the training checkpoint, or start this stage afresh from it "
                              f"(--init {last}, another --out)")
    nets, config = networks_from_checkpoint(ckpt)
    return nets, ckpt, config, ()


def _start_checkpoint(stage: int, init: PathLike) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The checkpoint ``init`` that ``stage`` starts from, and the names of the networks it
    restores from it (stages 1 and 2: flow; stage 3: all three), checked to be there."""
    if not Path(init).is_file():
        raise CheckpointError(f"{init}: stage {stage} starts from a stage-{max(stage - 1, 1)} "
                              f"checkpoint; train stage {max(stage - 1, 1)} first or pass "
                              f"init (udf train --init)")
    prev = load_checkpoint(init)
    names = ("flow",) if stage < 3 else ("flow", "disp", "pose")
    absent = [n for n in names if not prev["models"][n]]   # an export keeps the trained
    if absent:
        raise CheckpointError(
            f"{init}: holds no {' or '.join(absent)} network (an export of a "
            f"stage-{prev['stage']} checkpoint, trained: {', '.join(prev['trained'])}); "
            f"stage {stage} starts from a stage-{stage - 1} checkpoint: train stage "
            f"{stage - 1} first or pass its best.pt as --init")
    return prev, names


def _restore(nets: Networks, stage: int, config: TrainConfig, init: PathLike
             ) -> tuple[str, ...]:
    """Load the networks ``stage`` restores (:func:`_start_checkpoint`) from the checkpoint
    ``init`` into ``nets``; their names."""
    prev, names = _start_checkpoint(stage, init)
    for name in names:
        try:
            getattr(nets, name).load_state_dict(prev["models"][name])
        except RuntimeError as e:
            raise CheckpointError(f"{init}: its {name} network does not fit the config "
                                  f"{config.name!r} ({str(e).splitlines()[0]})") from None
    return names
