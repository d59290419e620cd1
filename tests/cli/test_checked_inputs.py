"""Inputs the `udf` commands check before they write or report anything: a failed `udf train`
leaves no trace, sizes a checkpoint cannot use are refused and others warned about, the
calibration KITTI keeps beside a raw drive is found, argument values explain themselves."""
import shutil
from pathlib import Path

import pytest

from udf_lib.cli import main
from udf_lib.demo import DATA_SAMPLES

DATE = DATA_SAMPLES / "raw" / "2011_09_26"
DRIVE = DATE / "2011_09_26_drive_0001_sync"
CHECKPOINT = DATA_SAMPLES / "checkpoints" / "stage3.pt"


def one_line(text: str, start: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(start), text
    return lines[0]


@pytest.mark.parametrize("argv, message", [
    (["render", "raw", "OUT", "--size", "-416x128"],
     "--size: sides must be positive whole numbers, got '-416x128'"),
    (["render", "raw", "OUT", "--world", "stop_frames=4.5,20"],
     "--world: world override stop_frames: '4.5' is not a whole number"),
])
def test_argument_values_explain_what_is_wrong(tmp_path, capsys, monkeypatch, argv, message):
    """--size -416x128 used to get argparse's "expected one argument"; 4.5 for a count was
    "not a number"."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert message in one_line(capsys.readouterr().err, f"udf {argv[0]}: error: ")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("more, message", [
    (["--stage", "1", "--val", "VAL"], "VAL: missing folder (kitti2015 dataset root)"),
    (["--stage", "2"], "stage1/last.pt: stage 2 starts from a stage-1 checkpoint"),
])
def test_a_train_that_fails_on_its_inputs_leaves_no_trace(tmp_path, capsys, more, message):
    """A wrong --val used to fail only after run.json and stage1/ were written, so that the
    corrected command was refused as an earlier run's."""
    out = tmp_path / "run"
    argv = ["train", *[str(tmp_path / "none") if a == "VAL" else a for a in more],
            "--out", str(out), "--max-steps", "1", "--no-progress"]
    assert main(argv) == 2
    line = one_line(capsys.readouterr().err, "udf train: error: ")
    assert message.replace("VAL", str(tmp_path / "none")) in line
    assert not out.exists()


def test_the_first_use_render_follows_no_progress(tmp_path, monkeypatch):
    """The first-use render of the training drives showed its bar despite --no-progress."""
    from udf_lib.data import samples

    calls = []

    def record(*args, **kwargs):
        calls.append(kwargs.get("progress", True))
        raise ValueError("stop here")
    monkeypatch.setattr(samples, "ensure_samples", record)
    assert main(["train", "--stage", "1", "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    assert calls == [False]


def test_checkpoint_sizes_are_refused_below_the_networks_stride_and_warned_off_training(
        tmp_path, capsys):
    """--size 8x8 with a checkpoint used to score without a word (EPE 22.7 px against 8.64);
    another size than the training one gave nonsense disparities silently."""
    if not CHECKPOINT.is_file():
        pytest.skip(f"{CHECKPOINT}: not shipped in this checkout")
    frames = [str(p) for p in sorted((DRIVE / "image_02" / "data").iterdir())[:2]]
    out = tmp_path / "out"
    assert main(["predict", *frames, "--checkpoint", str(CHECKPOINT), "--size", "8x8",
                 "--out", str(out), "--no-progress"]) == 2
    line = one_line(capsys.readouterr().err, "udf predict: error: --size 8x8: ")
    assert "needs at least 32x32" in line and "its training size is 416x128" in line
    assert not out.exists()
    assert main(["predict", *frames, "--checkpoint", str(CHECKPOINT), "--size", "192x64",
                 "--out", str(out), "--no-progress"]) == 0
    line = one_line(capsys.readouterr().err, "udf predict: warning: --size ")
    assert "was trained at 416x128, not 192x64" in line
    assert main(["predict", *frames, "--checkpoint", str(CHECKPOINT), "--out",
                 str(tmp_path / "own"), "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


def drive_copy(root: Path, count: int = 2, calib: bool = True) -> Path:
    """The first ``count`` stereo frames of a shipped raw drive in ``root``'s raw layout, with
    the date's calib_cam_to_cam.txt beside the drive where ``calib``."""
    drive = root / DATE.name / DRIVE.name
    for cam in ("image_02", "image_03"):
        (drive / cam / "data").mkdir(parents=True)
        for path in sorted((DRIVE / cam / "data").iterdir())[:count]:
            shutil.copy(path, drive / cam / "data" / path.name)
    if calib:
        shutil.copy(DATE / "calib_cam_to_cam.txt", drive.parent)
    return drive


def test_a_raw_drive_folder_brings_its_dates_calibration(tmp_path, capsys):
    """A raw drive folder given as frames used to be predicted without its camera: no depth."""
    drive = drive_copy(tmp_path)
    out = tmp_path / "out"
    assert main(["predict", str(drive), "--method", "dis_fast+bm", "--out", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert f"the camera of {drive}: {drive.parent / 'calib_cam_to_cam.txt'}" in printed
    assert len(list((out / "depth").iterdir())) == 1


def test_poses_without_a_camera_are_said_to_be_unrefined(tmp_path, capsys):
    if not CHECKPOINT.is_file():
        pytest.skip(f"{CHECKPOINT}: not shipped in this checkout")
    drive = drive_copy(tmp_path, calib=False)
    out = tmp_path / "out"
    assert main(["predict", str(drive), "--out", str(out), "--no-progress"]) == 0
    assert (out / "poses.txt").is_file()
    assert "poses.txt: MotionNet's poses, not refined by the rigid alignment (it needs the " \
           "camera: --calib or --fx/--baseline)" in capsys.readouterr().out


def test_a_used_prediction_folder_names_overwrite(tmp_path, capsys):
    drive = drive_copy(tmp_path, calib=False)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("mine")
    assert main(["predict", str(drive), "--method", "dis_fast", "--out", str(out),
                 "--no-progress"]) == 2
    assert "pass --overwrite" in one_line(capsys.readouterr().err, "udf predict: error: ")


def help_of(command: str, flag: str, capsys) -> str:
    """The help text of ``flag`` in ``udf COMMAND --help``, on one line."""
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    return text.split(f" {flag} ", 1)[1].split(" --", 1)[0]


def test_the_method_and_size_help_say_what_each_command_does(capsys):
    """udf evaluate --method's help spoke of udf predict's default; --size's help said
    832x256 for checkpoints, where it is the checkpoint's own training size."""
    assert "stage3.pt" not in help_of("evaluate", "--method METHOD", capsys)
    assert "on images: the shipped data_samples/checkpoints/stage3.pt" in \
        help_of("predict", "--method METHOD", capsys)
    for command in ("evaluate", "predict"):
        size = help_of(command, "--size SIZE", capsys)
        assert "832x256" not in size and "a checkpoint's training size" in size


def test_variational_refines_a_checkpoint_and_is_refused_for_opencv(tmp_path, capsys):
    """``--variational`` changes the shipped model's flow and disparity files; a method without
    networks has nothing to refine and says so in one line, writing nothing."""
    if not CHECKPOINT.is_file():
        pytest.skip(f"{CHECKPOINT}: not shipped in this checkout")
    drive = drive_copy(tmp_path)
    refused = tmp_path / "refused"
    assert main(["predict", str(drive), "--method", "dis_fast", "--variational", "--out",
                 str(refused), "--no-progress"]) == 2
    line = one_line(capsys.readouterr().err, "udf predict: error: --variational refines")
    assert "--method dis_fast has none (give --checkpoint)" in line
    assert not refused.exists()
    outs = {}
    for name, extra in (("plain", []), ("refined", ["--variational"])):
        outs[name] = tmp_path / name
        assert main(["predict", str(drive), *extra, "--out", str(outs[name]),
                     "--no-progress"]) == 0
        printed = capsys.readouterr().out
        assert ("stage 3 + variational, 1 pair(s)" in printed) == bool(extra), printed
    for kind in ("flow", "disp_0"):
        plain = sorted((outs["plain"] / kind).iterdir())
        refined = sorted((outs["refined"] / kind).iterdir())
        assert [p.name for p in plain] == [p.name for p in refined] and plain
        assert all(a.read_bytes() != b.read_bytes() for a, b in zip(plain, refined))
