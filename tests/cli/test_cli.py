"""The `udf` command line."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from udf_lib import __version__
from udf_lib.cli import error_line, main
from udf_lib.train_config import Phase, StageConfig, TrainConfig, config_to_dict


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"udf {__version__}"


def test_info_prints_versions_device_threads(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    import torch
    assert torch.__version__ in out
    assert re.search(r"^device\s+(cpu|cuda)", out, re.M)
    assert re.search(rf"^torch threads\s+{torch.get_num_threads()}$", out, re.M)


def test_console_script_is_installed():
    r = subprocess.run([sys.executable, "-m", "udf_lib.cli", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("udf ")


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "usage: udf" in capsys.readouterr().out


# ----------------------------------------------------- every bad input ends in one clear line

#: A CUDA device this machine lacks: cuda on a CPU-only torch, else one past the last GPU.
MISSING_CUDA = "cuda" if not torch.cuda.is_available() else f"cuda:{torch.cuda.device_count()}"


def one_error_line(capsys, command: str) -> str:
    """The captured stderr, checked to be the single line ``udf COMMAND: error: ...``."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"udf {command}: error: "), err
    return lines[0]


@pytest.mark.parametrize("argv, message", [
    (["render", "raw", "OUT", "--count", "0"], "--count: must be between 1 and"),
    (["render", "raw", "OUT", "--seed", "-1"], "--seed: must be between 0 and"),
    (["render", "raw", "OUT", "--only", "1,x"], "--only: must be comma-separated integers"),
    (["render", "raw", "OUT", "--only", "-3"], "--only: must list indices >= 0"),
    (["render", "raw", "OUT", "--drive", "-1"], "--drive: must be between 0 and 9999, got -1"),
    (["render", "odometry", "OUT", "--sequence", "100"], "--sequence: must be between 0 and 99"),
    (["render", "raw", "OUT", "--size", "416x0"], "--size: must be at least 2x2"),
    (["render", "raw", "OUT", "--size", "100000x128"], "--size: sides must be at most"),
    (["train", "--stage", "1", "--max-steps", "-5"], "--max-steps: must be >= 1, got -5"),
    (["train", "--stage", "1", "--minutes", "-1"], "--minutes: must be a finite number"),
    (["train", "--stage", "1", "--minutes", "nan"], "--minutes: must be a finite number"),
    (["train", "--stage", "1", "--seed", "-1"], "--seed: must be between 0 and"),
    (["train", "--stage", "1", "--device", MISSING_CUDA], f"--device: {MISSING_CUDA}: "),
    (["train", "--stage", "1", "--device", "tpu"], "--device: must be cpu, cuda, cuda:N or mps"),
    (["train", "--stage", "1", "--resume", "--overwrite"], "not allowed with argument"),
    (["demo", "--minutes", "0"], "--minutes: must be a finite number of minutes > 0"),
    (["render", "raw", "OUT", "--world", "cruise=2"], "--world: world override 'cruise=2': "
                                                      "expected NAME=VALUE"),
    (["render", "raw", "OUT", "--world", "cruise_speed=3,1"],
     "--world: WorldConfig.cruise_speed: need 0.05 <= low <= high <= 5.0"),
    (["render", "raw", "OUT", "--world", "shadows=maybe"], "--world: world override shadows: "
                                                          "'maybe' is not true/false"),
    (["render", "raw", "OUT", "--world", "texture_contrast=x"], "'x' is not a number"),
])
def test_bad_arguments_are_refused_at_parse_time_in_one_line(tmp_path, capsys, monkeypatch,
                                                              argv, message):
    """--count 0 / --seed -1 / a bad --only used to raise ValueError after creating folders;
    --max-steps -5, --minutes -1 / nan and --drive -1 were accepted (drive_-001_sync);
    --device cuda on a CPU-only torch raised AssertionError."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert message in one_error_line(capsys, argv[0])
    assert list(tmp_path.iterdir()) == []


def test_only_beyond_count_writes_nothing(tmp_path, capsys):
    assert main(["render", "raw", str(tmp_path / "out"), "--count", "3", "--only", "5",
                 "--no-progress"]) == 2
    assert "--only: indices must lie in [0, 2] for --count 3, got 5" in \
        one_error_line(capsys, "render")
    assert not (tmp_path / "out").exists()


def render(out: Path, layout: str = "kitti2015", *more: str) -> int:
    return main(["render", layout, str(out), "--size", "64x32", "--count", "2", "--no-progress",
                 *more])


def test_render_refuses_a_used_folder_and_overwrite_replaces_only_its_own(tmp_path, capsys):
    """Rendering fewer frames into a used folder used to leave the old world's frames beside
    the new ones."""
    out = tmp_path / "k15"
    assert main(["render", "kitti2015", str(out), "--size", "64x32", "--count", "3",
                 "--no-progress"]) == 0
    (out / "notes.txt").write_text("mine\n")
    capsys.readouterr()
    assert render(out, "kitti2015", "--seed", "4") == 2
    assert "k15/image_2 (and 9 more): holds the outputs of an earlier run" in \
        one_error_line(capsys, "render")
    assert len(list((out / "image_2").iterdir())) == 6          # nothing touched
    assert render(out, "kitti2015", "--seed", "4", "--overwrite") == 0
    assert sorted(p.name for p in (out / "flow_occ").iterdir()) == ["000000_10.png",
                                                                    "000001_10.png"]
    assert (out / "notes.txt").read_text() == "mine\n"         # not the render's: kept


def test_render_world_overrides_change_the_world(tmp_path, capsys):
    """--world renders another world from the same seed: without texture contrast the images
    are flatter; the default text of an override reproduces the default world exactly."""
    import cv2

    from udf_lib.data.synthetic.config import world_overrides
    assert world_overrides("cruise_speed=1.5,2.5; shadows=false;lead_cars=1,3") == {
        "cruise_speed": (1.5, 2.5), "shadows": False, "lead_cars": (1, 3)}
    from udf_lib.data.look import look_statistics
    runs = {"default": [], "same": ["--world", "texture_contrast=1.4"],
            "flat": ["--world", "texture_contrast=0"]}
    images = {}
    for name, extra in runs.items():
        assert main(["render", "kitti2015", str(tmp_path / name), "--size", "208x64", "--count",
                     "1", "--no-progress", *extra]) == 0
        images[name] = cv2.imread(str(tmp_path / name / "image_2" / "000000_10.png"))[..., ::-1]
    assert (images["same"] == images["default"]).all()
    # coarse-scale gradient: texture, not the sensor noise (which area-downsampling averages)
    coarse = {k: look_statistics([v])["grad104"] for k, v in images.items()}
    assert coarse["flat"] < 0.9 * coarse["default"]      # 0.067 vs 0.079 at seed 1


def test_render_raw_drives_share_a_folder_but_not_a_calibration(tmp_path, capsys):
    raw = tmp_path / "raw"
    assert render(raw, "raw") == 0 and render(raw, "raw", "--drive", "2") == 0
    capsys.readouterr()
    assert render(raw, "raw", "--drive", "2") == 2               # that drive is used
    assert "drive_0002_sync: holds the outputs" in one_error_line(capsys, "render")
    assert main(["render", "raw", str(raw), "--size", "96x32", "--count", "2", "--drive", "3",
                 "--no-progress"]) == 2
    assert "calib_cam_to_cam.txt: the calibration of 2 other drive(s), for 64x32 images" in \
        one_error_line(capsys, "render")
    assert not (raw / "2011_09_26" / "2011_09_26_drive_0003_sync").exists()


@pytest.fixture(scope="module")
def k15(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "k15"
    assert render(out) == 0
    return out


def test_output_paths_that_cannot_be_written_are_one_line(tmp_path, capsys, k15):
    """An existing file as an output folder, --json at a folder, a file on the way: each used
    to raise an OSError subclass with a traceback."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    stage1 = Path(__file__).resolve().parents[2] / "data_samples" / "checkpoints" / "stage1.pt"
    cases = [
        (["render", "raw", str(a_file), "--count", "2"], "render",
         "OUT {}: an existing file, not a folder".format(a_file)),
        (["render", "raw", str(a_file / "sub"), "--count", "2"], "render",
         f"{a_file} is a file, not a folder"),
        (["predict", "--data", str(k15), "--method", "zero", "--out", str(a_file)], "predict",
         "an existing file, not a folder"),
        (["evaluate", "--data", str(k15), "--method", "zero", "--json", str(tmp_path)],
         "evaluate", f"--json {tmp_path}: an existing folder, not a file"),
        (["export", str(stage1), str(tmp_path)], "export", "an existing folder, not a file"),
        (["train", "--stage", "1", "--out", str(a_file)], "train",
         "--out {}: an existing file".format(a_file)),
        (["demo", "--out", str(a_file)], "demo", "an existing file, not a folder"),
    ]
    for argv, command, message in cases:
        assert main(argv + ["--no-progress"] * (command in ("render", "predict", "evaluate",
                                                            "train", "demo"))) == 2, argv
        assert message in one_error_line(capsys, command), argv
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="root may write anywhere: a read-only folder cannot be refused")
def test_a_folder_without_write_permission_is_one_line(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert render(locked / "out", "raw") == 2
        assert f"no permission to write in {locked}" in one_error_line(capsys, "render")
    finally:
        locked.chmod(0o700)


def test_error_line_of_os_errors():
    assert error_line(PermissionError(13, "Permission denied", "/x/y.pt")) == \
        "/x/y.pt: Permission denied (no permission: choose a path you can write to or fix its " \
        "permissions)"
    assert error_line(IsADirectoryError(21, "Is a directory", "out.json")) == \
        "out.json: Is a directory"
    assert error_line(ValueError("first\n  second")) == "first second"


def test_predict_refuses_a_used_folder(tmp_path, capsys, k15):
    """Predicting into a used folder used to overwrite only some frames."""
    argv = ["predict", "--data", str(k15), "--method", "zero", "--out", str(tmp_path / "p"),
            "--no-progress"]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv) == 2
    assert "p/flow (and 2 more): holds the outputs of an earlier run" in \
        one_error_line(capsys, "predict")
    assert main(argv + ["--overwrite"]) == 0


def test_a_real_bug_keeps_its_traceback(monkeypatch):
    from udf_lib import machine

    def broken():
        raise KeyError("a bug")

    monkeypatch.setattr(machine, "cpu_description", broken)   # called by `udf info`
    with pytest.raises(KeyError):
        main(["info"])


def test_an_unusable_checkpoint_is_one_line(tmp_path, capsys, k15):
    (tmp_path / "notes.pt").write_text("hello\n")
    assert main(["evaluate", "--data", str(k15), "--checkpoint", str(tmp_path / "notes.pt"),
                 "--no-progress"]) == 2
    assert "notes.pt: not a torch checkpoint" in one_error_line(capsys, "evaluate")


# ----------------------------------------------------------------------- train's run folder

def tiny_config(stage: StageConfig, minutes=None) -> TrainConfig:
    """The tutorial preset at 64 x 32 with quarter-width networks, ``stage`` as each stage's
    schedule, float32, planned to ``minutes`` per stage (None: not planned)."""
    config = TrainConfig.preset("tutorial")
    for path, value in {"data.size": (64, 32), "networks.flow.width": 0.25,
                        "networks.disp.width": 0.25, "networks.pose.width": 0.25,
                        "schedule.stage1": stage, "schedule.stage2": stage,
                        "schedule.stage3": stage, "runtime.bf16_stages": (),
                        "schedule.stage_minutes": minutes}.items():
        config = config.set(path, value)
    return config


def tiny_config_file(tmp_path: Path) -> Path:
    stage = StageConfig(2, (Phase(0, 64, 32, 2),), val_every=0)
    config = tiny_config(stage)   # no plan: the tests of planning are test_budget.py
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(config_to_dict(config)))
    return path


def test_train_never_mixes_two_runs_in_one_folder(tmp_path, capsys):
    """Re-running on a used --out used to discard the earlier run; --resume with another
    --seed, --bf16, --config or --data silently kept the first run's settings."""
    raw, other = tmp_path / "raw", tmp_path / "other"
    assert render(raw, "raw") == 0 and render(other, "raw", "--seed", "5") == 0
    run = tmp_path / "run"
    train = ["train", "--stage", "1", "--config", str(tiny_config_file(tmp_path)), "--no-val",
             "--no-progress", "--out", str(run)]
    assert main(train + ["--data", str(raw), "--max-steps", "1"]) == 0
    last = (run / "stage1" / "last.pt").read_bytes()
    capsys.readouterr()
    assert main(train + ["--data", str(raw)]) == 2
    assert "run/stage1: holds the outputs of an earlier run" in one_error_line(capsys, "train")
    for more, difference in ((["--seed", "3"], "runtime.seed: 0 -> 3"),
                             (["--bf16"], "runtime.bf16: False -> True"),
                             (["--data", str(other)], f"data: '{raw}' -> '{other}'")):
        given = ["--data", str(raw)] if "--data" not in more else []
        assert main(train + given + more + ["--resume"]) == 2
        assert difference in one_error_line(capsys, "train"), more
    assert (run / "stage1" / "last.pt").read_bytes() == last    # refused before any step
    stale = run / "stage1" / ".last.pt.abcd1234.tmp"
    stale.write_bytes(b"PK\x03\x04 half a checkpoint")
    saved = run / "stage1" / "config.json"      # as a run written before the field existed
    older = json.loads(saved.read_text())
    assert older["options"].pop("stereo_census_weight") == 0.0
    saved.write_text(json.dumps(older))
    assert main(train + ["--data", str(raw), "--resume"]) == 0
    assert not stale.exists()                                   # cleaned at the start
    assert torch.load(run / "stage1" / "last.pt", weights_only=True)["step"] == 2
    assert main(train + ["--data", str(other), "--overwrite", "--max-steps", "1"]) == 0
    assert json.loads((run / "run.json").read_text())["data"] == str(other.resolve())


def test_export_does_not_replace_its_own_source(tmp_path, capsys):
    run = tmp_path / "run" / "stage1"
    run.mkdir(parents=True)
    stage1 = Path(__file__).resolve().parents[2] / "data_samples" / "checkpoints" / "stage1.pt"
    (run / "last.pt").write_bytes(stage1.read_bytes())
    before = (run / "last.pt").read_bytes()
    assert main(["export", str(tmp_path / "run"), str(run / "last.pt")]) == 2
    assert "last.pt: the checkpoint itself; the export would replace it" in \
        one_error_line(capsys, "export")
    assert (run / "last.pt").read_bytes() == before


def test_train_plans_to_the_configs_minutes_unless_told_not_to(tmp_path, capsys):
    """A config with schedule.stage_minutes (the tutorial preset: 10 per stage) is planned by
    default; --minutes plans to another budget; --no-plan keeps the step counts."""
    raw = tmp_path / "raw"
    assert render(raw, "raw") == 0
    stage = StageConfig(400, (Phase(0, 64, 32, 2),), val_every=0)
    config = tiny_config(stage, minutes=(0.05, 1.0, 1.0))
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(config_to_dict(config)))
    base = ["train", "--stage", "1", "--config", str(path), "--data", str(raw), "--no-val",
            "--no-progress", "--overwrite"]
    assert main(base + ["--out", str(tmp_path / "a")]) == 0
    plan = json.loads((tmp_path / "a" / "stage1" / "plan.json").read_text())
    # the stage's budget is what is left of the run's clock when it starts: the minutes less the
    # microseconds since run_all started it (more on a loaded host; an exact 3.0 failed there)
    assert 2.5 < plan["budget_s"] <= 3.0 and plan["planned_steps"] < 400
    assert "stage 1: plan" in capsys.readouterr().out
    assert main(base + ["--out", str(tmp_path / "b"), "--minutes", "0.1"]) == 0
    assert 5.5 < json.loads((tmp_path / "b" / "stage1" / "plan.json").read_text())["budget_s"] \
        <= 6.0
    assert main(base + ["--out", str(tmp_path / "c"), "--no-plan", "--max-steps", "2"]) == 0
    assert not (tmp_path / "c" / "stage1" / "plan.json").exists()
    # the same recipe resumes its planned run (the saved config is the scaled one); another
    # recipe is still refused
    resume = [a for a in base if a != "--overwrite"] + ["--out", str(tmp_path / "a"),
                                                       "--resume"]
    assert main(resume) == 0
    other = tmp_path / "other.json"
    other.write_text(json.dumps(config_to_dict(config.with_stage(1, lr=5e-4))))
    capsys.readouterr()
    assert main([a if a != str(path) else str(other) for a in resume]) == 2
    assert "schedule.stage1.lr: 0.0001 -> 0.0005" in one_error_line(capsys, "train")
