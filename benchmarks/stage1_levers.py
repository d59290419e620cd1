"""Stage-1 levers compared by steps (benchmarks/README.md, "Stage-1 levers by steps").

Every lever is the ``tutorial`` preset before its switch moved (416 x 128 from three quarters)
with its stage-1 schedule scaled to :data:`STEPS` steps (what 10 minutes gave it on an AVX2
laptop) and one thing changed (:func:`levers`). A lever that moves the phase switch gets about
the steps that cost what the baseline's cost (:data:`SWITCH_STEPS`). Each runs as

    udf train --stage 1 --config OUT/NAME.json --no-plan --seed S --data WORLD/raw --val WORLD/kitti2015

two side by side, one thread each: by steps, not by time, so the pairing does not bias the
comparison (the logged ``step_s`` is comparable only within a pair). One lever is no config
field (:data:`PATCHED`): ``finest`` (the stage-1 loss on the finest scale alone, UFlow's
choice). Its run goes through this script's ``--patch NAME`` entry, which patches the library
for that process only.

``lr2x``, ``lr_half`` and ``featnorm`` (UFlow's feature normalisation before the cost volume,
``networks.flow/disp.normalize_features``; its measured runs patched the same formula into the
library before the field existed) are each one change from ``switch50``, the schedule of the
preset (``--out runs/levers``; benchmarks/README.md, "Stage-1 levers by steps on kitti_like").

    python benchmarks/stage1_levers.py --world runs/worlds/kitti_like            # all pairs
    python benchmarks/stage1_levers.py --world W --levers preset,switch50 --seed 1
    python benchmarks/stage1_levers.py --world W --table-only
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from udf_lib.machine import cpu_description  # noqa: E402
from udf_lib.train import read_log  # noqa: E402
from udf_lib.train_config import Phase, TrainConfig, config_to_dict  # noqa: E402

#: Stage-1 steps of the baseline: a 10-minute plan of the baseline on kitti_like.
STEPS = 1064
#: Steps of the levers that move the switch to 416 x 128, by the fraction of the steps spent at
#: 208 x 64 first, chosen to cost what the baseline's 798 + 266 steps cost. The switch at half was
#: costed with a 416 x 128 x 4 step at 1.72 208 x 64 x 8 steps (the ratio a 10-minute plan
#: measured, two threads alone), the other two at 1.9 (these side-by-side runs' ratio).
SWITCH_STEPS = {0.5: 919, 0.25: 781, 0.0: 689}
#: The levers in the order they run, two at a time.
ORDER = ("preset", "smooth4", "switch50", "census", "smooth16", "cooldown_all", "finest",
         "switch50_smooth4", "switch25", "full_only", "lr2x", "featnorm", "lr_half",
         "featnorm_lr_half", "featnorm_photaug")
#: Levers with no config field: their runs go through this script's ``--patch NAME`` entry, which
#: changes the library for that process only (:func:`_patch_main`).
PATCHED = ("finest",)


def _earlier_preset() -> TrainConfig:
    """The preset before its switch moved: 416 x 128 x 4 from step 1200 of 1600, no feature
    normalisation (both in the preset now)."""
    base = _feature_normalisation(TrainConfig.preset("tutorial"), False)
    return base.with_stage(1, phases=(Phase(0, 208, 64, 8), Phase(1200, 416, 128, 4)))


def _feature_normalisation(config: TrainConfig, on: bool) -> TrainConfig:
    """``config`` with ``normalize_features`` set to ``on`` in PWC-Flow and PWC-Disp."""
    return config.set("networks.flow.normalize_features", on).set(
        "networks.disp.normalize_features", on)


def _switch(base: TrainConfig, fraction: float) -> TrainConfig:
    """``base`` with 416 x 128 from ``fraction`` of the steps, at the baseline's compute."""
    n = SWITCH_STEPS[fraction]
    phases = ((Phase(0, 208, 64, 8), Phase(int(n * fraction), 416, 128, 4)) if fraction
              else (Phase(0, 416, 128, 4),))
    return base.with_stage(1, steps=n, phases=phases, cooldown_steps=round(600 * n / 1600))


def levers() -> dict[str, TrainConfig]:
    """Name -> config (``finest`` is the baseline's config; its loss is patched at run time)."""
    base = _earlier_preset().scaled_schedule((STEPS / 1600, 1.0, 1.0))
    smooth = base.loss.smooth_flow_scale

    def smoothed(c: TrainConfig, factor: float) -> TrainConfig:
        return replace(c, loss=replace(c.loss, smooth_flow_scale=smooth / factor))

    switch50 = _switch(base, 0.5)
    featnorm = _feature_normalisation(switch50, True)
    return {
        "preset": base,
        "smooth4": smoothed(base, 4),
        "switch50": switch50,
        "census": base.set("options.census_weight", 1.0),
        "smooth16": smoothed(base, 16),
        "cooldown_all": base.with_stage(1, cooldown_steps=base.stage(1).steps
                                        - base.stage(1).warmup_steps),
        "finest": base,
        "switch50_smooth4": smoothed(switch50, 4),
        "switch25": _switch(base, 0.25),
        "full_only": _switch(base, 0.0),
        # one change each from switch50, the preset's schedule
        "lr2x": switch50.with_stage(1, lr=2 * switch50.stage(1).lr),
        "featnorm": featnorm,
        "lr_half": switch50.with_stage(1, lr=switch50.stage(1).lr / 2),
        # and one change each from featnorm
        "featnorm_lr_half": featnorm.with_stage(1, lr=featnorm.stage(1).lr / 2),
        "featnorm_photaug": featnorm.set("options.photometric_augment", True),
    }


def _patch_main(name: str, argv: list[str]) -> int:
    """``udf`` with lever ``name`` patched into the library (this process only): ``finest``, the
    stage-1 loss on the finest scale alone."""
    import udf_lib.losses as losses
    from udf_lib.cli import main
    from udf_lib.losses import totals

    if name == "finest":
        def finest(left1, left2, flow12, visible1, config):
            return totals.stage1_loss(left1[:1], left2[:1], flow12[:1], visible1[:1], config)

        losses.stage1_loss = finest
    else:
        raise SystemExit(f"--patch: unknown lever {name!r}; choose from {PATCHED}")
    sys.argv = ["udf", *argv]
    return main()


def _command(name: str, config: Path, world: Path, out: Path, seed: int) -> list[str]:
    args = ["train", "--stage", "1", "--config", str(config), "--no-plan", "--seed", str(seed),
            "--data", str(world / "raw"), "--val", str(world / "kitti2015"),
            "--out", str(out), "--overwrite", "--no-progress"]
    if name in PATCHED:
        return [sys.executable, __file__, "--patch", name, *args]
    return [sys.executable, "-m", "udf_lib.cli", *args]


def _run_dir(out: Path, name: str, seed: int) -> Path:
    return out / (name if seed == 0 else f"{name}_seed{seed}")


def run(names: list[str], world: Path, out: Path, seed: int) -> None:
    """Write the configs and train them two at a time, one thread each."""
    out.mkdir(parents=True, exist_ok=True)
    configs = levers()
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    for i in range(0, len(names), 2):
        procs = []
        for name in names[i:i + 2]:
            path = out / f"{name}.json"
            path.write_text(json.dumps(config_to_dict(configs[name]), indent=1) + "\n")
            run_dir = _run_dir(out, name, seed)
            log = open(out / f"{run_dir.name}.log", "w")
            cmd = _command(name, path, world, run_dir, seed)
            print("+ " + " ".join(cmd), flush=True)
            procs.append((subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log,
                                           stderr=subprocess.STDOUT), log, name))
        for proc, log, name in procs:
            if proc.wait():
                raise SystemExit(f"{name}: training failed ({proc.returncode}), see {log.name}")
            log.close()


def table(names: list[str], out: Path, seed: int) -> str:
    """The markdown table of the runs found under ``out``."""
    lines = ["| run | steps (208×64 + 416×128) | steps' time (s) | validation EPE-noc "
             "(step: value) | best |", "|---|---|---:|---|---:|"]
    for name in names:
        stage = _run_dir(out, name, seed) / "stage1"
        if not (stage / "val.csv").is_file():
            continue
        rows, val = read_log(stage / "log.csv"), read_log(stage / "val.csv")
        if not val:   # a run that has not validated yet
            continue
        low = sum(1 for r in rows if r["width"] < 416)
        curve = ", ".join(f"{int(v['step'])}: {v['flow.epe_noc']:.2f}" for v in val)
        best = min(v["flow.epe_noc"] for v in val)
        seconds = sum(r["step_s"] for r in rows)
        lines.append(f"| {stage.parent.name} | {low} + {len(rows) - low} | {seconds:.0f} | "
                     f"{curve} | {best:.2f} |")
    return "\n".join(lines)


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--patch":
        sys.exit(_patch_main(sys.argv[2], sys.argv[3:]))
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--world", type=Path, required=True,
                   help="a world of benchmarks/worlds.py (WORLD/raw, WORLD/kitti2015)")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "s13")
    p.add_argument("--levers", default=",".join(ORDER))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--table-only", action="store_true")
    args = p.parse_args()
    names = args.levers.split(",")
    unknown = sorted(set(names) - set(ORDER))
    if unknown:
        raise SystemExit(f"unknown levers {unknown}; choose from {ORDER}")
    if not args.table_only:
        for folder in ("raw", "kitti2015"):
            if not (args.world / folder).is_dir():
                raise SystemExit(f"{args.world / folder}: missing (render the world with "
                                 "benchmarks/worlds.py --render-only)")
        run(names, args.world, args.out, args.seed)
    cpu = cpu_description()
    print(f"CPU: {cpu['model']}; avx2 {cpu['avx2']}, avx512 {cpu['avx512']}, amx {cpu['amx']}, "
          f"bf16 units {cpu['native_bf16']}")
    print(table(names, args.out, args.seed))


if __name__ == "__main__":
    main()
