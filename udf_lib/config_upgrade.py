"""Reading the training configs of older runs: the flat dicts that ``config.json`` files and
checkpoints held before the configuration had groups (the shipped checkpoints among them).

:func:`upgrade_config_dict` maps each flat key to its dotted path in :class:`udf_lib.train_config
.TrainConfig` (:data:`FLAT_PATHS`) and turns the network preset name into the networks' full
configurations. An option that has since been removed is accepted at its "off" value and refused
with one line otherwise.
"""
from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any, Mapping

from .models.config import MotionNetConfig, PWCDispConfig, PWCFlowConfig

__all__ = ["FLAT_PATHS", "REMOVED_OPTIONS", "upgrade_config_dict"]

#: Flat key of an older config -> its dotted path now.
FLAT_PATHS: Mapping[str, str] = {
    "name": "name", "size": "data.size", "split": "data.split", "augment": "data.augment",
    "time_swap_stages": "data.time_swap_stages", "loss": "loss",
    "align_selection": "alignment.selection", "align_iterations": "alignment.iterations",
    "stage1": "schedule.stage1", "stage2": "schedule.stage2", "stage3": "schedule.stage3",
    "stage_minutes": "schedule.stage_minutes", "seed": "runtime.seed", "bf16": "runtime.bf16",
    "bf16_stages": "runtime.bf16_stages", "channels_last": "runtime.channels_last",
    "max_nonfinite": "runtime.max_nonfinite",
    "flow_both_directions": "options.flow_both_directions",
    "stage3_flow_backward": "options.stage3_flow_backward",
    "census_weight": "options.census_weight",
    "stereo_census_weight": "options.stereo_census_weight",
    "photometric_augment": "options.photometric_augment",
}
#: Options that older configs may hold and that no longer exist -> the value that meant "off".
REMOVED_OPTIONS: Mapping[str, Any] = {"consistency_gate": "none"}
#: Older string options -> their boolean option now, by value.
_CHOICES = {"rigid_depth_gate": ("options.rigid_depth_gate",
                                 {"none": False, "pose_rivals_flow": True}),
            "disp_pyramid_init": ("options.disp_from_flow",
                                  {"random": False, "flow_net": True})}
#: Keys that only shape the networks (:func:`_networks`).
_NETWORK_KEYS = ("networks", "network_width", "normalize_features")


def _networks(d: Mapping[str, Any]) -> dict[str, Any]:
    """The three networks' configurations of a flat config's preset name, width and feature
    normalisation, as plain dicts."""
    name, width = d["networks"], d.get("network_width")
    if name not in ("paper", "tutorial"):
        raise ValueError(f"networks must be 'paper' or 'tutorial', got {name!r}")
    size = {} if width is None else {"width": width}
    pwc = dict(size, normalize_features=True) if d.get("normalize_features") else size
    configs = {"flow": replace(PWCFlowConfig.preset(name), **pwc),
               "disp": replace(PWCDispConfig.preset(name), **pwc),
               "pose": replace(MotionNetConfig.preset(name), **size)}
    return {k: asdict(v) for k, v in configs.items()}


def _put(tree: dict[str, Any], path: str, value: Any) -> None:
    *groups, leaf = path.split(".")
    for g in groups:
        tree = tree.setdefault(g, {})
    tree[leaf] = value


def upgrade_config_dict(d: Mapping[str, Any]) -> dict[str, Any]:
    """``d`` in the grouped layout: unchanged where it already is (its ``networks`` is a dict),
    else every flat key moved to its path.

    Raises:
        ValueError: a removed option set to something other than off, an unknown value of a
            former string option, or an unknown flat key (each named).
    """
    if not isinstance(d.get("networks", {}), str):
        return dict(d)
    out: dict[str, Any] = {"networks": _networks(d)}
    for key, value in d.items():
        if key in _NETWORK_KEYS:
            continue
        if key in REMOVED_OPTIONS:
            if value != REMOVED_OPTIONS[key]:
                raise ValueError(f"the option {key}={value!r} was removed (it measured no "
                                 f"gain); only {REMOVED_OPTIONS[key]!r} is read")
        elif key in _CHOICES:
            path, values = _CHOICES[key]
            if value not in values:
                raise ValueError(f"{key}={value!r} is not read any more; known values: "
                                 f"{', '.join(map(repr, values))}")
            _put(out, path, values[value])
        elif key == "loss" and isinstance(value, Mapping) and "lambda_move" in value:
            loss = dict(value)
            _put(out, "options.lambda_move", loss.pop("lambda_move"))
            out["loss"] = loss
        elif key in FLAT_PATHS:
            _put(out, FLAT_PATHS[key], value)
        else:
            raise ValueError(f"unknown keys ['{key}']")
    return out
