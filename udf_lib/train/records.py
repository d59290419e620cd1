"""What a stage writes as it runs, and the one reader of its logs: the checkpoint dictionary
(:func:`checkpoint_dict`); the CSV logs ``log.csv`` and ``val.csv``, which a resumed run
continues without duplicate steps, TensorBoard events and the progress bar
(:class:`StageLog`); :func:`read_log` reads the logs back (the demo's report, the notebooks,
the experiments and the benchmarks).
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any, Mapping, Union

import torch
from tqdm.auto import tqdm

from ..checkpoints import CHECKPOINT_FORMAT
from ..models.networks import TRAINED, Networks
from ..fileio import atomic_write_bytes
from ..train_config import Phase, TrainConfig, config_to_dict
from .step import rng_state

__all__ = ["checkpoint_dict", "StageLog", "read_log"]

PathLike = Union[str, os.PathLike]


def checkpoint_dict(nets: Networks, optimizer: torch.optim.Optimizer, config: TrainConfig,
                    stage: int, step: int, position: int, best: dict[str, Any],
                    nonfinite: int, elapsed: float, finished: bool) -> dict[str, Any]:
    """The checkpoint of a stage at ``step`` (``position``: items of the data stream consumed,
    ``nonfinite``: skipped steps, ``elapsed``: training seconds), as plain tensors and values
    for :func:`~udf_lib.checkpoints.save_checkpoint`."""
    return {
        "format": CHECKPOINT_FORMAT,
        "stage": stage,
        "step": step,
        "position": position,
        "finished": finished,
        "trained": sorted({n for s in range(1, stage + 1) for n in TRAINED[s]}),
        "models": {n: getattr(nets, n).state_dict() for n in ("flow", "disp", "pose")},
        "optimizer": optimizer.state_dict(),
        "rng": rng_state(),
        "config": config_to_dict(config),
        "best": dict(best),
        "nonfinite": nonfinite,
        "elapsed_s": elapsed,
    }


def _read_rows(path: PathLike) -> tuple[list[str], list[dict[str, str]], int]:
    """The column names and the complete rows of a CSV log as written (strings, ``""`` in a
    column the row left empty), and how many damaged rows followed them (cut off by a killed
    write: no line end, or another count of cells than the header); ``([], [], 0)`` where
    there is no file."""
    if not os.path.exists(path):
        return [], [], 0
    with open(path, newline="") as f:
        text = f.read()
    records = list(csv.reader(io.StringIO(text)))
    if not records:
        return [], [], 0
    cut = not text.endswith(("\n", "\r"))
    fields, records = records[0], records[1:]
    if cut and not records:      # the header itself cut off
        return [], [], 1
    complete = len(records) - cut
    for i, record in enumerate(records[:complete]):
        if len(record) != len(fields):
            complete = i
            break
    rows = [dict(zip(fields, record)) for record in records[:complete]]
    return fields, rows, len(records) - complete


def read_log(path: PathLike) -> list[dict[str, float]]:
    """Every row of a stage's CSV log as a dict of floats, without the columns the row left
    empty; ``[]`` where there is no file.

    ``log.csv`` has a row per step: ``step``, ``epoch``, ``samples`` (items of the data stream
    so far), ``lr``, ``width`` and ``height`` (px), ``batch``, ``step_s`` and ``elapsed_s``
    (seconds), ``skipped`` (1: a non-finite loss) and every loss term of the stage;
    ``val.csv`` a row per validation: ``step`` and the metrics
    (:func:`~udf_lib.train.validation.validate`). A row a killed write cut off is left out."""
    return [{k: float(v) for k, v in row.items() if v != ""} for row in _read_rows(path)[1]]


class _CsvLog:
    """A CSV file with one row per call; the header comes from the first row's keys. Opening an
    existing log keeps only the complete rows with ``step <= keep_until`` (rewritten
    atomically), so a resumed run continues the curve without duplicate steps; ``repaired``
    then says where a damaged log (a row cut off by a killed write) was cut back to its last
    complete row, else it is None."""

    def __init__(self, path: Path, keep_until: int) -> None:
        self.path = path
        self.fields: list[str] | None = None
        self.repaired: str | None = None
        if path.exists():
            fields, rows, damaged = _read_rows(path)
            self.fields = fields or None
            rows = [r for r in rows if int(r["step"]) <= keep_until]
            if damaged:
                last = f"step {rows[-1]['step']}" if rows else "its start"
                self.repaired = (f"{path}: {damaged} damaged row(s) at the end (cut off by an "
                                 f"interrupted write) removed; the log continues after {last}")
            buf = io.StringIO()
            if self.fields:
                writer = csv.DictWriter(buf, self.fields)
                writer.writeheader()
                writer.writerows(rows)
            atomic_write_bytes(path, buf.getvalue().encode())
        self._file = open(path, "a", newline="")

    def write(self, row: Mapping[str, Any]) -> None:
        """Append ``row`` (flushed at once); a key the header lacks is dropped, a column the
        row lacks is left empty."""
        if self.fields is None:
            self.fields = list(row)
            csv.DictWriter(self._file, self.fields).writeheader()
        csv.DictWriter(self._file, self.fields, extrasaction="ignore").writerow(
            {k: row.get(k, "") for k in self.fields})
        self._file.flush()

    def close(self) -> None:
        """Close the file."""
        self._file.close()


def _tensorboard(folder: Path) -> Any:
    """A ``SummaryWriter`` when ``tensorboard`` is installed, else None."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(folder / "tensorboard"))


class StageLog:
    """What a stage shows and writes as it trains (where ``main``, rank 0; the other processes
    write nothing): ``log.csv`` (a row per step), ``val.csv`` (a row per validation, where the
    stage ``validates``), TensorBoard scalars where it is installed, the progress bar
    (``progress``) and messages. A resumed run (from ``step``) keeps the rows up to ``step``."""

    def __init__(self, folder: Path, stage: int, steps: int, step: int, main: bool,
                 validates: bool, progress: bool) -> None:
        self.main = main
        self.bar = tqdm(total=steps, initial=step, desc=f"stage {stage}", unit="step",
                        disable=not (progress and main), dynamic_ncols=True)
        self.train = _CsvLog(folder / "log.csv", step) if main else None
        self.val = _CsvLog(folder / "val.csv", step) if main and validates else None
        self.board = _tensorboard(folder) if main else None
        for log in (self.train, self.val):
            if log is not None and log.repaired:
                self.write(log.repaired)

    def write(self, message: str) -> None:
        """A message beside the progress bar (rank 0)."""
        if self.main:
            self.bar.write(message)

    def step(self, row: Mapping[str, Any], terms: Mapping[str, float], phase: Phase,
             seconds: float) -> None:
        """A step's ``log.csv`` row (its ``step`` among the keys), its loss ``terms`` as
        scalars, and the bar (the loss, ``phase``'s size, samples per second of the step's
        ``seconds``)."""
        if not self.main:
            return
        self.train.write(row)
        self.scalars("train", terms, row["step"])
        self.bar.set_postfix(loss=f"{terms.get('total', float('nan')):.4f}",
                             px=f"{phase.width}x{phase.height}",
                             samples_s=f"{phase.batch_size / max(seconds, 1e-9):.1f}")
        self.bar.update(1)

    def validation(self, step: int, metrics: Mapping[str, float]) -> None:
        """A validation's ``val.csv`` row and scalars."""
        self.val.write({"step": step, **metrics})
        self.scalars("val", metrics, step)

    def scalars(self, group: str, values: Mapping[str, float], step: int) -> None:
        """``group/name`` TensorBoard scalars at ``step`` (where TensorBoard is installed)."""
        if self.board is not None:
            for k, v in values.items():
                self.board.add_scalar(f"{group}/{k}", v, step)

    def set_total(self, steps: int) -> None:
        """The schedule's new length (a re-plan), on the bar."""
        self.bar.total = steps

    def close(self) -> None:
        """Close the bar and the files."""
        self.bar.close()
        for handle in (self.train, self.val, self.board):
            if handle is not None:
                handle.close()
