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
  as its ``stageN/config.json`` and ``run.json`` (data and validation folders) record them;
* :func:`folder_lock`: one command at a time writes a folder; a second one is refused, naming
  the first (a lock whose process died is taken over);
* :func:`mark_incomplete` / :func:`mark_complete`: the marker ``.udf.json`` of a folder udf
  writes, first "in progress", last "complete" with the size of every file it holds;
  :func:`check_complete` refuses an incomplete or since damaged one (a folder without a marker,
  such as KITTI's own, is left to its reader's checks).

Every refusal is a :class:`FolderError` naming the path and the way out.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import socket
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence, Union

from .fileio import atomic_write_text

__all__ = ["FolderError", "check_output_folder", "check_output_file", "stale_temps",
           "remove_stale_temps", "claim", "settings_difference", "RUN_RECORD", "write_run_record",
           "check_resume", "LOCK", "folder_lock", "MARKER", "mark_incomplete", "mark_complete",
           "read_marker", "check_complete", "writing",
           "release_failed"]

PathLike = Union[str, "os.PathLike[str]"]

#: The temporary files of :func:`udf_lib.fileio.atomic_write_bytes` and
#: :func:`udf_lib.checkpoints.save_checkpoint`: ``.NAME.`` + mkstemp's 8 characters + ``.tmp``.
TEMP_NAME = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")
#: The file of a run folder that records the data a run was trained on.
RUN_RECORD = "run.json"
#: The lock file of a folder that a command writes (:func:`folder_lock`).
LOCK = ".udf.lock"
#: The completeness marker of a folder udf wrote (:func:`mark_complete`).
MARKER = ".udf.json"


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


def _bookkeeping(p: Path) -> bool:
    """A temporary file, lock or marker: not an output of its own."""
    return p.is_file() and (TEMP_NAME.match(p.name) is not None or p.name in (LOCK, MARKER))


def _holds_something(path: Path) -> bool:
    if path.is_dir():
        return any(not _bookkeeping(p) for p in path.rglob("*"))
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
    one. A stage of ``stages`` with a ``last.pt`` to continue but no ``config.json`` is
    refused (its settings cannot be checked); a run without either file is not checked.

    ``complete`` fills the saved config's missing fields before the comparison: a run written
    before a field existed ran with that field's default, so resuming it with the default is
    resuming it with its own settings (the CLI passes ``config_to_dict(config_from_dict(d))``).

    Raises:
        FolderError: listing every difference as ``key: run -> given``.
    """
    out = Path(out)
    for s in stages:
        if (out / f"stage{s}" / "last.pt").is_file() and \
                not (out / f"stage{s}" / "config.json").is_file():
            raise FolderError(f"--resume {out}: stage{s}/last.pt has no stage{s}/config.json "
                              f"beside it, so resume cannot check the run's settings; restore "
                              f"the file, or train afresh with --overwrite or another --out")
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


def _lock_holder(path: Path) -> str:
    """Who holds the lock ``path``, as its file says."""
    try:
        holder = json.loads(path.read_text(encoding="utf-8"))
        return f"{holder['command']} (pid {holder['pid']} on {holder['host']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "another udf command"


def _try_lock(path: Path, command: str) -> int | None:
    """An open descriptor holding ``flock`` on ``path`` with this process's record written,
    or None where the file system cannot lock; :class:`FolderError` while another holds it."""
    import fcntl

    for _ in range(10):        # the holder may remove the file between our open and flock
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise FolderError(f"{path.parent}: in use by {_lock_holder(path)}, which writes "
                              f"there; wait for it to end or choose another folder") from None
        except OSError:        # no flock here (some network file systems)
            os.close(fd)
            return None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            record = {"pid": os.getpid(), "host": socket.gethostname(), "command": command}
            os.ftruncate(fd, 0)
            os.write(fd, (json.dumps(record) + "\n").encode())
            return fd
        os.close(fd)
    raise FolderError(f"{path}: could not be locked (another process keeps replacing it)")


@contextmanager
def folder_lock(folder: PathLike, command: str) -> Iterator[Path]:
    """Hold ``FOLDER/.udf.lock`` (:data:`LOCK`; the folder created) while ``command`` writes
    ``folder``, so that two commands never write one folder at the same time.

    The lock is an exclusive ``flock`` on that file, which records the holder's pid, host and
    command. The kernel releases it when the process ends however it ends, so the file that a
    killed process left is stale and is taken over. The file is removed on exit, also after an
    error (and the folder, where this created it and it stayed empty). Where there is no
    ``flock`` (Windows, some network file systems) nothing is locked.

    Raises:
        FolderError: another process holds the lock (named by its command, pid and host).
    """
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK
    try:
        fd = _try_lock(path, command)
    except ImportError:        # no fcntl: Windows
        fd = None
    except BaseException:
        _remove_if_empty(folder, created)
        raise
    try:
        yield path
    finally:
        if fd is not None:
            path.unlink(missing_ok=True)       # while holding it: no one else holds this file
            os.close(fd)
        _remove_if_empty(folder, created)


def _remove_if_empty(folder: Path, created: bool) -> None:
    """Remove ``folder`` where :func:`folder_lock` created it and nothing was written."""
    if created:
        try:
            folder.rmdir()
        except OSError:
            pass


#: The way out of an incomplete or damaged udf folder, unless its marker names another.
REDO = "run the command that wrote it again (with --overwrite to replace what it left)"


def mark_incomplete(folder: PathLike, what: str, **info: Any) -> None:
    """Write ``FOLDER/.udf.json`` (:data:`MARKER`) saying that ``what`` (``"udf render
    kitti2015"``) is writing ``folder``, before its first file: a folder it leaves unfinished
    is then known as such. ``info``: more entries (``redo``: the way out, see :data:`REDO`)."""
    record = {"written_by": what, "complete": False, "pid": os.getpid(), **info}
    atomic_write_text(Path(folder) / MARKER, json.dumps(record, indent=1) + "\n")


def mark_complete(folder: PathLike, what: str, owned: Sequence[PathLike] | None = None,
                  **info: Any) -> dict[str, Any]:
    """Write ``FOLDER/.udf.json`` saying that ``what`` completed ``folder``, after its last
    file, with the size of every file it holds (those under ``owned``, default all of
    ``folder``; paths relative to ``folder``): a file truncated or removed since is found by
    :func:`check_complete` from its size alone. Returns the record."""
    folder = Path(folder)
    roots = [Path(p) for p in owned] if owned is not None else [folder]
    files = {}
    for root in roots:
        found = [root] if root.is_file() else sorted(root.rglob("*")) if root.is_dir() else []
        for p in found:
            if p.is_file() and not _bookkeeping(p) and folder in p.parents:
                files[p.relative_to(folder).as_posix()] = p.stat().st_size
    record = {"written_by": what, "complete": True, **info, "files": files}
    atomic_write_text(folder / MARKER, json.dumps(record, indent=0, sort_keys=True) + "\n")
    return record


def read_marker(folder: PathLike) -> dict[str, Any] | None:
    """The marker of ``folder``, or None where it has none (not written by udf)."""
    path = Path(folder) / MARKER
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if not (isinstance(record, dict) and isinstance(record.get("complete"), bool)
                and isinstance(record.get("files", {}), dict)):
            raise ValueError("not a udf marker")
    except (OSError, ValueError) as e:
        raise FolderError(f"{path}: not a readable udf marker ({e}); {REDO}") from None
    return record


def check_complete(folder: PathLike) -> dict[str, Any] | None:
    """Refuse a folder udf wrote that is incomplete (its writer did not finish) or whose files
    differ in size from those its writer recorded; returns the marker, or None for a folder
    without one (KITTI's own data: its reader checks what it must hold). Costs one ``stat``
    per file.

    Raises:
        FolderError: naming the folder or the first differing file, and the way out.
    """
    folder = Path(folder)
    record = read_marker(folder)
    if record is None:
        return None
    what, redo = record.get("written_by", "udf"), record.get("redo", REDO)
    if not record["complete"]:
        raise FolderError(f"{folder}: incomplete: {what} has not finished writing it (it "
                          f"stopped before its end, or still runs); {redo}")
    for rel, size in record.get("files", {}).items():
        path = folder / rel
        try:
            got = path.stat().st_size
        except OSError:
            raise FolderError(f"{path}: missing, but {what} wrote it; {redo}") from None
        if got != size:
            raise FolderError(f"{path}: {got} bytes, not the {size} that {what} wrote: "
                              f"damaged or changed since; {redo}")
    return record


@contextmanager
def writing(folder: PathLike, owned: Sequence[PathLike], what: str, overwrite: bool,
            marker_at: PathLike | None = None, **info: Any) -> Iterator[None]:
    """The frame of a command that writes the ``owned`` paths of ``folder``: lock ``folder``
    (:func:`folder_lock`), remove its stale temporary files, make ``owned`` free
    (:func:`claim`), mark ``marker_at`` (default ``folder``) incomplete, run the body, mark it
    complete. When the body fails (a full disk, Ctrl-C, a bad input found late), what it
    wrote -- the ``owned`` paths and the marker -- is removed, so that running it again needs
    no ``--overwrite``. ``info``: entries of the marker (:func:`mark_complete`)."""
    folder = Path(folder)
    marker_at = folder if marker_at is None else Path(marker_at)
    with folder_lock(folder, what):
        remove_stale_temps(folder)
        claim(owned, overwrite, what)
        try:
            mark_incomplete(marker_at, what, **info)
            yield
            mark_complete(marker_at, what, owned, **info)
        except BaseException:
            release_failed(owned, marker_at)
            raise


def release_failed(owned: Sequence[PathLike], marker_at: PathLike) -> None:
    """Remove what a failed command wrote: its ``owned`` paths and the marker of
    ``marker_at`` (best effort: a full disk still allows deleting)."""
    for p in map(Path, owned):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        elif p.exists():
            p.unlink(missing_ok=True)
    (Path(marker_at) / MARKER).unlink(missing_ok=True)
