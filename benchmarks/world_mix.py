"""Training on a mix of worlds against training on one: which transfers better to worlds neither
has seen?

Two training sets of the same size, ``--drives`` drives of ``--frames`` frames at 416 x 128,
seeds ``TRAIN_SEED + d`` (drive ``d``), are rendered into ``OUT/train/``:

* ``one_world``: the KITTI-like defaults (``udf render raw DIR --drives K``);
* ``varied``: the built-in mix ``varied`` (``udf render raw DIR --worlds varied --drives K``:
  drive ``d`` the mix's world ``d % 5``, :mod:`udf_lib.data.synthetic.mix`; with fewer than 5
  drives only the first worlds of the mix are used). ``DIR/worlds.json`` names each drive's
  world;
* ``street_varied``: the same five worlds on top of the street look (the named world
  ``street``: shaped cars, clustered crowns, fine asphalt, people, camera variety).

``--sets`` picks some of them. Each trains the same recipe (``--recipe``, default ``tutorial``)
for ``--minutes`` (or ``--steps``: the same work on a busy machine) per stage
(stage 1, and stage 2 after it with ``--stages 1,2``) through :mod:`udf_lib.sweep`, one run
after the other, each given the whole machine (run it on an idle machine), into
``OUT/runs/SET/``. The runs have **no validation** (``udf train --no-val``): nothing of the
hidden worlds is seen, and neither side gets a model selection the other lacks; each stage's
``last.pt`` is scored (stage 2 starts from stage 1's ``last.pt``). A finished stage is kept
when the script runs again.

The hidden worlds (:data:`HIDDEN`: the world texts of ``benchmarks/adapt.py``'s ``WORLDS``,
grey_fast, vivid_noon, dim_contrasty, with held-out seeds of their own) are rendered as
``--pairs`` KITTI 2015 pairs each into ``OUT/hidden/NAME`` and scored by ``udf evaluate`` (no
rigid alignment: the flow and disparity networks' own output) for every checkpoint, and by
``--method zero`` and ``--method opencv`` (DIS medium + SGBM) as references. The table printed
at the end has, per training set and stage, the steps trained and per hidden world EPE-noc /
EPE-all / Fl-all (and D1-all from stage 2), and their mean over the hidden worlds.

    python benchmarks/world_mix.py --render-only            # render the sets and hidden worlds
    python benchmarks/world_mix.py --minutes 10             # stage 1 on each set, then score
    python benchmarks/world_mix.py --minutes 10 --stages 1,2
    python benchmarks/world_mix.py --table-only             # re-print from OUT/
    python benchmarks/world_mix.py --minutes 0.5 --drives 2 --frames 6 --pairs 4 \\
        --out /tmp/world_mix_smoke                          # a smoke run, end to end
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from adapt import WORLDS as ADAPT_WORLDS  # noqa: E402
from udf_lib.machine import cpu_description  # noqa: E402
from udf_lib.train_config import TrainConfig, load_config  # noqa: E402

#: The two training sets: ``name -> udf render raw`` arguments beyond the shared ones.
TRAINING_SETS: dict[str, tuple[str, ...]] = {"one_world": (), "varied": ("--worlds", "varied"),
                                             "street_varied": ("--worlds", "street_varied")}
#: Drive ``d`` of either training set has the world seed ``TRAIN_SEED + d``.
TRAIN_SEED = 500
#: The hidden worlds: ``name -> (udf render --world text, held-out seed)``; the texts of
#: ``benchmarks/adapt.py``, the seeds neither adapt.py's nor the training sets'.
HIDDEN: dict[str, tuple[str, int]] = {name: (ADAPT_WORLDS[name][0], seed) for name, seed in
                                      (("grey_fast", 911), ("vivid_noon", 921),
                                       ("dim_contrasty", 931))}
SIZE = "416x128"
#: The columns of a table cell, in order, as ``udf evaluate --json`` names them.
KEYS = ("flow.epe_noc", "flow.epe_all", "flow.fl_all", "disp.d1_all")


def udf(*args: str, quiet: bool = False) -> None:
    """Run ``udf ARGS``, its output shown (``quiet``: only where it fails).

    Raises:
        subprocess.CalledProcessError: the command failed.
    """
    print("+ udf " + " ".join(args), flush=True)
    done = subprocess.run([sys.executable, "-m", "udf_lib.cli", *args], cwd=ROOT,
                          capture_output=quiet, text=True)
    if done.returncode != 0 and quiet:
        print(done.stdout + done.stderr, end="", file=sys.stderr)
    done.check_returncode()


def render_training_set(out: Path, name: str, drives: int, frames: int) -> Path:
    """``OUT/train/NAME`` (rendered unless it is there with these ``drives`` and ``frames``).

    Raises:
        SystemExit: it is there with other drives or frames.
    """
    folder = out / "train" / name
    record = folder / "worlds.json"
    if record.is_file():
        saved = json.loads(record.read_text())
        if (len(saved["drives"]), saved["count"]) != (drives, frames):
            raise SystemExit(f"world_mix.py: {folder} holds {len(saved['drives'])} drives of "
                             f"{saved['count']} frames, not {drives} of {frames}; choose "
                             f"another --out or delete it")
        return folder
    udf("render", "raw", str(folder), "--drives", str(drives), "--count", str(frames),
        "--seed", str(TRAIN_SEED), "--size", SIZE, "--no-progress", *TRAINING_SETS[name])
    return folder


def render_hidden(out: Path, name: str, pairs: int) -> Path:
    """``OUT/hidden/NAME``: ``pairs`` held-out KITTI 2015 pairs of the hidden world ``name``."""
    text, seed = HIDDEN[name]
    folder = out / "hidden" / name
    if not (folder / "pose").is_dir():
        udf("render", "kitti2015", str(folder), "--seed", str(seed), "--count", str(pairs),
            "--size", SIZE, "--world", text, "--no-progress")
    return folder


def evaluate(data: Path, target: Path, *method: str) -> dict[str, float]:
    """``udf evaluate`` of ``method`` (``--method M`` or ``--checkpoint FILE --no-align``) on
    ``data``, cached in ``target`` (scored again where the checkpoint is newer)."""
    source = Path(method[1]) if method[0] == "--checkpoint" else None
    if target.is_file() and (source is None or target.stat().st_mtime >= source.stat().st_mtime):
        return json.loads(target.read_text())
    target.parent.mkdir(parents=True, exist_ok=True)
    udf("evaluate", "--data", str(data), *method, "--json", str(target), "--no-progress",
        quiet=True)                               # the paper's tables: not wanted here
    return json.loads(target.read_text())


def sweep(out: Path, stages: tuple[int, ...], config: TrainConfig, minutes: float | None,
          steps: int | None = None, sets: tuple[str, ...] = tuple(TRAINING_SETS)):
    """``(runs, settings)``: one :mod:`udf_lib.sweep` run per training set of ``sets``, the same
    recipe, ``stages`` one after the other, ``minutes`` or ``steps`` each (steps: the same work
    on a shared machine), no validation, one run at a time."""
    from udf_lib.sweep import SweepRun, SweepSettings

    runs = [SweepRun(name, name, (), config.runtime.seed, config, stages=stages,
                     data=out / "train" / name, val=None) for name in sets]
    return runs, SweepSettings(stage=stages[0], data=out / "train", val=None,
                               minutes=None if steps else minutes, max_steps=steps)


def train(runs, settings, out: Path, table_only: bool) -> dict:
    """Train the stages not trained yet, or with ``table_only`` read what ``OUT/runs/`` holds
    (whatever budget it was trained with); ``{set name: RunRecord}``.

    Raises:
        SystemExit: a run's training failed (its log named).
    """
    from udf_lib.sweep import RunRecord, run_folder, run_sweep
    from udf_lib.sweep.runner import RUN_RECORD

    if table_only:
        records = [RunRecord(r, run_folder(out, r)) for r in runs]
        for r in records:
            if (r.folder / RUN_RECORD).is_file():
                saved = json.loads((r.folder / RUN_RECORD).read_text())
                r.summaries = {int(k): v for k, v in saved["summaries"].items()}
                r.status, r.wall_s = "kept", saved.get("wall_s")
    else:
        records = run_sweep(runs, settings, out, progress=sys.stdout.isatty())
    failed = [r for r in records if r.status == "failed"]
    if failed:
        raise SystemExit(f"training failed ({failed[0].returncode}), see {failed[0].log}")
    return {r.run.name: r for r in records}


def checkpoint(out: Path, name: str, stage: int) -> Path:
    """The checkpoint of training set ``name`` that is scored: its stage's ``last.pt``."""
    return out / "runs" / name / f"stage{stage}" / "last.pt"


def score_all(out: Path, records: dict, stages: tuple[int, ...], rescore: bool) -> dict:
    """``{row: {hidden world: udf evaluate results}}`` of the references (``zero flow``,
    ``OpenCV``) and of every trained ``(set, stage)`` (row ``SET stage N``); with ``rescore``
    False only the cached results (``OUT/scores/``)."""
    rows: dict[str, dict] = {}
    methods = [("zero flow", "zero", ("--method", "zero")),
               ("OpenCV", "opencv", ("--method", "opencv"))]
    for name in records:
        for stage in stages:
            if stage in records[name].summaries and checkpoint(out, name, stage).is_file():
                methods.append((f"{name} stage {stage}", f"{name}_stage{stage}",
                                ("--checkpoint", str(checkpoint(out, name, stage)),
                                 "--no-align")))
    for row, tag, method in methods:
        for world in HIDDEN:
            target = out / "scores" / f"{tag}_{world}.json"
            data = out / "hidden" / world
            if rescore and data.is_dir():
                rows.setdefault(row, {})[world] = evaluate(data, target, *method)
            elif target.is_file():
                rows.setdefault(row, {})[world] = json.loads(target.read_text())
    return rows


def _cell(results: dict | None, disp: bool) -> str:
    """``EPE-noc / EPE-all / Fl-all`` (and ``/ D1-all`` with ``disp``) of one result."""
    if not results:
        return "–"
    text = (f"{results['flow.epe_noc']:.2f} / {results['flow.epe_all']:.2f} / "
            f"{100 * results['flow.fl_all']:.1f} %")
    d1 = results.get("disp.d1_all")
    return text + (f" / {100 * d1:.1f} %" if disp and d1 is not None else "")


def _mean(results: list[dict]) -> dict:
    """The mean of each of :data:`KEYS` over the hidden worlds' results (a key missing from
    any: left out)."""
    return {k: sum(r[k] for r in results) / len(results) for k in KEYS
            if results and all(k in r for r in results)}


def _budget(folder: Path) -> str:
    """The budget per stage a run folder was trained with (its ``sweep_run.json``): ``"10
    min"`` or ``"800 steps"``."""
    from udf_lib.sweep.runner import RUN_RECORD

    identity = json.loads((folder / RUN_RECORD).read_text())["identity"]
    if identity.get("max_steps"):
        return f"{identity['max_steps']} steps"
    return f"{identity['minutes']:g} min"


def table(out: Path, records: dict, rows: dict, stages: tuple[int, ...]) -> str:
    """The markdown tables: the training sets, then the scores on the hidden worlds."""
    d = cpu_description()
    lines = [f"CPU: {d['model']}; avx2 {d['avx2']}, avx512 {d['avx512']}, bf16 units "
             f"{d['native_bf16']}", "", "| training set | drives | frames | worlds (drive: "
             "overrides) |", "|---|---|---|---|"]
    for name in TRAINING_SETS:
        path = out / "train" / name / "worlds.json"
        if path.is_file():
            saved = json.loads(path.read_text())
            worlds = "; ".join(f"{e['index']}: `{e['text'] or 'defaults'}`"
                               for e in saved["drives"])
            lines.append(f"| {name} | {len(saved['drives'])} | {saved['count']} | {worlds} |")
    budgets = sorted({_budget(r.folder) for r in records.values() if r.summaries})
    lines += ["", f"Training: {' / '.join(budgets) or '–'} per stage. Per hidden world: "
              "flow EPE-noc / EPE-all (px) / Fl-all, and D1-all of the references and from "
              "stage 2 (`udf evaluate`, no rigid alignment; each stage's `last.pt`).", "",
              "| training set | stage | steps | " + " | ".join(HIDDEN) + " | mean |",
              "|---|---|---|" + "---|" * (len(HIDDEN) + 1)]
    for row, by_world in rows.items():
        name, _, stage = row.partition(" stage ")
        record = records.get(name)
        steps = record.summaries[int(stage)]["steps"] if stage and record else "–"
        disp = not stage or int(stage) >= 2          # the references: both
        cells = [_cell(by_world.get(w), disp) for w in HIDDEN]
        mean = _mean([by_world[w] for w in HIDDEN if w in by_world]) \
            if len(by_world) == len(HIDDEN) else None
        lines.append(f"| {name} | {stage or '–'} | {steps} | " + " | ".join(cells)
                     + f" | {_cell(mean, disp)} |")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "world_mix")
    p.add_argument("--recipe", default="tutorial", help="preset or JSON config")
    p.add_argument("--minutes", type=float, default=10.0, help="per stage and training set")
    p.add_argument("--drives", type=int, default=5, help="drives of each training set")
    p.add_argument("--frames", type=int, default=100, help="frames of each drive")
    p.add_argument("--pairs", type=int, default=10, help="held-out pairs per hidden world")
    p.add_argument("--stages", default="1", help="1 or 1,2")
    p.add_argument("--steps", type=int, default=None,
                   help="steps per stage instead of --minutes (the same work on a busy machine)")
    p.add_argument("--sets", default=",".join(TRAINING_SETS),
                   help=f"training sets, comma-separated (default {','.join(TRAINING_SETS)})")
    p.add_argument("--render-only", action="store_true", help="render and score the references")
    p.add_argument("--table-only", action="store_true", help="re-print from OUT/")
    args = p.parse_args()
    stages = tuple(int(s) for s in args.stages.split(","))
    if stages not in ((1,), (1, 2)):
        p.error(f"--stages must be 1 or 1,2, got {args.stages!r}")
    if args.drives < 1 or args.frames < 2 or args.pairs < 1 or not args.minutes > 0:
        p.error("need --drives >= 1, --frames >= 2, --pairs >= 1 and --minutes > 0")
    if any(TRAIN_SEED <= seed < TRAIN_SEED + args.drives for _, seed in HIDDEN.values()):
        p.error("the hidden worlds' seeds fall among the training seeds; use fewer --drives")
    sets = tuple(x for x in args.sets.split(",") if x)
    if not sets or any(x not in TRAINING_SETS for x in sets):
        p.error(f"--sets: choose among {', '.join(TRAINING_SETS)}, got {args.sets!r}")
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    if not args.table_only:
        for name in sets:
            render_training_set(args.out, name, args.drives, args.frames)
        for name in HIDDEN:
            render_hidden(args.out, name, args.pairs)
    runs, settings = sweep(args.out, stages, load_config(args.recipe), args.minutes, args.steps,
                           sets)
    records = train(runs, settings, args.out, args.table_only or args.render_only)
    rows = score_all(args.out, records, stages, rescore=not args.table_only)
    print(table(args.out, records, rows, stages))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
