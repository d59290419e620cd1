"""Output folders that never hold a mix of two runs.

Every command that writes a folder (``udf render``, ``udf predict``, ``udf train``) names the
paths it *owns* in it -- the files and folders it writes, nothing else -- and before writing:

* :func:`check_output_folder` / :func:`check_output_file`: the path can be written at all (not
  an existing file where a folder is wanted, or a folder where a file is wanted; no file on the
  way; the nearest existing folder writable), so the failure is one clear line before any work;
* :func:`remove_stale_temps`: deletes the ``.NAME.XXXXXXXX.tmp`` files that a killed atomic
  write (:mod:`udf_lib.fileio`, :func:`udf_lib.checkpoints.save_checkpoint`) left behind;
* :func:`claim`: refuses owned paths that already hold something, unless ``overwrite``, which
  deletes exactly those paths (a folder's other contents stay);
* :func:`check_resume` (``udf train --resume``): the settings given now must be the run's own,
  as its ``stageN/config.json`` and ``run.json`` (data and validation folders) record them.

Every refusal is a :class:`FolderError` naming the path and the way out.
"""
from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, Union

from .fileio import atomic_write_text

__all__ = ["FolderError", "check_output_folder", "check_output_file", "stale_temps",
           "remove_stale_temps", "claim", "settings_difference", "RUN_RECORD", "write_run_record",
           "check_resume"]

PathLike = Union[str, "os.PathLike[str]"]

#: The temporary files of :func:`udf_lib.fileio.atomic_write_bytes` and
#: :func:`udf_lib.checkpoints.save_checkpoint`: ``.NAME.`` + mkstemp's 8 characters + ``.tmp``.
TEMP_NAME = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")
#: The file of a run folder that records the data a run was trained on.
RUN_RECORD = "run.json"


class FolderError(ValueError):
    """An output path that cannot be written, or that holds another run's outputs."""


def _nearest_existing(path: Path) -> Path:
    for parent in (path, *path.parents):
        if parent.exists():
            return parent
    return Path(".")


def _check_way(folder: Path, flag: str, given: Path) -> None:
    """No file on the way to ``folder`` (to create or write into), and the nearest existing
    folder writable; ``given`` is the path as the user gave it, for the message."""
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise FolderError(f"{flag} {given}: {base} is a file, not a folder; choose another path")
    if not os.access(base, os.W_OK | os.X_OK):
        raise FolderError(f"{flag} {given}: no permission to write in {base}; choose a folder "
                          f"you can write to")


def check_output_folder(path: PathLike, flag: str = "output folder") -> Path:
    """``path`` as a folder that can be created or written into.

    Args:
        flag: how the user gave it, for the message (``"--out"``).

    Raises:
        FolderError: ``path`` is an existing file, a file lies on the way, or the nearest
            existing folder cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FolderError(f"{flag} {path}: an existing file, not a folder; choose a folder")
    _check_way(path, flag, path)
    return path


def check_output_file(path: PathLike, flag: str = "output file") -> Path:
    """``path`` as a file that can be (over)written; raises :class:`FolderError` where it is an
    existing folder, a file lies on the way, or its folder cannot be written."""
    path = Path(path)
    if path.is_dir():
        raise FolderError(f"{flag} {path}: an existing folder, not a file; give a file path "
                          f"(such as {path / 'NAME'})")
    _check_way(path.parent, flag, path)
    return path


def stale_temps(folder: PathLike) -> list[Path]:
    """The temporary files of interrupted atomic writes anywhere under ``folder``."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.rglob(".*.tmp") if p.is_file() and TEMP_NAME.match(p.name))


def remove_stale_temps(folder: PathLike) -> list[Path]:
    """Delete :func:`stale_temps` (call it before a command writes ``folder``, never while
    another process writes there); returns what was deleted."""
    removed = stale_temps(folder)
    for p in removed:
        p.unlink(missing_ok=True)
    return removed


def _holds_something(path: Path) -> bool:
    if path.is_dir():
        return any(not (p.is_file() and TEMP_NAME.match(p.name)) for p in path.rglob("*"))
    return path.exists()


def claim(owned: Sequence[PathLike], overwrite: bool, what: str) -> None:
    """Make the ``owned`` paths (files or folders) free for a command to write.

    Args:
        owned: what the command writes, e.g. ``[OUT/flow, OUT/disp_0, OUT/mask]``.
        overwrite: delete the owned paths that hold something (the user asked for it).
        what: the command for the message (``"udf predict"``).

    Raises:
        FolderError: an owned path holds something and ``overwrite`` is False.
    """
    used = [Path(p) for p in owned if _holds_something(Path(p))]
    if not used:
        return
    if not overwrite:
        more = f" (and {len(used) - 1} more)" if len(used) > 1 else ""
        raise FolderError(f"{used[0]}{more}: holds the outputs of an earlier run, which {what} "
                          f"would mix with its own; choose another folder or pass --overwrite "
                          f"to replace them")
    for p in used:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()


def settings_difference(run: Mapping[str, Any], given: Mapping[str, Any],
                        prefix: str = "") -> list[str]:
    """``"key: run value -> given value"`` for every entry (nested dicts by dotted key) where
    two settings dicts differ."""
    out = []
    for key in sorted(set(run) | set(given)):
        a, b = run.get(key, "(none)"), given.get(key, "(none)")
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += settings_difference(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key}: {a!r} -> {b!r}")
    return out


def write_run_record(out: PathLike, data: PathLike, val: PathLike | None) -> None:
    """Record the data and validation folders of a run in ``OUT/run.json``."""
    record = {"data": str(Path(data).resolve()),
              "val": None if val is None else str(Path(val).resolve())}
    atomic_write_text(Path(out) / RUN_RECORD, json.dumps(record, indent=1) + "\n")


def check_resume(out: PathLike, config: Mapping[str, Any], data: PathLike,
                 val: PathLike | None, stages: Sequence[int] = (1, 2, 3),
                 complete: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None
                 ) -> None:
    """Refuse to resume the run in ``out`` with other settings than its own.

    Compared: ``config`` (a :func:`~udf_lib.train_config.config_to_dict`: the recipe, seed,
    bf16, split, ...) with the ``OUT/stageN/config.json`` of the first of ``stages`` that has
    one (else of any stage), and ``data`` / ``val`` with ``OUT/run.json`` where the run has
    one. A run without either file is not checked.

    ``complete`` fills the saved config's missing fields before the comparison: a run written
    before a field existed ran with that field's default, so resuming it with the default is
    resuming it with its own settings (the CLI passes ``config_to_dict(config_from_dict(d))``).

    Raises:
        FolderError: listing every difference as ``key: run -> given``.
    """
    out = Path(out)
    config = json.loads(json.dumps(config))     # tuples as the saved JSON has them: lists
    saved = [out / f"stage{s}" / "config.json" for s in stages]
    saved = [p for p in saved if p.is_file()] or sorted(out.glob("stage[123]/config.json"))
    differences = []
    if saved:
        try:
            run_config = json.loads(saved[0].read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise FolderError(f"{saved[0]}: not a readable run config ({e}); resume cannot "
                              f"check the run's settings") from None
        if complete is not None:
            try:
                run_config = json.loads(json.dumps(complete(run_config)))
            except (TypeError, ValueError) as e:
                raise FolderError(f"{saved[0]}: not a valid run config ({e}); resume cannot "
                                  f"check the run's settings") from None
        differences += settings_difference(run_config, config)
    record = out / RUN_RECORD
    if record.is_file():
        try:
            run = json.loads(record.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise FolderError(f"{record}: not a readable run record ({e})") from None
        given = {"data": str(Path(data).resolve()),
                 "val": None if val is None else str(Path(val).resolve())}
        differences += settings_difference(run, given)
    if differences:
        source = saved[0] if saved else record
        shown = "; ".join(differences[:4]) + (f"; and {len(differences) - 4} more"
                                              if len(differences) > 4 else "")
        raise FolderError(f"--resume {out}: other settings than the run's ({shown}); resume with the run's own (--config {source} and the same --data "
                          f"/ --val / --seed / --bf16) or train into another --out")
