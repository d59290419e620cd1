"""Tests of the configuration surface: every field of :class:`udf_lib.train_config.TrainConfig`
by its dotted path (:meth:`TrainConfig.set`, :mod:`udf_lib.config_paths`), the two presets, the
flat dicts of older runs (:mod:`udf_lib.config_upgrade`) and ``udf config`` / ``udf train
--set`` on the command line."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from udf_lib.checkpoints import load_checkpoint
from udf_lib.cli import main
from udf_lib.config_paths import ConfigError, leaves, parse_assignment
from udf_lib.train_config import (TUTORIAL_CHANGES, NetworksConfig, TrainConfig, config_from_dict,
                                  config_to_dict, load_config)

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "data_samples" / "checkpoints"

#: ``experiments/full_cpu.json`` as it was before the config had groups (a flat dict, as the
#: ``config.json`` of older runs and the shipped checkpoints hold it).
FLAT_FULL_CPU = {
    "name": "full_cpu", "size": [416, 128], "networks": "tutorial",
    "stage1": {"steps": 2400, "phases": [
        {"start_step": 0, "width": 208, "height": 64, "batch_size": 8},
        {"start_step": 1200, "width": 416, "height": 128, "batch_size": 4}],
        "lr": 0.001, "warmup_steps": 30, "val_every": 480, "checkpoint_every": 150,
        "cooldown_steps": 900, "cooldown_factor": 0.1},
    "stage2": {"steps": 1500, "phases": [
        {"start_step": 0, "width": 416, "height": 128, "batch_size": 4}],
        "lr": 0.0002, "warmup_steps": 50, "val_every": 300, "checkpoint_every": 100,
        "cooldown_steps": 500, "cooldown_factor": 0.1},
    "stage3": {"steps": 1000, "phases": [
        {"start_step": 0, "width": 416, "height": 128, "batch_size": 4}],
        "lr": 0.0001, "warmup_steps": 300, "val_every": 500, "checkpoint_every": 100,
        "cooldown_steps": 0, "cooldown_factor": 0.1},
    "loss": {"lambda_sm": 10.0, "lambda_st": 1.0, "lambda_rig": 10.0, "lambda_con": 0.01,
             "alpha": 0.85, "beta": 10.0, "delta": 4.0, "visible_threshold": 0.5,
             "stereo_smooth_weight": 10.0, "stereo_lr_weight": 1.0, "photometric": "original",
             "smooth_flow_scale": 0.025, "consistency_penalty": "charbonnier",
             "stereo_scale_weights": "original", "rig1_depth_gradient": False,
             "lambda_move": 0.0},
    "network_width": None, "flow_both_directions": True, "census_weight": 0.0,
    "stereo_census_weight": 0.0, "bf16": False, "bf16_stages": [], "channels_last": True,
    "seed": 0, "augment": True, "photometric_augment": False, "time_swap_stages": [1],
    "align_selection": "paper", "align_iterations": 1, "max_nonfinite": 20, "split": "all",
    "stage_minutes": None, "rigid_depth_gate": "pose_rivals_flow", "consistency_gate": "none",
    "stage3_flow_backward": False, "disp_pyramid_init": "flow_net", "normalize_features": True,
}


def changed(a: TrainConfig, b: TrainConfig) -> set[str]:
    """The dotted paths where ``a`` and ``b`` differ."""
    la, lb = dict(leaves(a)), dict(leaves(b))
    assert la.keys() == lb.keys()
    return {path for path in la if la[path] != lb[path]}


def one_line(e: pytest.ExceptionInfo) -> str:
    text = str(e.value)
    assert text and "\n" not in text, text
    return text


# ------------------------------------------------------------------------------ set by path


@pytest.mark.parametrize("path, value", [("loss.lambda_sm", 5.0), ("schedule.stage1.lr", 3e-4),
                                         ("networks.flow.width", 0.5),
                                         ("options.census_weight", 1.0)])
def test_set_changes_the_one_field_at_its_path(path, value):
    config = TrainConfig.preset("tutorial")
    before = config_to_dict(config)
    new = config.set(path, value)
    assert dict(leaves(new))[path] == value
    assert changed(config, new) == {path}
    assert config_to_dict(config) == before                  # a copy: the original is kept
    assert config_from_dict(config_to_dict(new)) == new


def test_set_reaches_the_objects_that_read_the_field():
    config = TrainConfig.preset("paper")
    assert config.set("loss.lambda_sm", 5).loss.lambda_sm == 5.0            # ints read as floats
    assert isinstance(config.set("loss.lambda_sm", 5).loss.lambda_sm, float)
    assert config.set("schedule.stage1.lr", 3e-4).stage(1).lr == 3e-4
    assert config.set("schedule.stage1.lr", 3e-4).stage(2).lr == 1e-4
    assert config.set("networks.flow.width", 0.5).networks.flow.width == 0.5
    assert config.set("networks.flow.width", 0.5).networks.disp.width == 1.0
    assert config.set("options.census_weight", 1).options.census_weight == 1.0
    assert config.set("data.size", [416, 128]).data.size == (416, 128)      # lists as tuples
    assert config.set("data.standing", 0.2).data.standing == 0.2
    group = config.set("alignment", {"selection": "relative", "iterations": 2})
    assert (group.alignment.selection, group.alignment.iterations) == ("relative", 2)


@pytest.mark.parametrize("path, where, valid", [
    ("loss.lambda_smooth", "of loss", ["lambda_sm", "lambda_st", "alpha", "photometric"]),
    ("schedule.stage1.learning_rate", "of schedule.stage1", ["lr", "steps", "warmup_steps"]),
    ("networks.depth.width", "of networks", ["flow", "disp", "pose"]),
    ("seeds", "", ["data", "networks", "loss", "alignment", "schedule", "runtime", "options"]),
    ("consistency_gate", "", ["options", "runtime"]),            # removed: no key at all
])
def test_an_unknown_key_is_one_line_naming_the_valid_keys(path, where, valid):
    with pytest.raises(ConfigError) as e:
        TrainConfig.preset("tutorial").set(path, 1)
    text = one_line(e)
    prefix = f"unknown configuration key {path!r}; valid keys{' ' + where if where else ''}: "
    assert text.startswith(prefix), text
    listed = text[len(prefix):].split(", ")
    assert set(valid) <= set(listed)


def test_a_path_below_a_value_is_one_line():
    with pytest.raises(ConfigError) as e:
        TrainConfig.preset("tutorial").set("loss.lambda_sm.x", 1.0)
    assert "'loss.lambda_sm.x'" in one_line(e) and "loss.lambda_sm is a value" in one_line(e)


@pytest.mark.parametrize("path, value, message", [
    ("loss.lambda_sm", "abc", "loss.lambda_sm: expected float, got 'abc'"),
    ("runtime.seed", 1.5, "runtime.seed: expected int, got 1.5"),
    ("runtime.seed", True, "runtime.seed: expected int, got True"),
    ("options.rigid_depth_gate", 3, "options.rigid_depth_gate: expected bool, got 3"),
    ("options.rigid_depth_gate", "pose_rivals_flow", "options.rigid_depth_gate: expected bool"),
    ("schedule.stage1.lr", "fast", "schedule.stage1.lr: expected float, got 'fast'"),
    ("data.size", [416], "data.size: expected 2 values"),
    ("data.size", [420, 128], "data.size must be multiples of 8"),
    ("alignment.selection", "nearest", "alignment.selection must be one of"),
    ("options.census_weight", -1.0, "options.census_weight must be >= 0"),
    ("data.standing", 1.0, "data.standing must be a probability in [0, 1)"),
])
def test_a_wrong_value_is_one_line_naming_the_key(path, value, message):
    config = TrainConfig.preset("tutorial")
    with pytest.raises(ConfigError) as e:
        config.set(path, value)
    assert message in one_line(e)
    assert path in one_line(e)


@pytest.mark.parametrize("text, expected", [
    ("loss.lambda_sm=5", ("loss.lambda_sm", 5)),
    (" loss.lambda_sm = 2.5 ", ("loss.lambda_sm", 2.5)),
    ("options.rigid_depth_gate=false", ("options.rigid_depth_gate", False)),
    ("schedule.stage_minutes=null", ("schedule.stage_minutes", None)),
    ("data.size=[416, 128]", ("data.size", [416, 128])),
    ("data.size=416,128", ("data.size", [416, 128])),
    ("alignment.selection=relative", ("alignment.selection", "relative")),
    ('name="my run"', ("name", "my run")),
    ("name=a=b", ("name", "a=b")),
])
def test_parse_assignment_reads_json_lists_and_strings(text, expected):
    assert parse_assignment(text) == expected


@pytest.mark.parametrize("text", ["loss.lambda_sm", "=5", " =5", ""])
def test_parse_assignment_refuses_what_is_no_assignment(text):
    with pytest.raises(ConfigError, match="expected KEY=VALUE") as e:
        parse_assignment(text)
    one_line(e)


# ------------------------------------------------------------------------------ the presets


def test_the_tutorial_preset_is_the_paper_preset_with_its_changes():
    paper, tutorial = TrainConfig.preset("paper"), TrainConfig.preset("tutorial")
    applied = paper
    for path, value in TUTORIAL_CHANGES.items():
        applied = applied.set(path, value)
    assert applied == tutorial and applied != paper
    # they differ in the leaves under the changed paths, and each change changes something
    differ = changed(paper, tutorial)
    under = {key: {p for p in differ if p == key or p.startswith(key + ".")}
             for key in TUTORIAL_CHANGES}
    assert set().union(*under.values()) == differ
    assert all(under.values()), [k for k, v in under.items() if not v]
    assert {"data.size", "schedule.stage1.lr", "networks.flow.width", "options.disp_from_flow",
            "loss.smooth_flow_scale", "runtime.channels_last"} <= differ
    assert "runtime.seed" not in differ and "alignment.selection" not in differ


def test_the_paper_preset_is_the_papers_recipe():
    paper = TrainConfig.preset("paper")
    assert paper.data.size == (832, 256) and paper.data.split == "paper"
    assert paper.networks == NetworksConfig.preset("paper")
    assert all(paper.stage(s).steps == 200_000 and paper.stage(s).lr == 1e-4 for s in (1, 2, 3))
    options = dict(leaves(paper.options))
    assert not any(options.values()), options                # every option off
    assert paper.schedule.stage_minutes is None


@pytest.mark.parametrize("name", ["paper", "tutorial"])
def test_a_preset_round_trips_through_a_dict_and_json(name):
    config = TrainConfig.preset(name)
    assert config_from_dict(config_to_dict(config)) == config
    assert config_from_dict(json.loads(json.dumps(config_to_dict(config)))) == config
    assert config_from_dict(config_to_dict(config.set("runtime.seed", 3))) != config


def test_an_unknown_or_missing_key_of_a_nested_dict_is_refused():
    d = config_to_dict(TrainConfig.preset("tutorial"))
    d["loss"]["lambda_smooth"] = 1.0
    with pytest.raises(ValueError, match="unknown configuration key 'loss.lambda_smooth'; "
                                         "valid keys of loss: ") as e:
        config_from_dict(d)
    one_line(e)
    d = config_to_dict(TrainConfig.preset("tutorial"))
    del d["data"]["size"]
    with pytest.raises(ValueError, match="size") as e:
        config_from_dict(d)
    one_line(e)


# ------------------------------------------------------------------- older (flat) configs


def test_an_old_flat_config_loads_as_its_nested_form():
    """experiments/full_cpu.json before the groups, and as make_configs.py writes it now."""
    old = config_from_dict(FLAT_FULL_CPU)
    nested = json.loads((ROOT / "experiments" / "full_cpu.json").read_text())
    assert isinstance(nested["networks"], dict)
    assert old == config_from_dict(nested) == load_config(str(ROOT / "experiments" /
                                                              "full_cpu.json"))
    assert config_from_dict(config_to_dict(old)) == old
    # the flat values where they moved to
    assert old.data.size == (416, 128) and old.data.time_swap_stages == (1,)
    assert old.networks == NetworksConfig.preset("tutorial", normalize_features=True)
    assert old.options.rigid_depth_gate and old.options.disp_from_flow
    assert old.options.flow_both_directions and old.options.lambda_move == 0.0
    assert old.alignment.iterations == 1 and old.runtime.channels_last
    assert old.stage(1).steps == 2400 and old.stage(1).phases[1].start_step == 1200


def test_old_flat_values_map_to_the_options_now():
    flat = dict(FLAT_FULL_CPU, rigid_depth_gate="none", disp_pyramid_init="random",
                network_width=0.5, normalize_features=False, seed=7, align_selection="relative",
                loss=dict(FLAT_FULL_CPU["loss"], lambda_move=2.0), stage_minutes=[1, 2, 3])
    config = config_from_dict(flat)
    assert not config.options.rigid_depth_gate and not config.options.disp_from_flow
    assert config.networks == NetworksConfig.preset("tutorial", width=0.5)
    assert config.runtime.seed == 7 and config.alignment.selection == "relative"
    assert config.options.lambda_move == 2.0
    assert config.schedule.stage_minutes == (1.0, 2.0, 3.0)
    without = {k: v for k, v in FLAT_FULL_CPU.items() if k != "normalize_features"}
    assert not config_from_dict(without).networks.flow.normalize_features   # written before it


#: the flat configs that checkpoints exported before the configuration's groups carry (those of
#: four earlier shipped checkpoints, copied from them)
FLAT_CHECKPOINT_CONFIGS = json.loads(
    (ROOT / "tests" / "fixtures" / "flat_checkpoint_configs.json").read_text())


@pytest.mark.parametrize("name", ["stage1", "stage2", "stage3", "stereo_only"])
def test_flat_checkpoint_configs_of_earlier_exports_load(name):
    flat = FLAT_CHECKPOINT_CONFIGS[name]
    assert isinstance(flat["networks"], str)                 # written before the groups
    config = config_from_dict(flat)
    assert config.data.size == (416, 128) and config.options.disp_from_flow
    assert config.networks == NetworksConfig.preset("tutorial", normalize_features=True)
    assert config_from_dict(json.loads(json.dumps(config_to_dict(config)))) == config


@pytest.mark.parametrize("name", ["stage1", "stage2", "stage3", "stereo_only"])
def test_the_shipped_checkpoints_configs_load_and_round_trip(name):
    stored = load_checkpoint(SHIPPED / f"{name}.pt")["config"]
    config = config_from_dict(stored)
    assert config.data.size == (416, 128) and config.options.disp_from_flow
    assert config_from_dict(json.loads(json.dumps(config_to_dict(config)))) == config


@pytest.mark.parametrize("key, value, message", [
    ("consistency_gate", "rigid_beats_flow", "the option consistency_gate='rigid_beats_flow' "
                                             "was removed"),
    ("rigid_depth_gate", "closed", "rigid_depth_gate='closed' is not read any more"),
    ("rigid_depth_gate", "pose_beats_identity", "rigid_depth_gate='pose_beats_identity' is not"),
    ("disp_pyramid_init", "flow", "disp_pyramid_init='flow' is not read any more"),
    ("nonsense", 1, "nonsense"),
])
def test_a_removed_option_set_on_is_refused_in_one_line(key, value, message):
    with pytest.raises(ValueError) as e:
        config_from_dict(dict(FLAT_FULL_CPU, **{key: value}))
    assert message in one_line(e)


def test_a_removed_option_at_its_off_value_is_read():
    assert config_from_dict(dict(FLAT_FULL_CPU, consistency_gate="none")) == \
        config_from_dict({k: v for k, v in FLAT_FULL_CPU.items() if k != "consistency_gate"})


# ---------------------------------------------------------------------------- command line


def test_udf_config_show_prints_every_field_as_set_reads_it(capsys):
    assert main(["config", "show", "tutorial"]) == 0
    lines = capsys.readouterr().out.splitlines()
    tutorial = TrainConfig.preset("tutorial")
    assert [line.split(" = ")[0] for line in lines] == [p for p, _ in leaves(tutorial)]
    assert "data.size = [416, 128]" in lines and 'name = "tutorial"' in lines
    assert "options.rigid_depth_gate = true" in lines
    assert "schedule.stage_minutes = [10.0, 10.0, 10.0]" in lines
    # each line is an assignment that --set takes back: applied to paper, they give tutorial
    config = TrainConfig.preset("paper")
    for line in lines:
        config = config.set(*parse_assignment(line.replace(" = ", "=", 1)))
    assert config == tutorial


def test_udf_config_show_applies_set_and_reads_a_json_file(tmp_path, capsys):
    assert main(["config", "show", "paper", "--set", "loss.lambda_sm=5",
                 "--set", "alignment.selection=relative"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "loss.lambda_sm = 5.0" in lines and 'alignment.selection = "relative"' in lines
    path = tmp_path / "c.json"
    path.write_text(json.dumps(FLAT_FULL_CPU))
    assert main(["config", "show", str(path)]) == 0
    assert 'name = "full_cpu"' in capsys.readouterr().out.splitlines()


def test_udf_config_diff_prints_only_the_differing_fields(capsys):
    assert main(["config", "diff", "paper", "tutorial"]) == 0
    lines = capsys.readouterr().out.splitlines()
    paper, tutorial = TrainConfig.preset("paper"), TrainConfig.preset("tutorial")
    assert {line.split(": ")[0] for line in lines} == changed(paper, tutorial)
    assert len(lines) == len(changed(paper, tutorial))
    assert "data.size: [832, 256] -> [416, 128]" in lines
    assert "options.disp_from_flow: false -> true" in lines
    assert not any(line.startswith("runtime.seed") for line in lines)
    assert main(["config", "diff", "tutorial", "tutorial"]) == 0
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("setting, message", [
    ("loss.lambda_smooth=5", "unknown configuration key 'loss.lambda_smooth'; valid keys of "
                             "loss: "),
    ("loss.lambda_sm=abc", "loss.lambda_sm: expected float, got 'abc'"),
    ("runtime.seed=1.5", "runtime.seed: expected int, got 1.5"),
    ("loss.lambda_sm", "expected KEY=VALUE"),
])
def test_udf_train_set_with_a_bad_key_or_value_is_exit_2_and_one_line(setting, message, capsys,
                                                                      tmp_path):
    out = tmp_path / "run"
    assert main(["train", "--stage", "1", "--set", setting, "--out", str(out), "--no-val",
                 "--no-plan", "--max-steps", "1", "--no-progress"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "\n" not in err and err.startswith("udf train: error: "), captured
    assert message in err
    assert not out.exists()                                  # refused before the run folder


def test_udf_config_show_with_an_unknown_key_is_exit_2_and_one_line(capsys):
    assert main(["config", "show", "tutorial", "--set", "nonsense=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("udf config: error: unknown configuration key "
                                              "'nonsense'; valid keys: ")


def test_udf_config_show_into_a_reader_that_stops_early_ends_quietly():
    """`udf config show tutorial | true`: a reader gone before the output is written (a closed
    pipe) is no error: exit 0, nothing on stderr."""
    import subprocess
    import sys
    shell = f"{sys.executable} -m udf_lib.cli config show tutorial | true; exit ${{PIPESTATUS[0]}}"
    done = subprocess.run(["bash", "-c", shell], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stderr == ""
