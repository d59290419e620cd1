"""The runs a sweep makes (udf_lib.sweep.grid): values as udf train --set reads them, every
combination and seed once, and a bad key or value refused before anything trains."""
from __future__ import annotations

import pytest

from udf_lib.config_paths import ConfigError
from udf_lib.sweep import parse_axis, sweep_runs
from udf_lib.train_config import TrainConfig


def test_values_are_read_as_json_and_lists_keep_their_brackets():
    assert parse_axis("loss.lambda_sm=2,10,0.5").values == (2, 10, 0.5)
    assert parse_axis("loss.photometric=original, paper").values == ("original", "paper")
    assert parse_axis("data.size=[208,64],[416,128]").values == ([208, 64], [416, 128])
    assert parse_axis("options.census_weight=1").values == (1,)


@pytest.mark.parametrize("text, words", [("loss.lambda_sm", "KEY=V1,V2"),
                                          ("=2,10", "KEY=V1,V2"),
                                          ("loss.lambda_sm=2,,10", "empty value"),
                                          ("loss.lambda_sm=2,2", "given twice")])
def test_a_malformed_set_is_one_line(text, words):
    with pytest.raises(ConfigError, match=words) as e:
        parse_axis(text)
    assert "\n" not in str(e.value)


def test_every_combination_and_seed_is_one_run_with_its_settings_applied():
    base = TrainConfig.preset("tutorial")
    runs = sweep_runs(base, [parse_axis("loss.lambda_sm=2,10"),
                             parse_axis("options.census_weight=0,1"),
                             parse_axis("loss.alpha=0.5")], seeds=2)
    assert len(runs) == 2 * 2 * 2
    combos = {(r.config.loss.lambda_sm, r.config.options.census_weight, r.seed) for r in runs}
    assert combos == {(a, b, s) for a in (2.0, 10.0) for b in (0.0, 1.0)
                      for s in (base.runtime.seed, base.runtime.seed + 1)}
    assert all(r.config.loss.alpha == 0.5 and r.config.runtime.seed == r.seed for r in runs)
    # the label names the swept keys (not the fixed one) and the seed; folder names differ
    assert runs[0].label == "loss.lambda_sm=2, options.census_weight=0, seed=0"
    assert len({r.name for r in runs}) == len(runs)
    assert all("/" not in r.name and " " not in r.name for r in runs)


@pytest.mark.parametrize("sets, words", [
    (["loss.lambda_sm=2,abc"], "loss.lambda_sm=abc: loss.lambda_sm: expected float"),
    (["loss.lambda_smooth=2,10"], "unknown configuration key 'loss.lambda_smooth'"),
    (["loss.lambda_sm=2", "loss.lambda_sm=10"], "given twice"),
    ([], "at least one")])
def test_a_bad_key_or_value_names_it_in_one_line(sets, words):
    with pytest.raises(ConfigError, match=words) as e:
        sweep_runs(TrainConfig.preset("tutorial"), [parse_axis(t) for t in sets])
    assert "\n" not in str(e.value)
