"""Training the runs of a sweep (:func:`run_sweep`): each run is one ``udf train --stage N`` in
its own process, into ``OUT/runs/NAME/``, with the same data, validation, budget and seed.

A run folder holds what ``udf train`` writes (``recipe.json``, the run's config; ``stageN/``
with ``log.csv``, ``val.csv``, the checkpoints) and ``train.log`` (the command's output). When
the command succeeds, ``sweep_run.json`` records the run's settings and its summary
(:func:`udf_lib.sweep.report.run_summary`): that run is finished, and a sweep started again in
the same ``OUT`` keeps it. A run that was interrupted starts again: with ``max_steps`` it
resumes from its ``last.pt`` (``udf train --resume``: the same batches as without the
interruption); with a time budget it starts afresh (a resumed clock would give it more time
than the others). A finished run whose settings differ from the sweep's is refused.

A run of several stages (:attr:`SweepRun.stages`) trains them one after the other in its folder,
each from the previous stage's ``best.pt`` (``udf train``'s default); ``sweep_run.json`` is
written after each stage with the summaries of the stages done, so a sweep started again trains
from the first stage not done yet, and a run asked for more stages later trains only those.

``jobs`` runs train side by side, each with ``cores // jobs`` threads (``OMP_NUM_THREADS``), or
``threads`` each when given.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence, Union

from tqdm.auto import tqdm

from ..fileio import atomic_write_text
from ..folders import FolderError, check_output_folder, settings_difference
from ..train_config import config_to_dict
from .grid import SweepRun
from .report import run_summary

__all__ = ["SweepSettings", "RunRecord", "RUN_RECORD", "load_records", "run_sweep",
           "run_folder", "run_stages"]

PathLike = Union[str, os.PathLike]

#: The record of a finished run, in its folder.
RUN_RECORD = "sweep_run.json"


@dataclass(frozen=True)
class SweepSettings:
    """What every run of a sweep shares.

    Attributes:
        stage: the stage trained (1, 2 or 3).
        data: the training folder (``udf train --data``).
        val: the KITTI-2015-layout validation folder, or None (no validation curve).
        max_steps: each run stops at this step (``--max-steps``; the schedule is not planned).
        minutes: each run's budget in minutes (``--minutes``); with neither, the config's
            ``schedule.stage_minutes`` as ``udf train`` uses them.
        plan: with a time budget, each run's schedule is planned to fit it from the step times
            it measures first (``udf train``'s default); False: the recipe's schedule, stopped
            by the clock (``--no-plan``: on a shared machine, where measured step times vary).
        init: the checkpoint stages 2 and 3 start from (``--init``).
        jobs: runs trained side by side.
        device: the torch device (None: ``udf train``'s default).
        threads: the threads of each run (None: ``cores // jobs`` with several jobs, else
            ``udf train``'s default).
    """

    stage: int
    data: Path
    val: Path | None
    max_steps: int | None = None
    minutes: float | None = None
    init: Path | None = None
    plan: bool = True
    jobs: int = 1
    device: str | None = None
    threads: int | None = None

    def identity(self) -> dict[str, Any]:
        """What a finished run must share with the sweep to be kept, as plain JSON."""
        return {"stage": self.stage, "data": str(Path(self.data).resolve()),
                "val": None if self.val is None else str(Path(self.val).resolve()),
                "max_steps": self.max_steps, "minutes": self.minutes,
                "plan": self.plan if self.max_steps is None else None,
                "init": None if self.init is None else str(Path(self.init).resolve())}


@dataclass
class RunRecord:
    """A run of the sweep and what became of it: ``status`` ``"kept"`` (finished before),
    ``"trained"``, ``"failed"`` (``returncode``, see ``log``) or ``"pending"``; ``summary`` as
    :func:`~udf_lib.sweep.report.run_summary` returns it, of the run's last stage, and
    ``summaries`` that of each stage done (``stage -> summary``); ``stages_left`` the stages
    still to train; ``wall_s`` the seconds its commands took."""

    run: SweepRun
    folder: Path
    status: str = "pending"
    summary: dict[str, Any] = field(default_factory=dict)
    wall_s: float | None = None
    returncode: int | None = None
    summaries: dict[int, dict[str, Any]] = field(default_factory=dict)
    stages_left: list[int] = field(default_factory=list)

    @property
    def log(self) -> Path:
        """The output of the run's ``udf train``."""
        return self.folder / "train.log"


def run_folder(out: PathLike, run: SweepRun) -> Path:
    """``OUT/runs/NAME``: the folder of ``run``."""
    return Path(out) / "runs" / run.name


def run_stages(run: SweepRun, settings: SweepSettings) -> tuple[int, ...]:
    """The stages ``run`` trains, in order: its own, or the sweep's stage."""
    return run.stages or (settings.stage,)


def _identity(run: SweepRun, settings: SweepSettings) -> dict[str, Any]:
    identity = {**settings.identity(), "seed": run.seed, "config": config_to_dict(run.config)}
    for key in ("data", "val"):
        if getattr(run, key) is not None:
            identity[key] = str(Path(getattr(run, key)).resolve())
    if run.entry:
        identity["entry"] = list(run.entry)
    return identity


def _kept(record: RunRecord, settings: SweepSettings) -> bool:
    """Whether ``record``'s folder holds the finished run (its summary then loaded).

    Raises:
        FolderError: it holds a finished run with other settings, or an unreadable record.
    """
    path = record.folder / RUN_RECORD
    stages = run_stages(record.run, settings)
    record.stages_left = list(stages)
    if not path.is_file():
        return False
    try:
        saved = json.loads(path.read_text(encoding="utf-8"))
        given = json.loads(json.dumps(_identity(record.run, settings)))
        differences = settings_difference(saved["identity"], given)
        done = {int(k): v for k, v in
                saved.get("summaries", {settings.stage: saved["summary"]}).items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise FolderError(f"{path}: not a readable sweep record ({e}); delete {record.folder} "
                          f"to train that run again") from None
    if differences:
        raise FolderError(f"{record.folder}: holds a finished run with other settings "
                          f"({'; '.join(differences[:3])}); choose another --out, or delete "
                          f"that folder to train it again")
    first = next((i for i, s in enumerate(stages) if s not in done), len(stages))
    record.summaries, record.wall_s = done, saved.get("wall_s")
    record.stages_left = list(stages[first:])
    if record.stages_left:   # a stage not trained yet: it trains from there
        return False
    record.summary, record.status = done[stages[-1]], "kept"
    return True


def _command(record: RunRecord, settings: SweepSettings, stage: int | None = None
             ) -> list[str]:
    """The ``udf train`` command line of a run's ``stage`` (default the sweep's); the sweep's
    ``init`` is given to the run's first stage alone, a later one starts from the previous
    stage's ``best.pt`` in the folder (``udf train``'s default)."""
    folder, run = record.folder, record.run
    stage = settings.stage if stage is None else stage
    data = settings.data if run.data is None else run.data
    val = settings.val if run.val is None else run.val
    cmd = list(run.entry) or [sys.executable, "-m", "udf_lib.cli"]
    cmd += ["train", "--stage", str(stage), "--config", str((folder / "recipe.json").resolve()),
            "--data", str(Path(data).resolve()), "--out", str(folder.resolve()),
            "--no-progress"]
    cmd += ["--no-val"] if val is None else ["--val", str(Path(val).resolve())]
    if settings.init is not None and stage == run_stages(run, settings)[0]:
        cmd += ["--init", str(Path(settings.init).resolve())]
    if settings.device is not None:
        cmd += ["--device", settings.device]
    if settings.max_steps is not None:
        cmd += ["--max-steps", str(settings.max_steps), "--no-plan"]
    else:
        cmd += [] if settings.minutes is None else ["--minutes", str(settings.minutes)]
        cmd += [] if settings.plan else ["--no-plan"]
    resumable = settings.max_steps is not None and (folder / f"stage{stage}" / "last.pt").is_file()
    return cmd + (["--resume"] if resumable else ["--overwrite"])


def _start(record: RunRecord, settings: SweepSettings, env: dict[str, str], stage: int
           ) -> tuple[subprocess.Popen, Any, float]:
    """Write the run's recipe and start the ``udf train`` of its ``stage``; the process, its
    log file and the start time."""
    record.folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(record.folder / "recipe.json",
                      json.dumps(config_to_dict(record.run.config), indent=1) + "\n")
    log = open(record.log, "a")
    cmd = _command(record, settings, stage)
    log.write("+ " + " ".join(cmd) + "\n")
    log.flush()
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    return proc, log, time.monotonic()


def _finish(record: RunRecord, settings: SweepSettings, stage: int, returncode: int,
            wall: float) -> None:
    """Record a run's ``stage`` whose command ended: on success its summary and
    ``sweep_run.json`` (the run ``"trained"`` after its last stage; still ``"pending"``
    before)."""
    record.returncode, record.wall_s = returncode, round((record.wall_s or 0.0) + wall, 2)
    if returncode != 0:
        record.status = "failed"
        return
    record.summaries[stage] = record.summary = run_summary(record.folder / f"stage{stage}",
                                                           stage)
    record.stages_left.remove(stage)
    if not record.stages_left:
        record.status = "trained"
    saved = {"identity": _identity(record.run, settings), "label": record.run.label,
             "settings": [list(s) for s in record.run.settings], "summary": record.summary,
             "summaries": {str(k): v for k, v in sorted(record.summaries.items())},
             "wall_s": record.wall_s}
    atomic_write_text(record.folder / RUN_RECORD, json.dumps(saved, indent=1) + "\n")


def _child_env(jobs: int, threads: int | None = None) -> dict[str, str]:
    """The environment of the runs: ``threads`` each when given, else with several ``jobs``
    each gets its share of the cores."""
    env = dict(os.environ)
    if threads is None and jobs > 1:
        threads = max(1, (os.cpu_count() or 1) // jobs)
    if threads is not None:
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    return env


def load_records(runs: Sequence[SweepRun], settings: SweepSettings, out: PathLike
                 ) -> list[RunRecord]:
    """One :class:`RunRecord` per run: ``"kept"`` with its summary where ``out`` holds it
    finished, else ``"pending"`` (nothing is trained; a table of what is there).

    Raises:
        FolderError: ``out`` holds a finished run of the same name with other settings.
    """
    records = [RunRecord(r, run_folder(out, r)) for r in runs]
    for r in records:
        _kept(r, settings)
    return records


def run_sweep(runs: Sequence[SweepRun], settings: SweepSettings, out: PathLike, *,
              progress: bool = True, log: Callable[[str], None] = print,
              on_finished: Callable[[RunRecord], None] | None = None) -> list[RunRecord]:
    """Train every run of ``runs`` not finished in ``out`` yet, ``settings.jobs`` at a time.

    Returns one :class:`RunRecord` per run, in the order of ``runs``. A failed run does not
    stop the others; it has no record, so the next sweep in ``out`` trains it again.
    ``on_finished`` is called with each run's record as its command ends.

    Raises:
        FolderError: ``out`` cannot be written, or holds a finished run of the same name with
            other settings (checked for every run before any trains).
    """
    out = check_output_folder(out, "--out")
    records = load_records(runs, settings, out)
    pending = [r for r in records if r.status == "pending"]
    if len(pending) < len(records):
        log(f"udf sweep: {len(records) - len(pending)} of {len(records)} runs finished "
            f"before, kept")
    env = _child_env(settings.jobs, settings.threads)
    running: list[tuple[RunRecord, int, subprocess.Popen, Any, float]] = []
    bar = tqdm(total=len(records), initial=len(records) - len(pending), desc="sweep",
               unit="run", disable=not progress, dynamic_ncols=True)
    try:
        while pending or running:
            while pending and len(running) < max(1, settings.jobs):
                record = pending.pop(0)
                bar.set_postfix_str(record.run.label)
                stage = record.stages_left[0]
                running.append((record, stage, *_start(record, settings, env, stage)))
            for item in list(running):
                record, stage, proc, handle, start = item
                if proc.poll() is None:
                    continue
                running.remove(item)
                handle.close()
                _finish(record, settings, stage, proc.returncode, time.monotonic() - start)
                if record.status == "pending":   # its next stage, in the same slot
                    stage = record.stages_left[0]
                    running.append((record, stage, *_start(record, settings, env, stage)))
                    continue
                bar.update(1)
                if record.status == "failed":
                    log(f"udf sweep: {record.run.label}: udf train failed (exit "
                        f"{record.returncode}); see {record.log}")
                if on_finished is not None:
                    on_finished(record)
            time.sleep(0.2)
    finally:
        for _, _, proc, handle, _ in running:   # interrupted: stop the runs still training
            proc.terminate()
            proc.wait()
            handle.close()
        bar.close()
    return records
