"""The recipe on worlds it was never tuned on: one command.

Three KITTI-like worlds that differ from ``data_samples/`` (another seed) and from each other
(speed range, texture contrast, light, traffic), each with its own training drives and its own
held-out pairs (a seed never used for training), are rendered into ``OUT/NAME/{raw,kitti2015}``
(:data:`WORLDS`: the parameters, kept here so every row can be re-rendered). Then, per world:

* ``udf evaluate --method zero`` and ``--method opencv`` (DIS medium + SGBM) on its held-out
  pairs: the two reference rows;
* ``udf train --stage 1 --config RECIPE --minutes M --data OUT/NAME/raw --val OUT/NAME/kitti2015``
  (and ``--stage 2`` after it with ``--stages 1,2``), one run after the other, each given the
  whole machine (run it on an idle machine);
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
machine: per world, the recipe with ``bf16_stages=()`` (tag ``TAG_fp32``) and then with every
stage of ``--stages`` under bf16 autocast (``TAG_bf16``), one after the other, each with the
whole machine, and a table of the steps each reached in its minutes and its best validation.
It needs a CPU with bf16 matrix units (AVX512-BF16 or AMX): elsewhere bf16 is emulated and the
answer is known (float32; ``benchmarks/train_step.py``), so it refuses.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from udf_lib.machine import cpu_description  # noqa: E402
from udf_lib.train import read_log  # noqa: E402
from udf_lib.train_config import VAL_METRICS, config_to_dict, load_config  # noqa: E402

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


def udf(*args: str, log: Path | None = None) -> None:
    cmd = [sys.executable, "-m", "udf_lib.cli", *args]
    print("+ udf " + " ".join(args), flush=True)
    if log is None:
        subprocess.run(cmd, check=True, cwd=ROOT)
        return
    with open(log, "w") as f:
        subprocess.run(cmd, check=True, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT)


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


def read_val(folder: Path) -> list[dict[str, float]]:
    return read_log(folder / "val.csv")


def train_command(out: Path, name: str, stage: int, recipe: str, minutes: float,
                  tag: str) -> list[str]:
    run = out / name / f"run_{tag}"
    args = ["train", "--stage", str(stage), "--config", recipe, "--minutes", str(minutes),
            "--data", str(out / name / "raw"), "--val", str(out / name / "kitti2015"),
            "--out", str(run), "--no-progress"]
    if stage == 1:
        args.append("--overwrite")
    return args


def train_all(out: Path, names: list[str], stages: list[int], recipe: str, minutes: float,
              tag: str, jobs: int, stage2_worlds: list[str]) -> None:
    """Each world's stages in sequence; with ``jobs`` 2, two worlds side by side, each process
    with one thread (each then gets one core of two: a stricter budget than two threads
    alone, as a 2-thread step is only a little faster than a 1-thread step here)."""
    env = dict(os.environ)
    if jobs > 1:
        env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    queue = [(n, s) for s in stages for n in names if s == 1 or n in stage2_worlds]
    running: list[tuple[subprocess.Popen, Path, str]] = []
    busy: set[str] = set()
    while queue or running:
        for item in list(queue):
            name, stage = item
            if len(running) >= jobs:
                break
            # a world's stage 2 waits for its stage 1
            if name in busy:
                continue
            args = train_command(out, name, stage, recipe, minutes, tag)
            log = out / name / f"train_{tag}_stage{stage}.log"
            print("+ udf " + " ".join(args), flush=True)
            f = open(log, "w")
            proc = subprocess.Popen([sys.executable, "-m", "udf_lib.cli", *args], cwd=ROOT,
                                    stdout=f, stderr=subprocess.STDOUT, env=env)
            running.append((proc, log, name))
            busy.add(name)
            queue.remove(item)
        for proc, log, name in list(running):
            if proc.poll() is not None:
                running.remove((proc, log, name))
                busy.discard(name)
                if proc.returncode:
                    raise SystemExit(f"training failed ({proc.returncode}), see {log}")
        time.sleep(2)


def table(out: Path, stages: list[int], tag: str) -> str:
    key = {stage: VAL_METRICS[stage][0] for stage in (1, 2)}   # each stage's score
    d = cpu_description()
    lines = [f"CPU: {d['model']}; avx2 {d['avx2']}, avx512 {d['avx512']}, amx {d['amx']}, "
             f"bf16 units {d['native_bf16']}", "",
             "Training runs: `OUT/NAME/train_TAG_stageN.log`; the plan each made: "
             "`OUT/NAME/run_TAG/stageN/plan.json`.", "",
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
            rows = read_val(out / name / f"run_{tag}" / f"stage{stage}")
            if not rows:
                continue
            k = key[stage]
            zero = refs.get("zero", {}).get(k, float("nan"))
            cv = refs.get("opencv", {}).get(k, float("nan"))
            curve = ", ".join(f"{int(r['step'])}: {r[k]:.3g}" for r in rows if k in r)
            best = min((r[k] for r in rows if k in r), default=float("nan"))
            steps = int(rows[-1]["step"]) if rows else 0
            goal = zero / 2 if stage == 1 else 0.25
            met = "yes" if best <= goal else f"no (gap {best - goal:.3g})"
            lines.append(f"| {name} | {stage} | {zero:.3g} | {cv:.3g} | {curve} | {best:.3g} | "
                         f"{steps} | {goal:.3g} | {met} |")
    return "\n".join(lines)


def ab_recipes(out: Path, recipe: str, stages: list[int]) -> dict[str, str]:
    """``{arm: JSON path}`` of the A/B's two recipes, written to ``OUT/recipe_ARM.json``:
    ``fp32`` (``bf16_stages=()``) and ``bf16`` (``bf16_stages`` = ``stages``), otherwise the
    recipe as it is."""
    base = load_config(recipe)
    base = base.set("runtime.bf16", False)
    arms = {"fp32": base.set("runtime.bf16_stages", ()),
            "bf16": base.set("runtime.bf16_stages", tuple(stages))}
    paths = {}
    out.mkdir(parents=True, exist_ok=True)
    for arm, cfg in arms.items():
        path = out / f"recipe_{arm}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(config_to_dict(cfg), indent=1))
        tmp.replace(path)
        paths[arm] = str(path)
    return paths


def ab_table(out: Path, names: list[str], stages: list[int], tag: str) -> str:
    """Per world and stage: each arm's steps in its minutes and its best validation."""
    key = {stage: VAL_METRICS[stage][0] for stage in (1, 2)}   # each stage's score
    lines = ["", "float32 against bf16 (one run, one arm after the other per world):", "",
             "| world | stage | metric | fp32 steps | fp32 best | bf16 steps | bf16 best | "
             "winner |", "|---|---|---|---|---|---|---|---|"]
    for name in names:
        for stage in stages:
            cells, best = [], {}
            for arm in ("fp32", "bf16"):
                rows = read_val(out / name / f"run_{tag}_{arm}" / f"stage{stage}")
                values = [r[key[stage]] for r in rows if key[stage] in r]
                best[arm] = min(values, default=float("nan"))
                cells += [str(int(rows[-1]["step"])) if rows else "-", f"{best[arm]:.3g}"]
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
    p.add_argument("--tag", default="tutorial", help="name of the runs (OUT/NAME/run_TAG)")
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
        if not args.render_only and args.bf16_ab:
            recipes = ab_recipes(args.out, args.recipe, stages)
            for name in names:   # per world both arms, back to back: the host drifts less
                for arm, recipe in recipes.items():
                    train_all(args.out, [name], stages, recipe, args.minutes,
                              f"{args.tag}_{arm}", 1, args.stage2_worlds.split(","))
        elif not args.render_only:
            train_all(args.out, names, stages, args.recipe, args.minutes, args.tag, args.jobs,
                      args.stage2_worlds.split(","))
    if args.bf16_ab:
        for arm in ("fp32", "bf16"):
            print(f"\n## {args.tag}_{arm}\n")
            print(table(args.out, stages, f"{args.tag}_{arm}"))
        print(ab_table(args.out, names, stages, args.tag))
        return 0
    print(table(args.out, stages, args.tag))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
