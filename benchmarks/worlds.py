"""The recipe on worlds it was never tuned on: one command.

Three KITTI-like worlds that differ from ``data_samples/`` (another seed) and from each other
(speed range, texture contrast, light, traffic), each with its own training drives and its own
held-out pairs (a seed never used for training), are rendered into ``OUT/NAME/{raw,kitti2015}``
(:data:`WORLDS`: the parameters, kept here so every row can be re-rendered). Then, per world:

* ``udf evaluate --method zero`` and ``--method opencv`` (DIS medium + SGBM) on its held-out
  pairs: the two reference rows;
* ``udf train --stage 1 --config RECIPE --minutes M --data OUT/NAME/raw --val OUT/NAME/kitti2015``
  (and ``--stage 2`` after it in the same folder with ``--stages 1,2``), one run after the
  other, each given the whole machine (run it on an idle machine). The worlds' runs are one
  sweep of :mod:`udf_lib.sweep` (:func:`sweep`), each into ``OUT/runs/NAME_TAG/``; a finished
  stage is kept when the script runs again, and the sweep writes ``OUT/sweep.md``,
  ``sweep.png`` and ``sweep.json`` (stage 1);
* the look statistics of the training images
  (:mod:`udf_lib.data.look`): how flat, how detailed and how fast each world is.

The table printed at the end has, per world, the references, the validation curve of each
stage and the best score against the targets: stage 1 EPE-noc at most half of zero flow's (and
below DIS on at least one world), stage 2 D1-all at most 25 %.

    python benchmarks/worlds.py --render-only               # render the worlds (~2 min each)
    python benchmarks/worlds.py --minutes 10                # stage 1 on every world
    python benchmarks/worlds.py --minutes 10 --stages 1,2   # then stage 2 from each best.pt
    python benchmarks/worlds.py --jobs 2 --stages 1,2 --stage2-worlds kitti_like
                                 # two runs side by side, one thread each (what was run)
    python benchmarks/worlds.py --table-only                # re-print from OUT/
    python benchmarks/worlds.py --bf16-ab --minutes 10      # float32 against bf16, one run

``--bf16-ab`` is the float32-against-bf16 question settled in one benchmark run on one
machine: per world, the recipe with ``bf16_stages=()`` (runs ``NAME_TAG_fp32``) and then with
every stage of ``--stages`` under bf16 autocast (``NAME_TAG_bf16``), one after the other, each
with the whole machine, and a table of the steps each reached in its minutes and its best
validation. It needs a CPU with bf16 matrix units (AVX512-BF16 or AMX): elsewhere bf16 is emulated and the
answer is known (float32; ``benchmarks/train_step.py``), so it refuses.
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
from udf_lib.train_config import VAL_METRICS, TrainConfig, load_config  # noqa: E402

#: ``name -> (WorldConfig overrides as ``udf render --world`` text, training seeds, held-out
#: seed)``. Each training seed is one drive of ``FRAMES`` frames.
WORLDS: dict[str, tuple[str, tuple[int, ...], int]] = {
    # the defaults, other seeds than data_samples/ (0, 10-17 train; 1 held out)
    "kitti_like": ("", (101, 102), 103),
    # fast (up to 100 km/h), low texture contrast, dense traffic with lead cars
    "fast_busy_flat": ("cruise_speed=1.6,2.8;texture_contrast=0.9;traffic_spacing=25;"
                       "lead_cars=1,3;stop_probability=0.2", (111, 112), 113),
    # slow, low sun and a dim sky, high texture contrast, sparse traffic
    "slow_dim_contrasty": ("cruise_speed=0.5,1.3;sun_elevation=8,20;ambient=0.06,0.18;"
                           "exposure=0.9,1.4;texture_contrast=1.9;traffic_spacing=70;"
                           "lead_cars=0,1", (121, 122), 123),
}
FRAMES = 150
PAIRS = 20
SIZE = "416x128"


def udf(*args: str) -> None:
    print("+ udf " + " ".join(args), flush=True)
    subprocess.run([sys.executable, "-m", "udf_lib.cli", *args], check=True, cwd=ROOT)


def render(out: Path, name: str) -> None:
    overrides, train_seeds, held_out = WORLDS[name]
    world = ["--world", overrides] if overrides else []
    raw, val = out / name / "raw", out / name / "kitti2015"
    for drive, seed in enumerate(train_seeds, 1):
        if not (raw / "2011_09_26" / f"2011_09_26_drive_{drive:04d}_sync").is_dir():
            udf("render", "raw", str(raw), "--seed", str(seed), "--count", str(FRAMES),
                "--drive", str(drive), "--size", SIZE, "--no-progress", *world)
    if not (val / "pose").is_dir():
        udf("render", "kitti2015", str(val), "--seed", str(held_out), "--count", str(PAIRS),
            "--size", SIZE, "--no-progress", *world)


def references(out: Path, name: str) -> dict[str, dict[str, float]]:
    """Zero and OpenCV on the world's held-out pairs, cached in ``OUT/NAME/references.json``."""
    path = out / name / "references.json"
    if path.exists():
        return json.loads(path.read_text())
    refs = {}
    for method in ("zero", "opencv"):
        target = out / name / f"eval_{method}.json"
        udf("evaluate", "--data", str(out / name / "kitti2015"), "--method", method,
            "--json", str(target), "--no-progress")
        refs[method] = json.loads(target.read_text())
    path.write_text(json.dumps(refs, indent=1))
    return refs


def look(out: Path, name: str) -> dict[str, float]:
    """Flatness and detail of the held-out first frames (:mod:`udf_lib.data.look`); the motion
    is zero flow's EPE-all (the mean true flow) in the references."""
    import cv2

    from udf_lib.data.look import look_statistics

    path = out / name / "look.json"
    if path.exists():
        return json.loads(path.read_text())
    images = (cv2.imread(str(f))[:, :, ::-1]
              for f in sorted((out / name / "kitti2015" / "image_2").glob("*_10.png")))
    stats = look_statistics(images)
    path.write_text(json.dumps(stats, indent=1))
    return stats


def sweep(out: Path, names: list[str], stages: list[int], configs: dict[str, TrainConfig],
          minutes: float, jobs: int, stage2_worlds: list[str]):
    """``(runs, settings)``: one sweep of :mod:`udf_lib.sweep` with a run ``NAME_TAG`` per world
    and ``tag -> config`` of ``configs`` (world-major: a world's runs back to back), on that
    world's ``raw`` and ``kitti2015``, training ``stages`` (stage 2 only on ``stage2_worlds``)
    in ``minutes`` each; with ``jobs`` 2, two side by side, each with one thread (each then
    gets one core of two: a stricter budget than two threads alone, as a 2-thread step is only
    a little faster than a 1-thread step here)."""
    from udf_lib.sweep import SweepRun, SweepSettings

    runs = []
    for name in names:
        own = tuple(s for s in stages if s == 1 or name in stage2_worlds)
        for tag, config in configs.items():
            if own:
                runs.append(SweepRun(f"{name}_{tag}", f"{name}_{tag}", (), config.runtime.seed,
                                     config, stages=own, data=out / name / "raw",
                                     val=out / name / "kitti2015"))
    return runs, SweepSettings(stage=1, data=out, val=None, minutes=minutes, jobs=jobs,
                               threads=1 if jobs > 1 else None)


def train(runs, settings, out: Path, table_only: bool):
    """Train the runs' stages not trained yet (a finished one is kept) and write the sweep's
    report of stage 1 or, with ``table_only``, read what is there: ``{run name: RunRecord}``.

    Raises:
        SystemExit: a run's training failed (its log named).
    """
    from udf_lib.sweep import load_records, run_sweep, write_report

    if table_only:
        return {r.run.name: r for r in load_records(runs, settings, out)}
    records = run_sweep(runs, settings, out)
    stage1 = [replace(r, summary=r.summaries[1]) for r in records if 1 in r.summaries]
    write_report(stage1, 1, {"minutes": settings.minutes, "jobs": settings.jobs}, out)
    failed = [r for r in records if r.status == "failed"]
    if failed:
        raise SystemExit(f"training failed ({failed[0].returncode}), see {failed[0].log}")
    return {r.run.name: r for r in records}


def _curve(records, name: str, stage: int) -> list[list[float]]:
    """``[step, seconds, score]`` per validation of run ``name``'s ``stage`` (none: empty)."""
    record = records.get(name)
    return [] if record is None else record.summaries.get(stage, {}).get("curve", [])


def table(out: Path, records, stages: list[int], tag: str) -> str:
    key = {stage: VAL_METRICS[stage][0] for stage in (1, 2)}   # each stage's score
    d = cpu_description()
    lines = [f"CPU: {d['model']}; avx2 {d['avx2']}, avx512 {d['avx512']}, amx {d['amx']}, "
             f"bf16 units {d['native_bf16']}", "",
             "Training runs: `OUT/runs/NAME_TAG/train.log`; the plan each made: "
             "`OUT/runs/NAME_TAG/stageN/plan.json`.", "",
             "| world | overrides | flat | grad | detail | grad208 | mean flow (px) |",
             "|---|---|---|---|---|---|---|"]
    for name in WORLDS:
        lk = out / name / "look.json"
        refs_path = out / name / "references.json"
        if lk.exists() and refs_path.exists():
            s = json.loads(lk.read_text())
            zero = json.loads(refs_path.read_text())["zero"]
            lines.append(f"| {name} | `{WORLDS[name][0] or 'defaults'}` | {s['flat']:.3f} | "
                         f"{s['grad']:.4f} | {s['detail']:.4f} | {s['grad208']:.4f} | "
                         f"{zero['flow.epe_all']:.1f} |")
    lines += ["",
              "| world | stage | zero | OpenCV | validation curve (step: value) | best | steps | "
              "target | met |", "|---|---|---|---|---|---|---|---|---|"]
    for name in WORLDS:
        refs_path = out / name / "references.json"
        refs = json.loads(refs_path.read_text()) if refs_path.exists() else {}
        for stage in stages:
            curve = _curve(records, f"{name}_{tag}", stage)
            if not curve:
                continue
            k = key[stage]
            zero = refs.get("zero", {}).get(k, float("nan"))
            cv = refs.get("opencv", {}).get(k, float("nan"))
            best = min(v for _, _, v in curve)
            goal = zero / 2 if stage == 1 else 0.25
            met = "yes" if best <= goal else f"no (gap {best - goal:.3g})"
            lines.append(f"| {name} | {stage} | {zero:.3g} | {cv:.3g} | "
                         + ", ".join(f"{step}: {v:.3g}" for step, _, v in curve)
                         + f" | {best:.3g} | {curve[-1][0]} | {goal:.3g} | {met} |")
    return "\n".join(lines)


def ab_configs(recipe: str, stages: list[int]) -> dict[str, TrainConfig]:
    """``{arm: config}`` of the A/B's two recipes: ``fp32`` (``bf16_stages=()``) and ``bf16``
    (``bf16_stages`` = ``stages``), otherwise the recipe as it is."""
    base = load_config(recipe).set("runtime.bf16", False)
    return {"fp32": base.set("runtime.bf16_stages", ()),
            "bf16": base.set("runtime.bf16_stages", tuple(stages))}


def ab_table(records, names: list[str], stages: list[int], tag: str) -> str:
    """Per world and stage: each arm's steps in its minutes and its best validation."""
    key = {stage: VAL_METRICS[stage][0] for stage in (1, 2)}   # each stage's score
    lines = ["", "float32 against bf16 (one run, one arm after the other per world):", "",
             "| world | stage | metric | fp32 steps | fp32 best | bf16 steps | bf16 best | "
             "winner |", "|---|---|---|---|---|---|---|---|"]
    for name in names:
        for stage in stages:
            cells, best = [], {}
            for arm in ("fp32", "bf16"):
                curve = _curve(records, f"{name}_{tag}_{arm}", stage)
                best[arm] = min((v for _, _, v in curve), default=float("nan"))
                cells += [str(curve[-1][0]) if curve else "-", f"{best[arm]:.3g}"]
            both = all(v == v for v in best.values())
            winner = min(best, key=best.get) if both else "-"
            lines.append(f"| {name} | {stage} | {key[stage]} | " + " | ".join(cells)
                         + f" | {winner} |")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "worlds")
    p.add_argument("--worlds", default=",".join(WORLDS))
    p.add_argument("--recipe", default="tutorial", help="preset or JSON config")
    p.add_argument("--tag", default="tutorial", help="name of the runs (OUT/runs/NAME_TAG)")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--stages", default="1")
    p.add_argument("--jobs", type=int, default=1, choices=(1, 2),
                   help="worlds trained side by side (2: one thread each)")
    p.add_argument("--stage2-worlds", default=",".join(WORLDS),
                   help="the worlds that also train stage 2 (with --stages 1,2)")
    p.add_argument("--render-only", action="store_true")
    p.add_argument("--table-only", action="store_true")
    p.add_argument("--bf16-ab", action="store_true",
                   help="float32 against bf16 in one run (needs bf16 matrix units)")
    args = p.parse_args()
    names = args.worlds.split(",")
    if args.bf16_ab and not args.table_only:
        d = cpu_description()
        if not d["native_bf16"]:
            p.exit(2, f"worlds.py: error: --bf16-ab needs a CPU with bf16 matrix units "
                      f"(AVX512-BF16 or AMX); this one ({d['model']}; avx512 {d['avx512']}, "
                      f"amx {d['amx']}) has none, so bf16 would be emulated\n")
        if args.jobs != 1:
            p.exit(2, "worlds.py: error: --bf16-ab runs one training at a time (--jobs 1)\n")
    stages = [int(s) for s in args.stages.split(",")]
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    if not args.table_only:
        for name in names:
            render(args.out, name)
            look(args.out, name)
            references(args.out, name)
    # per world both arms of the A/B back to back: the host drifts less
    configs = ({f"{args.tag}_{arm}": c for arm, c in ab_configs(args.recipe, stages).items()}
               if args.bf16_ab else {args.tag: load_config(args.recipe)})
    runs, settings = sweep(args.out, names, stages, configs, args.minutes, args.jobs,
                           args.stage2_worlds.split(","))
    records = train(runs, settings, args.out, args.table_only or args.render_only)
    for tag in configs:
        if args.bf16_ab:
            print(f"\n## {tag}\n")
        print(table(args.out, records, stages, tag))
    if args.bf16_ab:
        print(ab_table(records, names, stages, args.tag))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
