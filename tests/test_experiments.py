"""The experiment configs in ``experiments/*.json`` are what ``experiments/make_configs.py``
writes (a stale JSON would silently train something else than RESULTS.md describes), and each
ablation changes exactly its one lever against the recipe."""
from __future__ import annotations

import importlib.util
import json
from dataclasses import replace
from pathlib import Path

import pytest

from udf_lib.train_config import config_to_dict, load_config

ROOT = Path(__file__).resolve().parent.parent


def _make_configs():
    spec = importlib.util.spec_from_file_location("make_configs",
                                                  ROOT / "experiments" / "make_configs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.configs()


CONFIGS = _make_configs()


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_json_is_what_make_configs_writes(name):
    path = ROOT / "experiments" / f"{name}.json"
    assert json.loads(path.read_text()) == json.loads(json.dumps(config_to_dict(CONFIGS[name])))
    assert load_config(str(path)) == CONFIGS[name]


def test_every_json_is_written_by_make_configs():
    assert {p.stem for p in (ROOT / "experiments").glob("*.json")} == set(CONFIGS)


def test_levers_change_one_thing():
    full = CONFIGS["full_cpu"]
    assert full.rigid_depth_gate == "pose_rivals_flow" and full.loss.lambda_move == 0
    assert CONFIGS["ungated"] == replace(full, name="ungated", rigid_depth_gate="none")
    assert CONFIGS["moving"] == replace(full, name="moving",
                                        loss=replace(full.loss, lambda_move=1.0))
    assert CONFIGS["stereo_only"].loss.lambda_rig == 0 and full.loss.lambda_rig > 0
    assert CONFIGS["pwc_longer"].stage1 == full.stage3
