"""udf_lib.folders: output paths checked before work, stale temporary files, owned paths and the
settings of a resumed run."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from udf_lib import folders
from udf_lib.fileio import atomic_write_text
from udf_lib.folders import FolderError


def test_stale_temps_are_those_of_atomic_writes_only(tmp_path: Path, monkeypatch) -> None:
    import tempfile

    made = []
    real = tempfile.mkstemp

    def keep(*args, **kwargs):       # the name an interrupted atomic write would leave
        fd, name = real(*args, **kwargs)
        made.append(Path(name))
        return fd, name

    monkeypatch.setattr(tempfile, "mkstemp", keep)
    atomic_write_text(tmp_path / "sub" / "log.csv", "x\n")
    monkeypatch.undo()
    left = made[0]
    left.write_text("half\n")                              # as if killed before os.replace
    for name in ("notes.tmp", ".hidden.tmp", "last.pt"):
        (tmp_path / name).write_text("mine\n")
    assert folders.stale_temps(tmp_path) == [left]
    assert folders.remove_stale_temps(tmp_path) == [left]
    assert not left.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == [".hidden.tmp", "last.pt",
                                                                         "notes.tmp"]


def test_claim_refuses_or_clears_only_what_is_owned(tmp_path: Path) -> None:
    (tmp_path / "flow").mkdir()
    (tmp_path / "flow" / "000000_10.png").write_bytes(b"x")
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes.txt").write_text("mine\n")
    folders.claim([tmp_path / "empty", tmp_path / "missing"], False, "udf x")  # nothing held
    with pytest.raises(FolderError, match="flow: holds the outputs of an earlier run, which "
                                          "udf x would mix"):
        folders.claim([tmp_path / "flow", tmp_path / "empty"], False, "udf x")
    folders.claim([tmp_path / "flow"], True, "udf x")
    assert not (tmp_path / "flow").exists() and (tmp_path / "notes.txt").is_file()


def test_output_paths(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    assert folders.check_output_folder(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert folders.check_output_file(tmp_path / "r.json") == tmp_path / "r.json"
    with pytest.raises(FolderError, match="an existing file, not a folder"):
        folders.check_output_folder(tmp_path / "f", "--out")
    with pytest.raises(FolderError, match=f"--out {tmp_path / 'f' / 'x'}: {tmp_path / 'f'} is a "
                                          "file, not a folder"):
        folders.check_output_folder(tmp_path / "f" / "x", "--out")
    with pytest.raises(FolderError, match="an existing folder, not a file"):
        folders.check_output_file(tmp_path, "--json")


def test_settings_difference_names_nested_keys() -> None:
    run = {"seed": 0, "stage1": {"lr": 1e-3, "steps": 10}, "bf16": False}
    given = {"seed": 0, "stage1": {"lr": 2e-3, "steps": 10}, "bf16": True, "extra": 1}
    assert folders.settings_difference(run, given) == [
        "bf16: False -> True", "extra: '(none)' -> 1", "stage1.lr: 0.001 -> 0.002"]


def test_check_resume_compares_config_and_data(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run / "stage2").mkdir(parents=True)
    (run / "stage2" / "config.json").write_text(json.dumps({"size": [64, 32], "seed": 1}))
    folders.write_run_record(run, tmp_path / "raw", None)
    folders.check_resume(run, {"size": (64, 32), "seed": 1}, tmp_path / "raw", None, (2, 3))
    with pytest.raises(FolderError, match=r"seed: 1 -> 2; data: .*raw' -> .*other'"):
        folders.check_resume(run, {"size": (64, 32), "seed": 2}, tmp_path / "other", None, (3,))
    folders.check_resume(tmp_path / "fresh", {"seed": 5}, tmp_path, None)   # nothing to compare


def test_check_resume_completes_a_run_written_before_a_field_existed(tmp_path: Path) -> None:
    """A saved config without a field that was added later ran with that field's default:
    resuming it with the default is allowed once ``complete`` fills the field in; another value
    is refused, and without ``complete`` the missing field is a difference."""
    run = tmp_path / "run"
    (run / "stage1").mkdir(parents=True)
    (run / "stage1" / "config.json").write_text(json.dumps({"seed": 1}))

    def complete(d):
        return {"new_weight": 0.0, **d}

    folders.check_resume(run, {"seed": 1, "new_weight": 0.0}, tmp_path, None, complete=complete)
    with pytest.raises(FolderError, match=r"new_weight: 0.0 -> 2.0"):
        folders.check_resume(run, {"seed": 1, "new_weight": 2.0}, tmp_path, None,
                             complete=complete)
    with pytest.raises(FolderError, match=r"new_weight: '\(none\)' -> 0.0"):
        folders.check_resume(run, {"seed": 1, "new_weight": 0.0}, tmp_path, None)


# ------------------------------------------------------------- one writer per folder: the lock

_HOLD = """
import sys
from udf_lib.folders import folder_lock
with folder_lock(sys.argv[1], "udf render kitti2015"):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_a_locked_folder_is_refused_naming_its_holder_and_a_dead_ones_lock_is_taken_over(
        tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys

    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(tmp_path)], text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(FolderError, match=rf"{tmp_path}: in use by udf render kitti2015 "
                                              rf"\(pid {holder.pid} on .+\), which writes there"):
            with folders.folder_lock(tmp_path, "udf train"):
                pass
        os.kill(holder.pid, signal.SIGKILL)          # its lock file stays behind
        holder.wait()
        assert (tmp_path / folders.LOCK).is_file()
        with folders.folder_lock(tmp_path, "udf train"):      # taken over
            assert str(os.getpid()) in (tmp_path / folders.LOCK).read_text()
        assert not (tmp_path / folders.LOCK).exists()
    finally:
        holder.kill()
        holder.wait()


def test_the_lock_is_removed_after_an_error_with_the_folder_it_created(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError):
        with folders.folder_lock(tmp_path / "new", "udf render raw"):
            assert (tmp_path / "new" / folders.LOCK).is_file()
            raise RuntimeError("disk full")
    assert not (tmp_path / "new").exists()
    with folders.folder_lock(tmp_path, "udf render raw"):
        with pytest.raises(FolderError, match="in use by udf render raw"):   # even by itself
            with folders.folder_lock(tmp_path, "udf render raw"):
                pass


# ------------------------------------------------------- folders marked complete when they are

def test_a_marker_tells_an_unfinished_or_damaged_folder_from_a_complete_one(tmp_path: Path
                                                                           ) -> None:
    out = tmp_path / "out"
    (out / "image_2").mkdir(parents=True)
    assert folders.check_complete(out) is None             # not udf's: its reader checks it
    folders.mark_incomplete(out, "udf render kitti2015")
    (out / "image_2" / "000000_10.png").write_bytes(b"12345")
    with pytest.raises(FolderError, match=f"{out}: incomplete: udf render kitti2015 has not "
                                          f"finished writing it"):
        folders.check_complete(out)
    (out / "notes.txt").write_text("not the command's\n")
    record = folders.mark_complete(out, "udf render kitti2015", [out / "image_2"], seed=7)
    assert record["files"] == {"image_2/000000_10.png": 5} and record["seed"] == 7
    assert folders.check_complete(out)["seed"] == 7
    (out / "image_2" / "000000_10.png").write_bytes(b"123")         # truncated
    with pytest.raises(FolderError, match="000000_10.png: 3 bytes, not the 5 that udf render "
                                          "kitti2015 wrote: damaged or changed since"):
        folders.check_complete(out)
    (out / "image_2" / "000000_10.png").unlink()
    with pytest.raises(FolderError, match="000000_10.png: missing, but udf render kitti2015"):
        folders.check_complete(out)


def test_writing_removes_what_a_failed_command_wrote(tmp_path: Path) -> None:
    """A command that fails (a full disk) leaves nothing that a second try would have to
    --overwrite; one that succeeds leaves its outputs marked complete and no lock."""
    import errno

    owned = [tmp_path / "flow", tmp_path / "disp_0"]
    (tmp_path / "notes.txt").write_text("mine\n")
    with pytest.raises(OSError, match="No space"):
        with folders.writing(tmp_path, owned, "udf predict", False):
            atomic_write_text(tmp_path / "flow" / "000000_10.png", "x")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    with folders.writing(tmp_path, owned, "udf predict", False, source={"data": "k"}):
        atomic_write_text(tmp_path / "flow" / "000000_10.png", "x")
    assert folders.check_complete(tmp_path)["source"] == {"data": "k"}
    assert not (tmp_path / folders.LOCK).exists()
