"""Stage-1 levers compared by steps (benchmarks/README.md, "Stage-1 levers by steps").

Every lever is the ``tutorial`` preset before its switch moved (416 x 128 from three quarters)
with its stage-1 schedule scaled to :data:`STEPS` steps (what 10 minutes gave it on an AVX2
laptop) and one thing changed (:func:`levers`). A lever that moves the phase switch gets about
the steps that cost what the baseline's cost (:data:`SWITCH_STEPS`). The levers are one sweep of
:mod:`udf_lib.sweep` (:func:`sweep`), each lever

    udf train --stage 1 --config OUT/runs/NAME/recipe.json --no-plan
              --data WORLD/raw --val WORLD/kitti2015

into ``OUT/runs/NAME/`` (``NAME_seedS`` with ``--seed S``, the recipe's ``runtime.seed``), two
side by side, one thread each: by steps, not by time, so the pairing does not bias the
comparison (the logged ``step_s`` is comparable only between runs that trained side by side).
A lever that finished is kept when the script runs again; the sweep also writes
``OUT/sweep.md``, ``sweep.png`` and ``sweep.json``. One lever is no config field
(:data:`PATCHED`): ``finest`` (the stage-1 loss on the finest scale alone, UFlow's choice). Its
run's entry is this script's ``--patch NAME``, which patches the library for that process only,
then runs ``udf``.

``lr2x``, ``lr_half`` and ``featnorm`` (UFlow's feature normalisation before the cost volume,
``networks.flow/disp.normalize_features``; its measured runs patched the same formula into the
library before the field existed) are each one change from ``switch50``, the schedule of the
preset (``--out runs/levers``; benchmarks/README.md, "Stage-1 levers by steps on kitti_like").

    python benchmarks/stage1_levers.py --world runs/worlds/kitti_like            # all levers
    python benchmarks/stage1_levers.py --world W --levers preset,switch50 --seed 1
    python benchmarks/stage1_levers.py --world W --table-only
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from udf_lib.machine import cpu_description  # noqa: E402
from udf_lib.train_config import Phase, TrainConfig  # noqa: E402

#: Stage-1 steps of the baseline: a 10-minute plan of the baseline on kitti_like.
STEPS = 1064
#: Steps of the levers that move the switch to 416 x 128, by the fraction of the steps spent at
#: 208 x 64 first, chosen to cost what the baseline's 798 + 266 steps cost. The switch at half was
#: costed with a 416 x 128 x 4 step at 1.72 208 x 64 x 8 steps (the ratio a 10-minute plan
#: measured, two threads alone), the other two at 1.9 (these side-by-side runs' ratio).
SWITCH_STEPS = {0.5: 919, 0.25: 781, 0.0: 689}
#: The levers in the order they start, two at a time.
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


def sweep(names: list[str], world: Path, seed: int):
    """``(runs, settings)``: the levers ``names`` as one sweep of :mod:`udf_lib.sweep` on
    ``world``, each with ``runtime.seed`` ``seed``, its recipe's schedule unplanned, two side by
    side with one thread each."""
    from udf_lib.sweep import SweepRun, SweepSettings

    configs = levers()
    runs = [SweepRun(name if seed == 0 else f"{name}_seed{seed}", name, (), seed,
                     configs[name].set("runtime.seed", seed),
                     entry=(sys.executable, str(Path(__file__).resolve()), "--patch", name)
                     if name in PATCHED else ())
            for name in names]
    return runs, SweepSettings(stage=1, data=world / "raw", val=world / "kitti2015",
                               plan=False, jobs=2, threads=1)


def run(names: list[str], world: Path, out: Path, seed: int, table_only: bool = False):
    """Train the levers not trained yet (a finished one is kept) and write the sweep's report
    or, with ``table_only``, read what is there; each lever's :class:`udf_lib.sweep.RunRecord`.

    Raises:
        SystemExit: a lever's training failed (its log named).
    """
    from udf_lib.sweep import load_records, run_sweep, write_report

    runs, settings = sweep(names, world, seed)
    if table_only:
        return load_records(runs, settings, out)
    records = run_sweep(runs, settings, out)
    write_report(records, 1, {"world": str(world), "seed": seed, "planned": False,
                              "jobs": "2, one thread each"}, out)
    failed = [r for r in records if r.status == "failed"]
    if failed:
        raise SystemExit(f"{failed[0].run.name}: training failed ({failed[0].returncode}), "
                         f"see {failed[0].log}")
    return records


def _low_steps(config: TrainConfig, steps: int) -> int:
    """Of the first ``steps`` steps of ``config``'s stage 1, those before 416 x 128."""
    full = [p.start_step for p in config.stage(1).phases if p.width >= 416]
    return min(steps, full[0] if full else steps)


def table(records) -> str:
    """The markdown table of the levers trained: steps at each size, seconds of training, the
    validation curve and the best EPE-noc."""
    lines = ["| run | steps (208×64 + 416×128) | training (s) | validation EPE-noc "
             "(step: value) | best |", "|---|---|---:|---|---:|"]
    for r in records:
        s = r.summary
        if not s.get("curve"):   # not trained, or not validated yet
            continue
        low = _low_steps(r.run.config, s["steps"])
        curve = ", ".join(f"{step}: {value:.2f}" for step, _, value in s["curve"])
        lines.append(f"| {r.run.name} | {low} + {s['steps'] - low} | {s['train_s']:.0f} | "
                     f"{curve} | {s['best']:.2f} |")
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
    records = run(names, args.world, args.out, args.seed, args.table_only)
    cpu = cpu_description()
    print(f"CPU: {cpu['model']}; avx2 {cpu['avx2']}, avx512 {cpu['avx512']}, amx {cpu['amx']}, "
          f"bf16 units {cpu['native_bf16']}")
    print(table(records))


if __name__ == "__main__":
    main()
