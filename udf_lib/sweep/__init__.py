"""``udf sweep``: explore a hyperparameter by training, one run per value.

A sweep trains one stage once per value of one or more configuration fields (or per
combination of values, and per seed), each run with the same data, validation, budget and
seed, and reports which learned best and fastest:

* :mod:`~udf_lib.sweep.grid`: the swept fields (``KEY=V1,V2``, dotted keys as ``udf config
  show`` prints them) and the runs they make, every value checked against the config first;
* :mod:`~udf_lib.sweep.runner`: each run a ``udf train`` process in ``OUT/runs/NAME/``,
  ``jobs`` at a time; a finished run is kept when the sweep starts again;
* :mod:`~udf_lib.sweep.report`: the runs' summaries, ``OUT/sweep.md``, ``sweep.png`` and
  ``sweep.json``.
"""
from __future__ import annotations

from .grid import Axis, SweepRun, format_value, parse_axis, sweep_runs
from .report import run_summary, score_name, sweep_figure, sweep_json, sweep_table, write_report
from .runner import (RUN_RECORD, RunRecord, SweepSettings, load_records, run_folder,
                     run_stages, run_sweep)

__all__ = ["Axis", "SweepRun", "parse_axis", "sweep_runs", "format_value", "SweepSettings",
           "RunRecord", "RUN_RECORD", "load_records", "run_sweep", "run_folder", "run_stages",
           "run_summary", "score_name",
           "sweep_table", "sweep_figure", "sweep_json", "write_report"]
