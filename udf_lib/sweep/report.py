"""What a sweep reports: each run's summary from its logs (:func:`run_summary`), and the three
files of ``OUT``: ``sweep.md`` (:func:`sweep_table`, a row per run), ``sweep.png``
(:func:`sweep_figure`, every run's validation curve) and ``sweep.json`` (:func:`sweep_json`).

The score of a validation is the stage's :func:`udf_lib.train.validation_score` (lower is
better): stage 1 the flow's EPE-noc in pixels, stage 2 the disparity's D1-all (a fraction),
stage 3 Fl-all + D1-all.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence, Union

from ..fileio import atomic_write, atomic_write_text
from ..train.records import read_log
from ..train.validation import validation_score
from ..train_config import VAL_METRICS

if TYPE_CHECKING:
    from .runner import RunRecord

__all__ = ["run_summary", "score_name", "sweep_table", "sweep_figure", "sweep_json",
           "write_report"]

PathLike = Union[str, os.PathLike]


def score_name(stage: int) -> str:
    """The validation score of ``stage`` as the table heads it (``flow.epe_noc``)."""
    return " + ".join(VAL_METRICS[stage])


def run_summary(folder: PathLike, stage: int) -> dict[str, Any]:
    """A stage folder's ``log.csv`` and ``val.csv`` in brief.

    Returns:
        ``steps`` (the last logged step), ``train_s`` (seconds of training at that step,
        ``elapsed_s`` of ``log.csv``), ``best`` and ``best_step`` (the lowest validation score
        and its step), ``last`` (the last validation's score; these three None without a
        validation) and ``curve``: ``[step, train seconds at that step, score]`` per
        validation.
    """
    folder = Path(folder)
    rows = read_log(folder / "log.csv")
    elapsed = {int(r["step"]): r.get("elapsed_s", math.nan) for r in rows}
    curve = []
    for v in read_log(folder / "val.csv"):
        if all(k in v for k in VAL_METRICS[stage]):
            step = int(v["step"])
            curve.append([step, round(elapsed.get(step, 0.0), 2),
                          validation_score(stage, v)])
    best = min(curve, key=lambda c: c[2]) if curve else None
    return {"steps": int(rows[-1]["step"]) if rows else 0,
            "train_s": round(rows[-1].get("elapsed_s", math.nan), 2) if rows else 0.0,
            "best": None if best is None else best[2],
            "best_step": None if best is None else best[0],
            "last": curve[-1][2] if curve else None,
            "curve": curve}


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def sweep_table(records: Sequence["RunRecord"], stage: int) -> str:
    """``sweep.md``'s table: per run its label, steps, training and wall seconds, the best
    validation score and its step, and the last score (a failed run says so)."""
    score = score_name(stage)
    lines = [f"| run | steps | training (s) | wall (s) | best {score} | at step | last {score} |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in records:
        s = r.summary
        if r.status in ("failed", "pending"):
            what = f"failed (exit {r.returncode}, `{r.log}`)" if r.status == "failed" \
                else "not trained"
            lines.append(f"| {r.run.label} | {what} | | | | | |")
            continue
        wall = "-" if r.wall_s is None else f"{r.wall_s:.0f}"
        lines.append(f"| {r.run.label} | {s['steps']} | {s['train_s']:.0f} | {wall} | "
                     f"{_fmt(s['best'])} | {s['best_step'] if s['best_step'] is not None else '-'}"
                     f" | {_fmt(s['last'])} |")
    return "\n".join(lines)


def sweep_figure(records: Sequence["RunRecord"], stage: int, path: PathLike | None = None):
    """Every run's validation curve, by step (left) and by training seconds (right), one colour
    per combination of values (its seeds share it), labelled by the values. Written
    atomically to ``path`` (PNG) when given; returns the matplotlib ``Figure`` (made without
    pyplot, so it leaves the notebook's backend alone)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.6))
    axes = fig.subplots(1, 2, sharey=True)
    colours = {}
    for r in records:
        curve = r.summary.get("curve") or []
        if not curve:
            continue
        key = r.run.settings
        first = key not in colours
        colour = colours.setdefault(key, f"C{len(colours) % 10}")
        for ax, x in zip(axes, (0, 1)):
            ax.plot([c[x] for c in curve], [c[2] for c in curve], "o-", ms=3, lw=1.3,
                    color=colour, alpha=1.0 if first else 0.6,
                    label=r.run.label.split(", seed=")[0] if first and x == 0 else None)
    axes[0].set_xlabel("step")
    axes[1].set_xlabel("training time (s)")
    axes[0].set_ylabel(f"validation {score_name(stage)} (lower is better)")
    if colours:
        axes[0].legend(fontsize=8)
    fig.suptitle(f"udf sweep, stage {stage}")
    fig.tight_layout()
    if path is not None:
        atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=100))
    return fig


def sweep_json(records: Sequence["RunRecord"], stage: int,
               settings: Mapping[str, Any]) -> dict[str, Any]:
    """``sweep.json``: the shared ``settings``, the score's name and a dict per run (name,
    label, settings, seed, status, wall seconds and the summary)."""
    return {"stage": stage, "score": score_name(stage), "settings": dict(settings),
            "runs": [{"name": r.run.name, "label": r.run.label,
                      "settings": [list(s) for s in r.run.settings], "seed": r.run.seed,
                      "status": r.status, "returncode": r.returncode, "wall_s": r.wall_s,
                      **r.summary} for r in records]}


def write_report(records: Sequence["RunRecord"], stage: int, settings: Mapping[str, Any],
                 out: PathLike, command: str | None = None) -> tuple[Path, Path, Path]:
    """Write ``OUT/sweep.md`` (with ``command``, the line that made it, when given),
    ``OUT/sweep.png`` and ``OUT/sweep.json``; their paths."""
    out = Path(out)
    head = [f"# udf sweep, stage {stage}", ""]
    if command:
        head += ["```", command, "```", ""]
    shared = ", ".join(f"{k} {v}" for k, v in settings.items() if v is not None)
    head += [f"Every run: {shared}. Score: validation {score_name(stage)} (lower is better); "
             f"training (s): the seconds of training at the last step; wall (s): the whole "
             f"`udf train` command.", "", ""]
    md, png, js = out / "sweep.md", out / "sweep.png", out / "sweep.json"
    atomic_write_text(md, "\n".join(head) + sweep_table(records, stage) + "\n")
    sweep_figure(records, stage, png)
    atomic_write_text(js, json.dumps(sweep_json(records, stage, settings), indent=1) + "\n")
    return md, png, js
