"""The main job, ``make demo`` = ``udf demo``: train the three stages briefly, evaluate, report.

:func:`run_demo` uses the shipped rendered world ``data_samples/`` (renders a small one into the
output folder when it is missing), trains all three stages with the ``tutorial`` recipe on a
quick schedule (:func:`demo_config`, at most :data:`DEMO_TRAIN_SECONDS` of training), evaluates
the result on the held-out evaluation set beside a zero prediction and OpenCV (DIS + SGBM), and
the shipped checkpoints ``data_samples/checkpoints/stage{1,2,3}.pt`` when they exist, and writes
``OUT/report.md`` with the loss curves, a validation picture per stage and the paper's tables.

``UDF_FAST=1`` in the environment (or ``fast=True``) runs a seconds-long smoke version: tiny
images and networks, two steps per stage (the tests use it).
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, Union

from . import evaluate, train
from .data.samples import SAMPLES_ROOT, ensure_samples
from .fileio import atomic_write_text
from .train_config import STAGES, Phase, StageConfig, TrainConfig

__all__ = ["DATA_SAMPLES", "DEMO_TRAIN_SECONDS", "fast_mode", "demo_config", "demo_data",
           "run_demo"]

PathLike = Union[str, os.PathLike]
#: The shipped rendered world (``data_samples/README.md``).
DATA_SAMPLES = SAMPLES_ROOT
#: The whole demo's target time (the README's 15 minutes on 2 cores, with half a minute to spare;
#: with 14 minutes the demo took 12.9 minutes on a 2-core AVX2 machine:
#: the evaluation needs 24 s of its 75 s reserve).
DEMO_TOTAL_SECONDS = 14.5 * 60.0
#: Time kept for the evaluation after training (zero, OpenCV, the demo run and the shipped
#: checkpoints on 20 pairs, and the report: 24 s on that machine).
EVALUATION_RESERVE_SECONDS = 75.0
#: Training time when the data is already there (the budget is what is left of
#: :data:`DEMO_TOTAL_SECONDS` after preparing the data, less the evaluation's reserve).
DEMO_TRAIN_SECONDS = DEMO_TOTAL_SECONDS - EVALUATION_RESERVE_SECONDS


def fast_mode() -> bool:
    """True when the environment asks for the smoke version (``UDF_FAST=1``)."""
    return os.environ.get("UDF_FAST", "") not in ("", "0")


#: Shares of the training budget, stages 1, 2, 3. Every stage is planned to its share from the
#: step times measured on the machine at hand (:mod:`udf_lib.budget`), so each keeps its
#: curriculum and cool-down however fast the CPU is. Stage 1 gets the largest share because
#: stages 2 and 3 need a trained flow; stage 3 the smallest, since it starts from a stage 2 that
#: already gates the rigid term's pull on the depth. With shares (0.5, 0.35, 0.15) the demo
#: ended at D1-all 30.1 % (target 35 %) and EPE-noc 60.3 % of zero flow's (target 60 %), so
#: stage 1 has a little more of the budget.
DEMO_SHARES = (0.55, 0.30, 0.15)


def demo_config(fast: bool = False) -> TrainConfig:
    """The ``tutorial`` recipe (planned to the demo's budget by :func:`run_demo`). ``fast``:
    64 x 32 images, quarter-width networks, two steps per stage, no plan."""
    config = TrainConfig.preset("tutorial")
    if not fast:
        return config
    stage = StageConfig(2, (Phase(0, 64, 32, 2),), lr=1e-3, val_every=0, checkpoint_every=2)
    changes = {"name": "tutorial (smoke)", "data.size": (64, 32),
               "networks.flow.width": 0.25, "networks.disp.width": 0.25,
               "networks.pose.width": 0.25, "schedule.stage1": stage, "schedule.stage2": stage,
               "schedule.stage3": stage, "schedule.stage_minutes": None,
               "runtime.bf16_stages": ()}   # float32: bf16 brings nothing on such small tensors
    for path, value in changes.items():
        config = config.set(path, value)
    return config


def demo_data(out: Path, log: Callable[[str], None] = print, progress: bool = True
              ) -> tuple[Path, Path]:
    """``(raw, kitti2015)`` folders: the ``data_samples/`` ones (the training drives are
    rendered on first use, :func:`udf_lib.data.samples.ensure_samples`, with a progress bar
    where ``progress``), or a small world rendered into ``out/world/`` where there is no
    ``data_samples/`` folder at all."""
    raw, val = DATA_SAMPLES / "raw", DATA_SAMPLES / "kitti2015"
    if (DATA_SAMPLES / "manifest.json").is_file() or (raw.is_dir() and val.is_dir()):
        ensure_samples(("raw", "kitti2015"), DATA_SAMPLES, progress=progress, log=log)
        return raw, val
    from .data import layouts

    log(f"udf demo: {DATA_SAMPLES} is missing; rendering a small world into {out / 'world'}")
    raw = layouts.write_raw(out / "world" / "raw", seed=0, count=100, progress=False)
    val = layouts.write_kitti2015(out / "world" / "kitti2015", seed=1, count=10, progress=False)
    return Path(raw), Path(val)


def _loss_summary(rows: list[dict[str, float]]) -> tuple[float, float, int]:
    """Mean total loss of the first and the last tenth (at least 1 step) of the last curriculum
    phase's steps, and that phase's step count (losses at different resolutions differ)."""
    if not rows:
        return math.nan, math.nan, 0
    last = [r for r in rows if (r["width"], r["height"]) == (rows[-1]["width"],
                                                            rows[-1]["height"])]
    last = [r for r in last if not r.get("skipped")]
    k = max(1, len(last) // 10)
    first, final = last[:k], last[-k:]
    return (sum(r["total"] for r in first) / k, sum(r["total"] for r in final) / k, len(last))


def _three_panels(path: Path, draw: Callable[[int, Any], None]) -> Path:
    """A 1 x 3 figure, ``draw(stage, axes)`` for each stage, written atomically to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    for stage, ax in zip(STAGES, axes):
        draw(stage, ax)
        ax.set_xlabel("step")
    fig.tight_layout()
    _save_figure(fig, path)
    plt.close(fig)
    return path


def _plot_losses(folder: Path, out: Path) -> Path:
    def draw(stage: int, ax: Any) -> None:
        rows = train.read_log(folder / f"stage{stage}" / "log.csv")
        if rows:
            steps, total = [r["step"] for r in rows], [r["total"] for r in rows]
            k = max(1, len(rows) // 20)
            smooth = [sum(total[max(0, i - k + 1):i + 1]) / len(total[max(0, i - k + 1):i + 1])
                      for i in range(len(total))]
            ax.plot(steps, total, lw=0.6, color="tab:blue", alpha=0.35, label="per step")
            ax.plot(steps, smooth, lw=1.5, color="tab:blue", label=f"mean of {k}")
            ax.legend(fontsize=8)
            for r0, r1 in zip(rows, rows[1:]):
                if (r0["width"], r0["height"]) != (r1["width"], r1["height"]):
                    ax.axvline(r1["step"], color="grey", ls="--", lw=0.8)
        ax.set_title(f"stage {stage} total loss")
    return _three_panels(out / "loss_curves.png", draw)


#: What each stage's validation curve in the report shows (a key of its ``val.csv``).
CURVE_KEYS = {1: ("flow.epe_noc", "flow EPE-noc (px)"), 2: ("disp.d1_all", "disparity D1-all"),
              3: ("score", "Fl-all + D1-all")}


def _plot_validation(folder: Path, out: Path) -> Path:
    """Each stage's validation curve (``val.csv``), with zero flow's EPE-noc for stage 1."""
    def draw(stage: int, ax: Any) -> None:
        key, label = CURVE_KEYS[stage]
        rows = [r for r in train.read_log(folder / f"stage{stage}" / "val.csv") if key in r]
        if rows:
            ax.plot([r["step"] for r in rows], [r[key] for r in rows], "o-", ms=3)
            last = rows[-1]
            if stage == 1 and "flow.epe_noc_vs_zero" in last:
                ax.axhline(last[key] / last["flow.epe_noc_vs_zero"], color="grey", ls="--",
                           lw=0.8, label="zero flow")
                ax.legend(fontsize=8)
        ax.set_title(f"stage {stage} validation: {label}")
    return _three_panels(out / "validation_curves.png", draw)


def _plan_lines(results: Sequence[train.StageResult]) -> list[str]:
    """The plan of each stage (``plan.json``), as report lines."""
    import json

    from .budget import Replan, StagePlan

    lines = []
    for r in results:
        path = r.folder / "plan.json"
        if path.is_file():
            lines.append("* " + StagePlan(**json.loads(path.read_text())).summary())
        path = r.folder / "replans.json"
        if path.is_file():   # the host's speed changed after the plan measured it
            replans = [Replan(**d) for d in json.loads(path.read_text())]
            if len(replans) <= 3:
                lines += ["  * " + x.summary(r.stage) for x in replans]
            else:
                slow = [x.slowdown for x in replans]
                lines.append(
                    f"  * re-planned {len(replans)} times between steps {replans[0].step} and "
                    f"{replans[-1].step} (its steps took {min(slow):.2f}-{max(slow):.2f}x the "
                    f"planned time): {replans[0].steps_before} -> {replans[-1].steps_after} "
                    f"steps; each change is in `{r.folder.name}/replans.json`")
    if not lines:
        return []
    return ["", "Each stage first measured this machine's step and validation times and scaled "
            "its schedule (steps, curriculum, warm-up, cool-down, validation interval) to its "
            f"share {DEMO_SHARES} of the budget (`udf_lib.budget`):", "", *lines]


def _save_figure(fig, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=100)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _fmt(v: float, percent: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "--"
    return f"{100 * v:.1f}%" if percent else f"{v:.3f}"


def _kept_start_notes(results: Sequence[train.StageResult]) -> list[str]:
    """Report lines for the stages whose best validation is their starting point (step 0)."""
    lines: list[str] = []
    for r in results:
        if r.best and r.best.get("step") == 0:
            lines += ["", f"Stage {r.stage} never beat its starting point on the validation set "
                      f"(best score {r.best['score']:.4f} at step 0): its `best.pt`, which the "
                      "evaluation below uses, holds the networks it started from."]
            if r.stage == 3:
                lines += ["Stage 3 needs a good flow: the rigid alignment refines the pose from "
                          "flow matches, and lambda_rig = 10 pulls the depth towards the rigid "
                          "flow of that pose. From the demo's few minutes of stage 1 that pull "
                          "undoes the stereo fit of stage 2; from a trained flow it does not "
                          "(RESULTS.md, \"The demo's stage 3\")."]
    return lines


def _train_budget(start: float, train_seconds: float | None) -> float:
    """The training seconds: ``train_seconds``, or what is left of :data:`DEMO_TOTAL_SECONDS`
    since ``start`` (``time.monotonic()``) less :data:`EVALUATION_RESERVE_SECONDS`, at least a
    minute."""
    if train_seconds is not None:
        return train_seconds
    budget = DEMO_TOTAL_SECONDS - (time.monotonic() - start) - EVALUATION_RESERVE_SECONDS
    return max(budget, 60.0)


def _evaluate(run: Path, val: Path, size: tuple[int, int], train_minutes: float
              ) -> dict[str, Mapping[str, float]]:
    """The metrics on the evaluation set ``val`` of a zero prediction, OpenCV, the demo's run
    (at the training ``size``, W x H) and the shipped checkpoints that exist, by row name."""
    evaluated: dict[str, Mapping[str, float]] = {}
    evaluated["zero prediction"] = evaluate.evaluate_kitti2015(
        evaluate.ZeroPredictor(), val, size=None, progress=False)
    evaluated["OpenCV DIS + SGBM"] = evaluate.evaluate_kitti2015(
        evaluate.make_predictor("opencv"), val, size=None, progress=False)
    evaluated[f"udf, demo ({train_minutes:.0f} min)"] = evaluate.evaluate_kitti2015(
        evaluate.load_predictor(run), val, size=size, progress=False)
    shipped = [DATA_SAMPLES / "checkpoints" / f"stage{s}.pt" for s in (1, 2, 3)]
    for path in shipped:
        if path.is_file():
            evaluated[f"udf, shipped {path.stem} (full recipe)"] = evaluate.evaluate_kitti2015(
                evaluate.load_predictor(path), val, size="auto", progress=False)
    return evaluated


def _training_lines(results: Sequence[train.StageResult], config: TrainConfig) -> list[str]:
    """The report's training table: per stage the steps done, the mean total loss of the first
    and the last tenth of the last phase's steps, and the best validation."""
    lines = [
        "## Training",
        "",
        "| stage | steps done / scheduled | total loss, first 10% | last 10% | best validation |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in results:
        first, last, _ = _loss_summary(train.read_log(r.folder / "log.csv"))
        best = ", ".join(f"{k} {v:.4g}" for k, v in r.best.items() if k not in ("score", "step"))
        lines.append(f"| {r.stage} | {r.step} / {config.stage(r.stage).steps} | {first:.4f} | "
                     f"{last:.4f} | {best} (step {r.best.get('step', '--')}) |")
    return lines


def _picture_lines(results: Sequence[train.StageResult], out: Path, curves: Path,
                   figure: Path) -> list[str]:
    """The report's figures: the validation and loss curves, and each stage's last validation
    picture (paths relative to the report's folder ``out``)."""
    lines = ["", "Validation curves (stage 1 beside zero flow):", "",
             f"![validation]({curves.name})"]
    lines += ["", "Loss curves (dashed: the resolution curriculum's switch; the loss of the "
              "last phase is summarised above):", "", f"![losses]({figure.name})", ""]
    for r in results:
        pics = sorted(r.folder.glob("val_*.png"))
        if pics:
            rel = pics[-1].relative_to(out)
            lines += [f"Stage {r.stage} on the first evaluation pair (image, flow, disparity, "
                      f"motion mask):", "", f"![stage {r.stage}]({rel.as_posix()})", ""]
    return lines


def _evaluation_lines(evaluated: Mapping[str, Mapping[str, float]]) -> list[str]:
    """The report's evaluation: a table of the main metrics of every row of ``evaluated``, and
    the paper's Tables 1, 2 and 5 with its KITTI numbers as reference rows."""
    lines = ["## Evaluation", "",
             "| method | flow EPE-all | EPE-noc | Fl-all | disp D1-all | depth abs rel |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, res in evaluated.items():
        lines.append(f"| {name} | {_fmt(res.get('flow.epe_all'))} | "
                     f"{_fmt(res.get('flow.epe_noc'))} | {_fmt(res.get('flow.fl_all'), True)} | "
                     f"{_fmt(res.get('disp.d1_all'), True)} | "
                     f"{_fmt(res.get('depth.abs_rel'))} |")
    rows: dict[str, dict[str, float]] = {}
    for name, res in evaluated.items():
        rows.update(evaluate.rows_from_results(res, name))
    lines += ["", "The paper's tables (its KITTI numbers as reference rows; ours are on the "
              "rendered evaluation set):", "", evaluate.format_table1(rows), "",
              evaluate.format_table2(rows), "", evaluate.format_table5(rows), ""]
    return lines


def run_demo(out: PathLike = "runs/demo", fast: bool | None = None,
             train_seconds: float | None = None, progress: bool = True,
             data: tuple[PathLike, PathLike] | None = None,
             log: Callable[[str], None] = print) -> Path:
    """Train, evaluate and write ``out/report.md`` (see the module docstring); returns its path.

    Args:
        out: output folder (the run is ``out/run/``; an earlier run there is replaced).
        fast: the smoke version (default: :func:`fast_mode`).
        train_seconds: training budget of the three stages (default :data:`DEMO_TRAIN_SECONDS`).
        progress: tqdm bars.
        data: ``(raw, kitti2015)`` folders instead of :func:`demo_data`'s.
        log: where progress messages go.
    """
    fast = fast_mode() if fast is None else fast
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    raw, val = demo_data(out, log, progress) if data is None else (Path(data[0]), Path(data[1]))
    config = demo_config(fast)
    run = out / "run"
    if run.exists():
        shutil.rmtree(run)
    budget = _train_budget(start, train_seconds)
    log(f"udf demo: training the three stages ({config.name} recipe, planned to "
        f"{budget / 60:.1f} min, shares {DEMO_SHARES}) on {raw}")
    results = train.run_all(config, raw, val, run, seconds=budget, progress=progress, log=log,
                            plan=not fast, shares=DEMO_SHARES)
    train_minutes = (time.monotonic() - start) / 60

    log(f"udf demo: evaluating on {val}")
    evaluated = _evaluate(run, val, config.data.size, train_minutes)
    figure = _plot_losses(run, out)
    curves = _plot_validation(run, out)
    lines = [
        "# udf demo report",
        "",
        f"Training data `{raw}`, evaluation set `{val}` (held out: a different world). Recipe "
        f"`{config.name}` on the demo's quick schedule, {train_minutes:.1f} minutes of training "
        f"in all; the whole demo took {(time.monotonic() - start) / 60:.1f} minutes.",
        "",
    ]
    lines += _training_lines(results, config)
    lines += _kept_start_notes(results)
    lines += _plan_lines(results)
    lines += _picture_lines(results, out, curves, figure)
    lines += _evaluation_lines(evaluated)
    report = out / "report.md"
    atomic_write_text(report, "\n".join(lines))
    log(f"udf demo: wrote {report}")
    return report
