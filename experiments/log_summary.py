"""Step times and the gates of training runs, from their ``log.csv`` (RESULTS.md's training
times and the gates' open shares).

    python experiments/log_summary.py runs/full/stage2 runs/ungated/stage2 runs/moving/stage3

One row per stage folder: the steps logged, the median and mean of ``step_s`` (a paused or
shared machine inflates the mean, hardly the median), their sum (the training steps' time,
``elapsed_s`` of the last row; validation and checkpoints not included), and, where the run
had a rigid depth gate, the mean of ``depth_gate`` (the share of samples whose depth the rigid
terms could move), and where it had a consistency gate, the mean of ``con_gate`` (the share of
samples ``l_con`` taught).
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from udf_lib.train import read_log


def summary(folder: Path) -> dict[str, float | int | None]:
    """``steps``, ``median_step_s``, ``mean_step_s``, ``steps_min`` (their sum), ``depth_gate``
    and ``con_gate`` (each None where not logged) of one stage folder.

    Raises:
        SystemExit: no ``log.csv``, or one without a ``step_s`` column or rows.
    """
    log = folder / "log.csv"
    if not log.is_file():
        raise SystemExit(f"{log}: missing (a stage folder of udf train holds one)")
    rows = read_log(log)
    if not rows or "step_s" not in rows[0]:
        raise SystemExit(f"{log}: no rows with a step_s column")
    steps = [r["step_s"] for r in rows]
    gates = {}
    for name in ("depth_gate", "con_gate"):
        values = [r[name] for r in rows if name in r]
        gates[name] = sum(values) / len(values) if values else None
    return {"steps": len(rows), "median_step_s": statistics.median(steps),
            "mean_step_s": sum(steps) / len(steps), "steps_min": sum(steps) / 60, **gates}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path, help="stage folders (RUN/stageN)")
    args = p.parse_args(argv)
    print("| stage folder | steps | median step (s) | mean step (s) | steps' time (min) | "
          "depth gate open | consistency gate open |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for folder in args.folders:
        s = summary(folder)
        depth, con = ("–" if s[k] is None else f"{100 * s[k]:.1f} %"
                      for k in ("depth_gate", "con_gate"))
        print(f"| {folder} | {s['steps']} | {s['median_step_s']:.2f} | {s['mean_step_s']:.2f} | "
              f"{s['steps_min']:.1f} | {depth} | {con} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
