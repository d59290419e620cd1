"""The three training stages of the paper ("Training Details"), checkpoints, resume and DDP.

One training step reads as the paper's Figure 2, stage by stage, in
:mod:`~udf_lib.train.objective` (:func:`compute_stage_loss`). Then Adam (``beta = (0.9,
0.999)``) takes a step on the stage's trainable networks (:func:`train_step`). :func:`run_stage`
runs one stage from a run folder ``RUN/stageN/``:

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

Data order (:mod:`~udf_lib.train.step`): a saved position in a seeded endless stream, so a
resumed run sees exactly the batches the uninterrupted run would have seen. Under ``torchrun``
(:mod:`~udf_lib.train.distributed`) rank 0 alone validates, logs and writes checkpoints.

A non-finite loss skips the step (no update, in every process), is counted and logged; after
``max_nonfinite`` consecutive ones the stage stops with :class:`NonFiniteLossError`.

The package, in the order of a step's journey:

* :mod:`~udf_lib.train.objective`: the loss of one step (Figure 2) and what each stage trains;
* :mod:`~udf_lib.train.step`: the optimizer step, the data order, the RNG state;
* :mod:`~udf_lib.train.validation`: validation metrics, the ``best.pt`` score, diagnostics;
* :mod:`~udf_lib.train.records`: checkpoint contents, CSV logs (and their reader,
  :func:`read_log`), TensorBoard;
* :mod:`~udf_lib.train.distributed`: ``torchrun`` processes;
* :mod:`~udf_lib.train.planning`: a stage planned to a time budget;
* :mod:`~udf_lib.train.start`: where a stage starts (resumed, from the previous stage, fresh),
  and the inputs checked before a run writes anything (:func:`check_inputs`);
* :mod:`~udf_lib.train.loop`: :func:`run_stage` and :func:`run_all`.
"""
from __future__ import annotations

from ..checkpoints import (CHECKPOINT_FORMAT, CheckpointError, find_checkpoint, load_checkpoint,
                           networks_from_checkpoint, save_checkpoint)
from ..models.networks import Networks, build_networks
from ..train_config import STAGES
from .distributed import Distributed, init_distributed, shutdown_distributed
from .loop import NonFiniteLossError, StageResult, run_all, run_stage
from .objective import (StageObjective, compute_stage_loss, native_bf16, set_trainable,
                        trainable_networks)
from .planning import measure_stage, plan_stage
from .records import read_log
from .start import check_inputs
from .step import (StepResult, load_batch, make_optimizer, rng_state, set_rng_state,
                   stream_items, train_step)
from .validation import diagnosis_line, validate, validation_score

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
    "STAGES",
    "Distributed",
    "init_distributed",
    "shutdown_distributed",
    "measure_stage",
    "plan_stage",
    "native_bf16",
    "diagnosis_line",
    "read_log",
    "check_inputs",
]
