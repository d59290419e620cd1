"""Stage 1 in class time: the real training command, one run per recipe.

Every recipe is the ``tutorial`` preset with some fields of stage 1 changed, and a training
set (:data:`DATA`: the shipped ``data_samples/raw`` -- eight 25-frame drives -- or a world
rendered first, e.g. the single 200-frame drive the project once shipped). The recipes of one
training set are one sweep of :mod:`udf_lib.sweep` (what ``udf sweep`` runs): each recipe

    udf train --stage 1 --config RECIPE.json --minutes M --data DATA --out OUT/DATA/runs/NAME

in its own process, one after the other, so that every row gets the whole machine: run it on an
idle machine, nothing else beside it (two 2-thread jobs on 2 cores slow each other down 2-7x).
A recipe that finished is kept when the script runs again; each sweep also writes
``OUT/DATA/sweep.md`` and ``sweep.png``.
The validation of ``udf train`` (every 250 steps and at the stop, EPE-noc of
``data_samples/kitti2015``, 20 pairs) gives the learning curve. The time budget counts
everything the command does (validation, checkpoints, data loading), as a class would wait for it.

The table printed at the end: per recipe, the validation EPE-noc every 500 steps, the steps
done (fewer than scheduled: the budget stopped it) and the best score (the checkpoint the next
stage starts from); target: best EPE-noc <= half of zero flow's (6.79 / 2 = 3.39 on the shipped
set).

    python benchmarks/stage1_budget.py                       # all recipes, 10 minutes each
    python benchmarks/stage1_budget.py --recipes tutorial --minutes 10
    python benchmarks/stage1_budget.py --table-only          # re-print from OUT/DATA/runs/
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from udf_lib.train_config import Phase, TrainConfig  # noqa: E402

#: EPE-noc of zero flow on data_samples/kitti2015
#: (``udf evaluate --method zero --data data_samples/kitti2015``).
ZERO_EPE_NOC = 6.79


#: Training data of the recipes: ``None`` is the shipped ``data_samples/raw``; otherwise the
#: ``udf render raw`` arguments of each drive, rendered into ``OUT/data/NAME`` when missing.
DATA: dict[str, list[list[str]] | None] = {
    "shipped": None,
    # the single 200-frame drive the project once shipped (seed 0)
    "drive200": [["--seed", "0", "--count", "200", "--drive", "1"]],
    # the training world of experiments/full_cpu.sh: 4 drives x 300 frames, seeds 10-13
    "world1200": [["--seed", str(10 + d), "--count", "300", "--drive", str(1 + d)]
                  for d in range(4)],
}


def _stage1(**changes: Any) -> Callable[[TrainConfig], TrainConfig]:
    return lambda c: c.with_stage(1, **changes)


def recipes() -> dict[str, tuple[str, Callable[[TrainConfig], TrainConfig], str]]:
    """``name -> (what changes, config transform, data)``, each transform applied to the
    tutorial preset, ``data`` a key of :data:`DATA`."""
    short = (Phase(0, 208, 64, 8), Phase(750, 416, 128, 4))
    long = (Phase(0, 208, 64, 8), Phase(1500, 416, 128, 4))
    previous = dict(steps=3000, phases=short, lr=1e-3, cooldown_steps=0)
    return {
        "tutorial": ("the preset as shipped", lambda c: c, "shipped"),
        "previous_fp32": ("an earlier preset: 3000 steps, constant lr, float32",
                          lambda c: c.with_stage(1, **previous).set("runtime.bf16_stages", ()),
                          "drive200"),
        "previous_bf16": ("the earlier preset with bf16 autocast", _stage1(**previous),
                          "drive200"),
        "cooldown_drive200": ("the preset (bf16, 2500 steps, cool-down 1000) on the old drive",
                              lambda c: c, "drive200"),
        "long_lowres": ("208x64 for 1500 steps (not 750), 2700 steps, cool-down 900",
                        _stage1(steps=2700, phases=long, cooldown_steps=900), "drive200"),
        "lr2e-3": ("lr 2e-3 instead of 1e-3", _stage1(lr=2e-3), "drive200"),
        "world1200": ("the preset on the 1200-frame world of experiments/full_cpu.sh",
                      lambda c: c, "world1200"),
    }


def data_folder(key: str, out: Path) -> Path:
    """The training folder of data ``key``, rendered first when it is not there yet."""
    drives = DATA[key]
    if drives is None:
        return ROOT / "data_samples" / "raw"
    folder = out / "data" / key
    done = folder / ".done"
    if not done.is_file():
        for args in drives:
            subprocess.run([sys.executable, "-m", "udf_lib.cli", "render", "raw", str(folder),
                            "--size", "416x128", "--no-progress", "--overwrite", *args],
                           check=True, cwd=ROOT)
        done.write_text("ok\n")
    return folder


def sweeps(names: list[str], out: Path, minutes: float):
    """``(data key, runs, settings)`` per training set of the recipes ``names``: each a sweep
    of :mod:`udf_lib.sweep` (one ``udf train --stage 1 --minutes M`` per recipe, its schedule
    planned to the budget, into ``OUT/DATA/runs/NAME/``) on ``data_samples/kitti2015``."""
    from udf_lib.sweep import SweepRun, SweepSettings

    out_of = {}
    for name in names:
        _, transform, key = recipes()[name]
        config = transform(TrainConfig.preset("tutorial"))
        out_of.setdefault(key, []).append(SweepRun(name, name, (), config.runtime.seed, config))
    return [(key, runs, SweepSettings(stage=1, data=data_folder(key, out),
                                      val=ROOT / "data_samples" / "kitti2015", minutes=minutes))
            for key, runs in out_of.items()]


def run(names: list[str], out: Path, minutes: float, table_only: bool):
    """Train the recipes not trained yet (one after the other; a finished one is kept) or, with
    ``table_only``, read what is there; every recipe's :class:`udf_lib.sweep.RunRecord`."""
    from udf_lib.sweep import load_records, run_sweep, write_report

    records = []
    for key, runs, settings in sweeps(names, out, minutes):
        if table_only:
            records += load_records(runs, settings, out / key)
            continue
        print(f"{key}: {len(runs)} recipes (load {os.getloadavg()[0]:.2f})", flush=True)
        done = run_sweep(runs, settings, out / key)
        write_report(done, 1, {"minutes": minutes}, out / key)
        records += done
    return records


def table(records) -> str:
    """The validation EPE-noc every 500 steps, the steps done and the best score, per recipe."""
    curves = {r.run.name: [(s, v) for s, _, v in r.summary["curve"]] for r in records
              if r.summary.get("curve")}
    cols = sorted({s for curve in curves.values() for s, _ in curve if s % 500 == 0})
    head = ["recipe", "change", "data", *(f"step {s}" for s in cols), "steps done / scheduled",
            "best EPE-noc", "vs target 3.39"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, curve in curves.items():
        at, (what, transform, data) = dict(curve), recipes()[name]
        scheduled = transform(TrainConfig.preset("tutorial")).stage(1).steps
        best = min(v for _, v in curve)
        gap = "met" if best <= ZERO_EPE_NOC / 2 else f"missed by {best - ZERO_EPE_NOC / 2:.2f}"
        rows.append(f"| {name} | {what} | {data} | "
                    + " | ".join(f"{at[s]:.2f}" if s in at else "" for s in cols)
                    + f" | {curve[-1][0]} / {scheduled} | {best:.2f} | {gap} |")
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", default="all", help="comma-separated names, or all")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "stage1_budget")
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--list", action="store_true")
    args = parser.parse_args()
    known = recipes()
    if args.list:
        for name, (what, _, data) in known.items():
            print(f"{name:18s} {data:10s} {what}")
        return
    names = list(known) if args.recipes == "all" else args.recipes.split(",")
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"unknown recipes {unknown}; --list shows them")
    print(table(run(names, args.out, args.minutes, args.table_only)))


if __name__ == "__main__":
    main()
