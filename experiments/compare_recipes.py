"""Two recipes' checkpoints side by side: the shipped models (trained on the default world) and
the street recipe's (``bash experiments/full_cpu.sh --street``: five street worlds), on every
test set either has and on worlds neither has seen.

    python experiments/compare_recipes.py                      # after full_cpu.sh --street
    python experiments/compare_recipes.py --real REAL_FRAMES_DIR

Test sets (KITTI 2015 layout, 416 x 128):

* ``default world``: ``runs/world/test_kitti2015`` (200 pairs, seed 201; ``bash
  experiments/full_cpu.sh --render-only``);
* ``street world``: ``runs/street/world/test_kitti2015`` (200 pairs, seed 201; ``bash
  experiments/full_cpu.sh --street --render-only``);
* the hidden worlds of ``benchmarks/world_mix.py`` (``grey_fast``, ``vivid_noon``,
  ``dim_contrasty``: ``--pairs`` pairs each, held-out seeds of their own; rendered here into
  ``runs/world_mix/hidden/`` where missing).

Every checkpoint of stages 1-3 of each recipe (``--recipe LABEL=FOLDER``, repeatable; a folder
holds ``stageN.pt`` or ``stageN/best.pt``) is scored by ``udf evaluate --no-align`` (the
networks' own flow and disparity; cached under ``--out``, scored again where the checkpoint is
newer). The table prints, per stage and test set, flow EPE-noc / EPE-all / Fl-all and, from stage
2, D1-all. With ``--real``, ``benchmarks/real_frames.py`` scores every checkpoint on real frames
without ground truth (numbers only): flow census, the mean flow length when frame 1 is given
twice (nothing moved: 0 is right), and stereo census, beside OpenCV's.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import real_frames  # noqa: E402
import world_mix  # noqa: E402

#: the two recipes compared by default: label -> folder of their checkpoints
RECIPES = {"shipped (default world)": ROOT / "data_samples" / "checkpoints",
           "street recipe": ROOT / "runs" / "street" / "full"}
#: the test sets of the two recipes: label -> (folder, the command that renders it)
TEST_SETS = {"default world": (ROOT / "runs" / "world" / "test_kitti2015",
                               "bash experiments/full_cpu.sh --render-only"),
             "street world": (ROOT / "runs" / "street" / "world" / "test_kitti2015",
                              "bash experiments/full_cpu.sh --street --render-only")}
STAGES = (1, 2, 3)
OUT = ROOT / "runs" / "compare_recipes"
#: where ``benchmarks/world_mix.py`` renders its hidden worlds (shared with it)
HIDDEN_OUT = ROOT / "runs" / "world_mix"


def stage_checkpoint(folder: Path, stage: int) -> Path:
    """``FOLDER/stageN.pt`` (shipped, exported) or ``FOLDER/stageN/best.pt`` (a training run).

    Raises:
        SystemExit: neither is there.
    """
    for path in (folder / f"stage{stage}.pt", folder / f"stage{stage}" / "best.pt"):
        if path.is_file():
            return path
    raise SystemExit(f"compare_recipes.py: {folder} holds neither stage{stage}.pt nor "
                     f"stage{stage}/best.pt")


def gather_test_sets(pairs: int, hidden: Path = HIDDEN_OUT) -> dict[str, Path]:
    """``label -> folder`` of every test set, the hidden worlds rendered where missing.

    Raises:
        SystemExit: a recipe's test set is not rendered (the command that renders it named).
    """
    sets = {}
    for label, (folder, command) in TEST_SETS.items():
        if not (folder / "pose").is_dir():
            raise SystemExit(f"compare_recipes.py: {folder} is not rendered; run `{command}`")
        sets[label] = folder
    for name in world_mix.HIDDEN:
        sets[f"hidden {name}"] = world_mix.render_hidden(hidden, name, pairs)
    return sets


def cache_name(ckpt: Path) -> str:
    """The cache name of one checkpoint's scores: its file name and a digest of its resolved
    path, so that two recipes' checkpoints never share a cached result."""
    digest = hashlib.sha1(str(ckpt.resolve()).encode()).hexdigest()[:12]
    return f"{ckpt.parent.name}_{ckpt.stem}_{digest}"


def score(recipes: dict[str, Path], sets: dict[str, Path], out: Path) -> dict:
    """``{recipe: {stage: {test set: udf evaluate results}}}``."""
    scores: dict = {}
    for label, folder in recipes.items():
        for stage in STAGES:
            ckpt = stage_checkpoint(folder, stage)
            for name, data in sets.items():
                target = out / "scores" / f"{cache_name(ckpt)}_{name.replace(' ', '_')}.json"
                scores.setdefault(label, {}).setdefault(stage, {})[name] = world_mix.evaluate(
                    data, target, "--checkpoint", str(ckpt), "--no-align")
    return scores


def _cell(result: dict, stage: int) -> str:
    text = (f"{result['flow.epe_noc']:.2f} / {result['flow.epe_all']:.2f} / "
            f"{100 * result['flow.fl_all']:.1f} %")
    if stage >= 2 and result.get("disp.d1_all") is not None:
        text += f" / {100 * result['disp.d1_all']:.1f} %"
    return text


def table(scores: dict) -> str:
    """The markdown table: a row per stage and test set, a column per recipe."""
    recipes = list(scores)
    lines = ["Flow EPE-noc / EPE-all (px) / Fl-all, and D1-all from stage 2 (`udf evaluate "
             "--no-align`); lower is better.", "",
             "| stage | test set | " + " | ".join(recipes) + " |",
             "|---|---|" + "---|" * len(recipes)]
    for stage in STAGES:
        for name in scores[recipes[0]][stage]:
            cells = [_cell(scores[r][stage][name], stage) for r in recipes]
            lines.append(f"| {stage} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def real_rows(folder: Path, recipes: dict[str, Path]) -> dict[str, dict[str, float]]:
    """``row -> figure`` on real frames: OpenCV, then each recipe's stages, by
    ``benchmarks/real_frames.py`` in one run (one set of scored pixels for all)."""
    keys = [(label, stage) for label in recipes for stage in STAGES]
    ckpts = [stage_checkpoint(recipes[label], stage) for label, stage in keys]
    results = real_frames.measure(folder, ckpts)
    flow, stereo = real_frames.mean_rows(results["flow"]), real_frames.mean_rows(results["stereo"])
    rows = {"OpenCV DIS medium / SGBM": {"flow census": flow["OpenCV DIS medium"]["census"],
                                         "twice": flow["OpenCV DIS medium"]["same_twice_px"],
                                         "stereo census": stereo["OpenCV SGBM"]["census"]}}
    for (label, stage), name in zip(keys, real_frames.checkpoint_labels(ckpts)):
        row = {"flow census": flow[name]["census"], "twice": flow[name]["same_twice_px"]}
        if stage >= 2:
            row["stereo census"] = stereo[name]["census"]
        rows[f"{label}, stage {stage}"] = row
    return rows


def real_table(rows: dict[str, dict[str, float]]) -> str:
    lines = ["Real frames, numbers only (`benchmarks/real_frames.py`): flow census / frame 1 "
             "given twice, mean flow length (px) / stereo census; lower is better.", "",
             "| model | flow census | twice (px) | stereo census |", "|---|---|---|---|"]
    for name, row in rows.items():
        stereo = f"{row['stereo census']:.4f}" if "stereo census" in row else "–"
        lines.append(f"| {name} | {row['flow census']:.4f} | {row['twice']:.2f} | {stereo} |")
    return "\n".join(lines)


def _recipe(text: str) -> tuple[str, Path]:
    label, sep, folder = text.partition("=")
    if not sep or not label or not folder:
        raise argparse.ArgumentTypeError(f"expected LABEL=FOLDER, got {text!r}")
    return label, Path(folder)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--recipe", type=_recipe, action="append", metavar="LABEL=FOLDER",
                   help="a recipe's checkpoints (repeatable; default: the shipped models and "
                        "runs/street/full)")
    p.add_argument("--real", type=Path, help="real frames as benchmarks/real_frames.py reads them")
    p.add_argument("--pairs", type=int, default=10, help="pairs per hidden world")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    recipes = dict(args.recipe) if args.recipe else dict(RECIPES)
    for label, folder in recipes.items():
        for stage in STAGES:
            stage_checkpoint(folder, stage)
    if args.real is not None and not args.real.is_dir():
        p.error(f"--real {args.real}: not a folder")
    scores = score(recipes, gather_test_sets(args.pairs), args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scores.json").write_text(json.dumps(
        {label: {str(s): v for s, v in by_stage.items()} for label, by_stage in scores.items()},
        indent=1) + "\n")
    print(table(scores))
    if args.real is not None:
        rows = real_rows(args.real, recipes)
        (args.out / "real_frames.json").write_text(json.dumps(rows, indent=1) + "\n")
        print("\n" + real_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
