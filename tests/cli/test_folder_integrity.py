"""What udf writes is used only whole, by one command at a time, and for what it was made of:
a render stopped midway is refused by its readers, a folder in use is refused to a second
writer, a full disk ends in one line and leaves nothing to --overwrite, and predictions are
scored only against the data set they were made for."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from udf_lib import folders
from udf_lib.cli import main
from udf_lib.demo import DATA_SAMPLES

TINY = ["--count", "2", "--size", "64x32", "--no-progress"]


def one_error_line(capsys, command: str) -> str:
    """The captured stderr, checked to be the single line ``udf COMMAND: error: ...``."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"udf {command}: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def renders(tmp_path_factory) -> tuple[Path, Path]:
    """Two tiny kitti2015 sets with the same frame names: seeds 1 and 7."""
    root = tmp_path_factory.mktemp("renders")
    for seed in (1, 7):
        assert main(["render", "kitti2015", str(root / f"seed{seed}"), "--seed", str(seed),
                     *TINY]) == 0
    return root / "seed1", root / "seed7"


def test_predictions_are_scored_only_against_the_data_they_were_made_for(tmp_path, capsys,
                                                                         renders):
    one, seven = renders
    preds = tmp_path / "preds"
    assert main(["predict", "--data", str(one), "--method", "zero", "--out", str(preds),
                 "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--data", str(seven), "--predictions", str(preds),
                 "--no-progress"]) == 2
    line = one_error_line(capsys, "evaluate")
    assert f"{preds}: predictions of {one.resolve()} (kitti2015), whose images differ" in line
    assert main(["evaluate", "--data", str(one), "--predictions", str(preds),
                 "--no-progress"]) == 0


_KILLED_RENDER = """
import os, signal, sys
from udf_lib.cli import main
from udf_lib.data import kitti
real, written = kitti.write_image, []
def write_image(*args, **kwargs):
    if len(written) == 5:
        os.kill(os.getpid(), signal.SIGKILL)
    written.append(real(*args, **kwargs))
kitti.write_image = write_image
main(["render", "kitti2015", sys.argv[1], "--count", "3", "--size", "64x32", "--no-progress"])
"""


def test_a_render_killed_midway_is_refused_by_its_readers_and_rendered_again(tmp_path, capsys):
    """The kill leaves 5 images, a marker saying "in progress" and the lock of a dead process:
    evaluation refuses the folder in one line; the render runs again over it."""
    out = tmp_path / "k15"
    r = subprocess.run([sys.executable, "-c", _KILLED_RENDER, str(out)], capture_output=True)
    assert r.returncode == -signal.SIGKILL, r.stderr
    assert len(list((out / "image_2").glob("*.png"))) == 3      # pair 0 and half of pair 1
    assert main(["evaluate", "--data", str(out), "--method", "zero", "--no-progress"]) == 2
    assert f"{out}: incomplete: udf render kitti2015 has not finished writing it" in \
        one_error_line(capsys, "evaluate")
    assert main(["render", "kitti2015", str(out), *TINY, "--overwrite"]) == 0   # stale lock
    assert main(["evaluate", "--data", str(out), "--method", "zero", "--no-progress"]) == 0


def test_training_refuses_a_drive_whose_render_did_not_finish(tmp_path, capsys, monkeypatch):
    """What a killed render of a raw drive leaves (no clean-up runs): udf train --data refuses
    it before writing anything."""
    from udf_lib.data import kitti

    real, written = kitti.write_image, []

    def write_image(*args, **kwargs):
        if len(written) == 6:
            raise KeyboardInterrupt
        written.append(real(*args, **kwargs))

    monkeypatch.setattr(kitti, "write_image", write_image)
    monkeypatch.setattr(folders, "release_failed", lambda owned, marker_at: None,
                        raising=False)                          # as a kill: no clean-up
    with pytest.raises(KeyboardInterrupt):
        main(["render", "raw", str(tmp_path / "raw"), *TINY[:1], "8", *TINY[2:]])
    monkeypatch.undo()
    run = tmp_path / "run"
    assert main(["train", "--stage", "1", "--data", str(tmp_path / "raw"), "--no-val",
                 "--max-steps", "1", "--out", str(run), "--no-progress"]) == 2
    assert "2011_09_26_drive_0001_sync: incomplete: udf render raw has not finished" in \
        one_error_line(capsys, "train")
    assert not run.exists()


def test_a_folder_in_use_is_refused_to_a_second_command_naming_the_first(tmp_path, capsys):
    out = tmp_path / "out"
    with folders.folder_lock(out, "udf render kitti2015"):
        for argv in (["render", "kitti2015", str(out), *TINY, "--seed", "7"],
                     ["train", "--stage", "1", "--out", str(out), "--no-val", "--max-steps",
                      "1", "--no-progress"],
                     ["predict", "--data", str(DATA_SAMPLES / "kitti2015"), "--method", "zero",
                      "--out", str(out), "--no-progress"]):
            assert main(argv) == 2
            assert f"{out}: in use by udf render kitti2015 (pid {os.getpid()} on " in \
                one_error_line(capsys, argv[0])
        assert [p.name for p in out.iterdir()] == [folders.LOCK]


_FULL_DISK = """
import resource, sys
from udf_lib.cli import main
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))   # each file at most 4 KB
print(main(["render", "kitti2015", sys.argv[1], "--count", "2", "--size", "64x32",
            "--no-progress"]))
print(main(["export", sys.argv[2], sys.argv[3]]))
"""


def test_a_full_disk_is_one_line_and_leaves_nothing_to_overwrite(tmp_path, capsys):
    """Files larger than the limit (as on a full disk): the render and the export each end in
    one line naming the file (no torch traceback), exit 2; the render leaves nothing, so it
    runs again without --overwrite."""
    out, export = tmp_path / "k15", tmp_path / "small.pt"
    r = subprocess.run([sys.executable, "-c", _FULL_DISK, str(out),
                        str(DATA_SAMPLES / "checkpoints" / "stage1.pt"), str(export)],
                       capture_output=True, text=True)
    assert r.stdout.split() == ["2", "2"], r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2, r.stderr
    assert lines[0].startswith(f"udf render: error: {out}/") and "File too large" in lines[0]
    assert lines[1].startswith(f"udf export: error: {export}: File too large")
    assert not out.exists() and not export.exists()
    assert main(["render", "kitti2015", str(out), *TINY]) == 0
