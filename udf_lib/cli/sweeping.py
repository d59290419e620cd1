"""``udf sweep``: train one stage once per value of a configuration field (:mod:`udf_lib.sweep`)
and report the runs side by side."""
from __future__ import annotations

import argparse
import shlex
import signal
import sys
from pathlib import Path

from .args import int_range, parse_device, parse_minutes


def _sweep_settings(args: argparse.Namespace):
    """The settings every run shares, with the data and checkpoint checked first."""
    from ..demo import DATA_SAMPLES
    from ..sweep import SweepSettings

    data = Path(args.data) if args.data else DATA_SAMPLES / "raw"
    val = None if args.no_val else Path(args.val) if args.val else DATA_SAMPLES / "kitti2015"
    init = args.init
    if init is None and args.stage > 1:
        init = DATA_SAMPLES / "checkpoints" / f"stage{args.stage - 1}.pt"
    if args.data is None or (args.val is None and not args.no_val):
        from ..data.samples import ensure_samples
        ensure_samples(("raw", "kitti2015"), DATA_SAMPLES)   # the drives: rendered on first use
    for flag, path in (("--data", data), ("--val", val)):
        if path is not None and not path.exists():
            raise FileNotFoundError(2, "no such file or folder", f"{flag} {path}")
    if init is not None and not Path(init).is_file():
        raise FileNotFoundError(2, "no such checkpoint (stages 2 and 3 start from one: --init)",
                                str(init))
    return SweepSettings(stage=args.stage, data=data, val=val, max_steps=args.max_steps,
                         minutes=args.minutes, init=None if init is None else Path(init),
                         plan=not args.no_plan,
                         jobs=args.jobs, device=args.device)


def _command_line(args: argparse.Namespace) -> str:
    """The sweep's command as a user would type it (for ``sweep.md``)."""
    words = ["udf", "sweep", "--stage", str(args.stage)]
    words += [w for t in args.set for w in ("--set", t)]
    for flag in ("config", "seeds", "minutes", "max_steps", "data", "val", "init", "out",
                 "jobs", "device"):
        value = getattr(args, flag)
        if value is not None and not (flag, value) in (("config", "tutorial"), ("seeds", 1),
                                                        ("jobs", 1)):
            words += ["--" + flag.replace("_", "-"), str(value)]
    words += [f for f, on in (("--no-plan", args.no_plan), ("--no-val", args.no_val)) if on]
    return " ".join(shlex.quote(w) for w in words)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from ..folders import check_output_folder
    from ..sweep import parse_axis, run_sweep, sweep_runs, write_report
    from ..train_config import load_config

    out = check_output_folder(args.out, "--out")
    runs = sweep_runs(load_config(args.config), [parse_axis(t) for t in args.set], args.seeds)
    settings = _sweep_settings(args)
    # a kill (SIGTERM) ends the runs still training too, as Ctrl-C does
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    records = run_sweep(runs, settings, out, progress=not args.no_progress)
    shared = {"config": args.config, "data": str(settings.data), "val": str(settings.val),
              "max steps": settings.max_steps, "minutes": settings.minutes,
              "planned": None if settings.max_steps else settings.plan,
              "init": None if settings.init is None else str(settings.init),
              "jobs": settings.jobs}
    command = _command_line(args)
    md, png, _ = write_report(records, args.stage, shared, out, command)
    print(md.read_text(encoding="utf-8").rsplit("\n\n", 1)[-1], end="")
    print(f"udf sweep: wrote {md}, {png} and {out / 'sweep.json'}")
    failed = [r for r in records if r.status == "failed"]
    if failed:
        print(f"udf sweep: error: {len(failed)} of {len(records)} runs failed (first: "
              f"{failed[0].run.label}, see {failed[0].log}); run the same command again to "
              f"retry them", file=sys.stderr)
        return 1
    return 0


def add_sweep(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="train one stage once per value of a config field and "
                                     "compare the validation curves",
                       description="Explore hyperparameters by training: one udf train run "
                                   "per value (or combination of values, and seed), each with "
                                   "the same data, budget and seed, into OUT/runs/NAME/; "
                                   "writes OUT/sweep.md, sweep.png (every validation curve) "
                                   "and sweep.json. Started again, it keeps the runs that "
                                   "finished.")
    p.add_argument("--stage", type=int, choices=(1, 2, 3), required=True,
                   help="the stage each run trains")
    p.add_argument("--set", action="append", required=True, metavar="KEY=V1,V2,...",
                   help="a field to sweep by its dotted key (udf config show lists them) and "
                        "its values, e.g. loss.lambda_sm=2,10; a list value in brackets: "
                        "data.size=[208,64],[416,128]; repeat for a grid of combinations; one "
                        "value sets that field in every run")
    p.add_argument("--config", default="tutorial",
                   help="the base recipe: tutorial | paper | a JSON config (default tutorial)")
    p.add_argument("--seeds", type=int_range(1, 100), default=1, metavar="K",
                   help="repeat each value with K seeds (the config's seed, +1, ...)")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=parse_minutes, default=None,
                        help="each run's budget; its schedule is planned to fit it (default: "
                             "the config's schedule.stage_minutes, tutorial 10)")
    budget.add_argument("--max-steps", type=int_range(1), default=None,
                        help="each run stops at this step (the recipe's schedule, unplanned)")
    p.add_argument("--no-plan", action="store_true",
                   help="with a time budget: keep the recipe's schedule and stop each run by "
                        "the clock (on a shared machine, whose step times vary, the plans "
                        "would differ)")
    p.add_argument("--data", default=None, help="training data, as udf train --data "
                                                "(default data_samples/raw)")
    p.add_argument("--val", default=None,
                   help="KITTI-2015-layout validation folder (default data_samples/kitti2015)")
    p.add_argument("--no-val", action="store_true", help="no validation (no curves, no scores)")
    p.add_argument("--init", default=None,
                   help="stages 2 and 3: the checkpoint every run starts from (default the "
                        "shipped data_samples/checkpoints/stage{N-1}.pt)")
    p.add_argument("--out", required=True, help="the sweep's folder")
    p.add_argument("--jobs", type=int_range(1, 64), default=1, metavar="J",
                   help="runs trained side by side, each with cores/J threads (default 1)")
    p.add_argument("--device", type=parse_device, default=None,
                   help="cpu, cuda, ... (default: udf train's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)
