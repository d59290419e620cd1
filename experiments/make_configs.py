"""Write the training configs of the full CPU recipe (``experiments/full_cpu.sh``) as JSON.

* ``full_cpu.json``: the ``tutorial`` preset with a longer schedule sized for about 75 minutes
  of training on a 2-core CPU: stage 1 4500 steps (the first 1500 at 208x64: the preset's
  schedule x2, cut at 4500), stage 2 the preset's 1500 steps, stage 3 x1.2 (1200 steps).
  Everything else is the preset's.
* ``stereo_only.json``: the same, with ``lambda_rig = 0``: stage 2 then trains PWC-Disp with
  the stereo loss alone (the paper's "Stereo-only" row of Table 2), 750 steps.
* ``pwc_longer.json`` (ablation for claim 3): stage 1 continued from the recipe's PWC-only
  checkpoint on exactly stage 3's schedule (1200 steps, lr 1e-4, 24-step warm-up, fresh Adam)
  with the stage-1 loss alone: does the Full model's flow beat PWC-only because of stage 3's
  losses, or only because it trained longer?

Run from the repository root: ``python experiments/make_configs.py`` (the shell recipe does).
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from udf_lib.train_config import Phase, StageConfig, TrainConfig, config_to_dict

HERE = Path(__file__).resolve().parent

#: Stage 1 of the ``tutorial`` preset when the recipe's results (``RESULTS.md``, the shipped
#: checkpoints) were measured: 3000 steps, constant lr, float32. The preset's stage 1 has since
#: been re-sized for the 10-minute target (cool-down, bf16 autocast); the recipe keeps the
#: schedule its results came from.
RECIPE_STAGE1 = StageConfig(3000, (Phase(0, 208, 64, 8), Phase(750, 416, 128, 4)), lr=1e-3,
                            warmup_steps=20, val_every=250, checkpoint_every=100)


def main() -> None:
    base = replace(TrainConfig.preset("tutorial"), stage1=RECIPE_STAGE1, bf16_stages=())
    full = replace(base.scaled_schedule((2.0, 1.0, 1.2)), name="full_cpu").with_stage(1, steps=4500)
    stereo = replace(base.scaled_schedule((2.0, 0.5, 1.2)), name="stereo_only",
                     loss=replace(base.loss, lambda_rig=0.0)).with_stage(1, steps=4500)
    longer = replace(full, name="pwc_longer", stage1=full.stage3)
    for name, cfg in (("full_cpu", full), ("stereo_only", stereo), ("pwc_longer", longer)):
        path = HERE / f"{name}.json"
        path.write_text(json.dumps(config_to_dict(cfg), indent=1) + "\n")
        print(f"wrote {path}: steps {cfg.stage1.steps}/{cfg.stage2.steps}/{cfg.stage3.steps}")


if __name__ == "__main__":
    main()
