"""Write the training configs of the full CPU recipe (``experiments/full_cpu.sh``) as JSON.

* ``full_cpu.json``: the ``tutorial`` preset, steps only (no class-time plan: the recipe runs
  every step on any machine) and float32 throughout (the same numbers on every CPU), with stage 1
  x1.5 (2400 steps, 208x64x8 until step 1200) and stages 2 and 3 as the preset (1500 and 1000
  steps): 81 minutes of training wall time on a 2-core AVX2 CPU, Stereo-only included (median
  steps 0.54 s in stage 1, 0.78 s in stage 2, 1.35 s in stage 3; RESULTS.md).
* ``stereo_only.json``: stage 2 of the same with ``lambda_rig = 0`` and half the steps: PWC-Disp
  with the stereo loss alone (the paper's "Stereo-only" row of Table 2).
* ``pwc_longer.json`` (ablation for claim 3): stage 1 continued from the recipe's PWC-only
  checkpoint on exactly stage 3's schedule with the stage-1 loss alone: does the Full model's
  flow beat PWC-only because of stage 3's losses, or only because it trained longer?
* ``ungated.json`` (ablation for claim 4): stage 2 with the paper's ungated rigid term
  (``options.rigid_depth_gate = false``) from the same stage-1 checkpoint: the lever's row.
* ``moving.json`` (lever for claim 6): stage 3 from the recipe's stage-2 checkpoint with the
  moving region's own photometric term (``options.lambda_move = 1``): does more weight on the
  moving objects' flow give a better motion mask?
* ``align_iter.json`` (lever for claims 2, 4 and 5): stage 3 from the recipe's stage-2 checkpoint
  with the rigid alignment choosing its region three times (``alignment.iterations = 3``, ICP-like):
  the first region, ranked with the MotionNet pose, inherits the stage-1 flow's shortfall on near
  pixels (the aligned rigid flow is too short near the camera, ``experiments/depth_bias.py``) and
  the stage-3 rigid terms then push the depth too far.

* ``flow_backward.json`` (claims 2-4): stage 3 from the recipe's stage-2 checkpoint
  with stage 1's loss on the backward flow as well (``options.stage3_flow_backward``): the
  paper's stage 3 trains ``F12`` alone, so nothing trains the ``F21`` whose occlusion mask ``O1``
  weighs every stage-3 term; in class time it kept the flow at its start (benchmarks/README.md).
* ``census.json`` (the real-frame target): stage 3 from the recipe's stage-2
  checkpoint with a census term on the flow's and on the stereo reconstructions
  (``options.census_weight = options.stereo_census_weight = 1``, UnFlow's): the real-frame gap
  was traced to sub-pixel precision on the pixels where the networks and OpenCV agree
  (RESULTS.md), and census compares local structure, not brightness.

Each file is :func:`~udf_lib.train_config.config_to_dict` of its config: the nested layout of
``udf config show`` (``udf train --config experiments/NAME.json`` reads it). Run from the
repository root: ``python experiments/make_configs.py`` (the shell recipe does).
"""
from __future__ import annotations

import json
from pathlib import Path

from udf_lib.train_config import TrainConfig, config_to_dict

HERE = Path(__file__).resolve().parent


def configs() -> dict[str, TrainConfig]:
    """The eight configs by file stem."""
    # the preset as it is (stage 1's 416 x 128 phase from half its steps and the PWC networks'
    # feature normalisation, as the class-time runs measured them best)
    base = TrainConfig.preset("tutorial").set("schedule.stage_minutes", None) \
        .set("runtime.bf16_stages", ())
    full = base.scaled_schedule((1.5, 1.0, 1.0)).set("name", "full_cpu")
    stereo = full.scaled_schedule((1.0, 0.5, 1.0)).set("name", "stereo_only") \
        .set("loss.lambda_rig", 0.0)
    longer = full.set("name", "pwc_longer").set("schedule.stage1", full.stage(3))
    ungated = full.set("name", "ungated").set("options.rigid_depth_gate", False)
    moving = full.set("name", "moving").set("options.lambda_move", 1.0)
    align_iter = full.set("name", "align_iter").set("alignment.iterations", 3)
    flow_backward = full.set("name", "flow_backward").set("options.stage3_flow_backward", True)
    census = full.set("name", "census").set("options.census_weight", 1.0) \
        .set("options.stereo_census_weight", 1.0)
    return {"full_cpu": full, "stereo_only": stereo, "pwc_longer": longer, "ungated": ungated,
            "moving": moving, "align_iter": align_iter, "flow_backward": flow_backward,
            "census": census}


def main() -> None:
    for name, cfg in configs().items():
        path = HERE / f"{name}.json"
        path.write_text(json.dumps(config_to_dict(cfg), indent=1) + "\n")
        steps = "/".join(str(cfg.stage(s).steps) for s in (1, 2, 3))
        print(f"wrote {path}: steps {steps}")


if __name__ == "__main__":
    main()
