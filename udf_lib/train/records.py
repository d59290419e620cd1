"""What a stage writes as it runs: the checkpoint dictionary, the CSV logs (``log.csv``,
``val.csv``) that a resumed run continues without duplicate steps, and TensorBoard events.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Mapping

import torch

from ..checkpoints import CHECKPOINT_FORMAT, TRAINED, Networks
from ..fileio import atomic_write_bytes
from ..train_config import TrainConfig, config_to_dict
from .step import rng_state


def _checkpoint(nets: Networks, optimizer: torch.optim.Optimizer, config: TrainConfig,
                stage: int, step: int, position: int, best: dict[str, Any],
                nonfinite: int, elapsed: float, finished: bool) -> dict[str, Any]:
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


class _CsvLog:
    """A CSV file with one row per call; the header comes from the first row's keys. Opening an
    existing log keeps only the rows with ``step <= keep_until`` (rewritten atomically), so a
    resumed run continues the curve without duplicate steps."""

    def __init__(self, path: Path, keep_until: int) -> None:
        self.path = path
        self.fields: list[str] | None = None
        if path.exists():
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                self.fields = reader.fieldnames and list(reader.fieldnames)
                rows = [r for r in reader if int(r["step"]) <= keep_until]
            buf = io.StringIO()
            if self.fields:
                writer = csv.DictWriter(buf, self.fields)
                writer.writeheader()
                writer.writerows(rows)
            atomic_write_bytes(path, buf.getvalue().encode())
        self._file = open(path, "a", newline="")

    def write(self, row: Mapping[str, Any]) -> None:
        if self.fields is None:
            self.fields = list(row)
            csv.DictWriter(self._file, self.fields).writeheader()
        csv.DictWriter(self._file, self.fields, extrasaction="ignore").writerow(
            {k: row.get(k, "") for k in self.fields})
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _tensorboard(folder: Path) -> Any:
    """A ``SummaryWriter`` when ``tensorboard`` is installed, else None."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(folder / "tensorboard"))
