"""Every row of RESULTS.md, from the checkpoints of ``experiments/full_cpu.sh``.

    python experiments/results.py            # after bash experiments/full_cpu.sh
    python experiments/results.py --shipped  # on a fresh clone, after
                                             # bash experiments/full_cpu.sh --render-only

1. exports the recipe's best checkpoints to ``data_samples/checkpoints/`` (``udf export``:
   float16, prediction-only): ``stage1.pt`` (PWC-only), ``stage2.pt`` (Ego-motion; with the
   alignment switched on at evaluation, Ego+align), ``stage3.pt`` (Full), ``stereo_only.pt``;
2. runs ``udf evaluate`` for every method on the held-out test sets (the KITTI 2015 layout set
   of seed 201 and odometry sequences 09 and 10 of seeds 209 and 210; none was seen in training
   or validation), each writing its numbers to ``runs/results/NAME.json``;
3. writes ``runs/results/tables.md``: the paper's Tables 1-5 with these rows and, under each
   table, the command of every row.

With ``--shipped`` step 1 is skipped and the shipped checkpoints are evaluated as they are (the
row of the float32 training checkpoint, which is not shipped, is left out): the tables of
RESULTS.md from a fresh clone, with the held-out test sets rendered and no training.

Every command is printed before it runs; a row whose JSON already exists is not rerun (delete
``runs/results/`` to redo everything).
"""
from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from udf_lib import evaluate  # noqa: E402
from udf_lib.train_config import load_config  # noqa: E402

UDF = str(Path(sys.executable).parent / "udf")
OUT = Path("runs/results")
CKPT = Path("data_samples/checkpoints")
TEST = "runs/world/test_kitti2015"
ODO = "runs/world/test_odometry"
SEQUENCES = ("09", "10")

EXPORTS = {
    "stage1": "runs/full/stage1/best.pt",
    "stage2": "runs/full/stage2/best.pt",
    "stage3": "runs/full/stage3/best.pt",
    "stereo_only": "runs/stereo_only/stage2/best.pt",
}
#: how the rows of the variational refinement (udf evaluate --variational) are labelled
_VAR = "+ variational refinement (option)"
#: name -> (label in the tables, udf evaluate arguments)
KITTI_ROWS = {
    "zero": ("Zero prediction", ["--method", "zero"]),
    "opencv": ("OpenCV DIS-medium + SGBM", ["--method", "opencv"]),
    "stage1": ("PWC-only (stage 1)", ["--checkpoint", f"{CKPT}/stage1.pt"]),
    "stereo_only": ("Stereo-only", ["--checkpoint", f"{CKPT}/stereo_only.pt", "--no-align"]),
    "stage2": ("Ego-motion (stage 2)", ["--checkpoint", f"{CKPT}/stage2.pt"]),
    "stage3": ("Full (stage 3)", ["--checkpoint", f"{CKPT}/stage3.pt"]),
    "stage3_fp32": ("Full (stage 3), float32 training checkpoint",
                    ["--checkpoint", EXPORTS["stage3"]]),
    # the option beyond the paper: the networks' outputs refined by udf_lib.variational
    "stage1_variational": (f"PWC-only {_VAR}", ["--checkpoint", f"{CKPT}/stage1.pt",
                                                "--variational"]),
    "stereo_only_variational": (f"Stereo-only {_VAR}", ["--checkpoint",
                                                        f"{CKPT}/stereo_only.pt", "--no-align",
                                                        "--variational"]),
    "stage2_variational": (f"Ego-motion (stage 2) {_VAR}", ["--checkpoint", f"{CKPT}/stage2.pt",
                                                            "--variational"]),
    "stage3_variational": (f"Full (stage 3) {_VAR}", ["--checkpoint", f"{CKPT}/stage3.pt",
                                                      "--variational"]),
}
#: how the rows of the earlier recipe with PWC-Disp started at random are labelled
_S9 = "earlier recipe"
_LONGER = load_config(str(ROOT / "experiments" / "pwc_longer.json")).stage(1).steps
#: ablation runs of experiments/ablations.sh -> their label in the tables
ABLATIONS = {
    "pwc_longer": f"PWC-only + {_LONGER} steps of stage-1 loss (ablation, claim 3)",
    "ungated": "Ego-motion, the paper's ungated stage 2 (ablation, claim 4)",
    "moving": "Full + moving-region photometric term (lever, claim 6)",
    # its last step: stage 3 never beat its start on the validation score (D1-all 13.7 -> 15.8 %
    # while Fl-all fell), so its best.pt holds the ungated stage 2's networks
    "ungated_full": "Full from the ungated stage 2, ungated, last step (ablation, claims 1, 2, 4)",
    "stage2_iter": "Ego+align, region chosen 3 times (lever, claims 2 and 5)",
    "stage3_iter": "Full, region chosen 3 times at evaluation (lever, claims 2 and 5)",
    "align_iter": "Full, stage 3 with the region chosen 3 times (lever, claims 2, 4, 5)",
    "stage2_relative": "Ego+align, R ranked by distance / depth (lever, claims 2 and 5)",
    "stage3_relative": "Full, R ranked by distance / depth (lever, claims 2 and 5)",
    "flow_backward": "Full, stage 3 also trains the backward flow (lever, claims 2-4)",
    "census": "Full, stage 3 with census terms on flow and stereo (lever, real frames)",
    # an earlier recipe: PWC-Disp started at random (options.disp_from_flow = false,
    # the paper's start), which learnt the layout and ignored the right image; its runs, kept in
    # runs/s9/ (an earlier version of full_cpu.sh and ablations.sh), are the option's rows
    "s9_stereo_only": f"Stereo-only, PWC-Disp started at random ({_S9})",
    "s9_stage2": f"Ego-motion, PWC-Disp started at random ({_S9})",
    "s9_stage3": f"Full, PWC-Disp started at random ({_S9})",
    "s9_ungated": f"Ego-motion, ungated stage 2, PWC-Disp started at random ({_S9})",
    "s9_ungated_full": f"Full from the ungated stage 2, PWC-Disp started at random ({_S9})",
    "s9_moving": f"Full + moving-region term, PWC-Disp started at random ({_S9})",
}
#: ablation -> the checkpoint ablations.sh evaluates (the s9 rows: the runs of the earlier recipe,
#: kept in runs/s9/)
ABLATION_CHECKPOINT = {"pwc_longer": "runs/pwc_longer/stage1/best.pt",
                       "ungated": "runs/ungated/stage2/best.pt",
                       "moving": "runs/moving/stage3/best.pt",
                       "ungated_full": "runs/ungated/stage3/last.pt",
                       "stage2_iter": "runs/full/stage2/best.pt",
                       "stage3_iter": "runs/full/stage3/best.pt",
                       "align_iter": "runs/align_iter/stage3/best.pt",
                       "stage2_relative": f"{CKPT}/stage2.pt",
                       "stage3_relative": f"{CKPT}/stage3.pt",
                       "flow_backward": "runs/flow_backward/stage3/best.pt",
                       "census": "runs/census/stage3/best.pt",
                       "s9_stereo_only": "runs/s9/stereo_only/stage2/best.pt",
                       "s9_stage2": "runs/s9/full/stage2/best.pt",
                       "s9_stage3": "runs/s9/full/stage3/best.pt",
                       "s9_ungated": "runs/s9/ungated/stage2/best.pt",
                       "s9_ungated_full": "runs/s9/ungated/stage3/best.pt",
                       "s9_moving": "runs/s9/moving/stage3/best.pt"}
#: ablation -> the extra udf evaluate arguments of its row
ABLATION_ARGS = {"stage2_iter": "--align-iterations 3",
                 "stage3_iter": "--align-iterations 3",
                 "stage2_relative": "--align-selection relative",
                 "stage3_relative": "--align-selection relative"}
#: ablation runs whose odometry experiments/ablations.sh evaluates -> their label, and the labels
#: of their MotionNet and aligned rows in Tables 3 and 4
ODO_ABLATIONS = {
    "ungated": ("Ego-motion, ungated stage 2 (ablation, claim 4)",
                {"Ego-motion": "Ego-motion, ungated stage 2, MotionNet (ablation, claim 4)",
                 "Ego+align": "Ego-motion, ungated stage 2, aligned (ablation, claim 4)"}),
    "ungated_full": (ABLATIONS["ungated_full"],
                     {"Ego-motion": "Full from the ungated stage 2, MotionNet (ablation)",
                      "Ego+align": "Full from the ungated stage 2, aligned (ablation)"}),
    "stage2_iter": (ABLATIONS["stage2_iter"],
                    {"Ego+align": "Ego+align, region chosen 3 times (lever, claims 2 and 5)"}),
    "stage3_iter": (ABLATIONS["stage3_iter"],
                    {"Ego+align": "Full, aligned, region chosen 3 times at evaluation (lever)"}),
    "align_iter": (ABLATIONS["align_iter"],
                   {"Ego-motion": "Full, region chosen 3 times in stage 3, MotionNet (lever)",
                    "Ego+align": "Full, region chosen 3 times in stage 3, aligned (lever)"}),
    "stage2_relative": (ABLATIONS["stage2_relative"],
                        {"Ego+align": "Ego+align, R ranked by distance / depth (lever)"}),
    "stage3_relative": (ABLATIONS["stage3_relative"],
                        {"Ego+align": "Full, aligned, R ranked by distance / depth (lever)"}),
    "flow_backward": (ABLATIONS["flow_backward"],
                      {"Ego-motion": "Full, backward flow trained in stage 3, MotionNet (lever)",
                       "Ego+align": "Full, backward flow trained in stage 3, aligned (lever)"}),
    "census": (ABLATIONS["census"],
               {"Ego-motion": "Full, census terms in stage 3, MotionNet (lever)",
                "Ego+align": "Full, census terms in stage 3, aligned (lever)"}),
    "s9_stage2": (ABLATIONS["s9_stage2"],
                  {"Ego-motion": f"Ego-motion, MotionNet, PWC-Disp started at random ({_S9})",
                   "Ego+align": f"Ego+align, PWC-Disp started at random ({_S9})"}),
    "s9_stage3": (ABLATIONS["s9_stage3"],
                  {"Ego-motion": f"Full, MotionNet, PWC-Disp started at random ({_S9})",
                   "Ego+align": f"Full, aligned, PWC-Disp started at random ({_S9})"}),
    "s9_ungated": (ABLATIONS["s9_ungated"],
                   {"Ego-motion": f"Ego-motion ungated, MotionNet, PWC-Disp at random ({_S9})",
                    "Ego+align": f"Ego-motion ungated, aligned, PWC-Disp at random ({_S9})"}),
}
#: the odometry rows: the KITTI rows of the models with a pose, with the same arguments
ODO_ROWS = {name: KITTI_ROWS[name]
            for name in ("stage2", "stage3", "stage2_variational", "stage3_variational")}


def run(cmd: list[str]) -> str:
    text = " ".join(shlex.quote(c) for c in cmd)
    print(f"$ {text}", flush=True)
    start = time.monotonic()
    subprocess.run(cmd, check=True, cwd=ROOT)
    print(f"  ({time.monotonic() - start:.0f} s)", flush=True)
    return text


def _ablation_command(name: str, data: str) -> str:
    """How an ablation row's numbers were made (RESULTS.md's command column)."""
    if name.startswith("s9_"):
        return (f"udf evaluate {data} --checkpoint {ABLATION_CHECKPOINT[name]} (runs of an "
                "earlier version of experiments/full_cpu.sh and ablations.sh, PWC-Disp started "
                "at random)")
    extra = f" {ABLATION_ARGS[name]}" if name in ABLATION_ARGS else ""
    return (f"bash experiments/ablations.sh (udf evaluate {data} --checkpoint "
            f"{ABLATION_CHECKPOINT[name]}{extra})")


def shown(cmd: str) -> str:
    """The command as RESULTS.md shows it (``udf`` instead of the venv's full path)."""
    return cmd.replace(UDF, "udf")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shipped", action="store_true",
                   help="evaluate data_samples/checkpoints/ as shipped: no export from runs/, "
                        "no row of the float32 training checkpoint")
    args = p.parse_args(argv)
    for folder in (TEST, ODO):
        if not (ROOT / folder).is_dir():
            raise SystemExit(f"{folder}: missing; render the test sets with "
                             "bash experiments/full_cpu.sh --render-only")
    (ROOT / OUT).mkdir(parents=True, exist_ok=True)
    commands: dict[str, str] = {}
    for name, src in ({} if args.shipped else EXPORTS).items():
        # always (seconds each): a checkpoint shipped before this run must never be evaluated
        # in its place
        if not (ROOT / src).is_file():
            raise SystemExit(f"{src}: missing; run bash experiments/full_cpu.sh first")
        run([UDF, "export", src, str(CKPT / f"{name}.pt")])
    results: dict[str, dict] = {}
    for name, (label, row_args) in KITTI_ROWS.items():
        if args.shipped and set(row_args) & set(EXPORTS.values()):
            continue   # a training checkpoint of runs/, which is not shipped
        js = OUT / f"kitti_{name}.json"
        cmd = [UDF, "evaluate", "--data", TEST, *row_args, "--no-progress", "--json", str(js)]
        text = " ".join(shlex.quote(c) for c in cmd)
        if not (ROOT / js).exists():
            text = run(cmd)
        commands[label] = shown(text)
        results[label] = json.loads((ROOT / js).read_text())
    odo: dict[str, dict[str, dict]] = {}
    for name, (label, row_args) in ODO_ROWS.items():
        for seq in SEQUENCES:
            js = OUT / f"odometry_{seq}_{name}.json"
            cmd = [UDF, "evaluate", "--layout", "odometry", "--data", ODO, "--sequence", seq,
                   *row_args, "--no-progress", "--json", str(js)]
            text = " ".join(shlex.quote(c) for c in cmd)
            if not (ROOT / js).exists():
                text = run(cmd)
            commands[f"{label}, sequence {seq}"] = shown(text)
            for row, values in evaluate.rows_from_results(
                    json.loads((ROOT / js).read_text()), label).items():
                odo.setdefault(row, {})[seq] = values
    for name, (label, _) in ODO_ABLATIONS.items():   # experiments/ablations.sh, where it ran
        files = {seq: ROOT / OUT / f"odometry_{seq}_{name}.json" for seq in SEQUENCES}
        if not all(f.exists() for f in files.values()):
            continue
        for seq, f in files.items():
            commands[f"{label}, sequence {seq}"] = _ablation_command(
                name, f"--layout odometry --data {ODO} --sequence {seq}")
            for row, values in evaluate.rows_from_results(json.loads(f.read_text()),
                                                          label).items():
                odo.setdefault(row, {})[seq] = values
    # the rows of each table, named as the paper names them: (label, run, row prefix)
    split = {name: evaluate.rows_from_results(res, "r") for name, res in results.items()}
    by_name = dict(zip((label for label, _ in KITTI_ROWS.values()), KITTI_ROWS))
    split = {by_name[label]: rows for label, rows in split.items()}
    for name in ABLATIONS:   # experiments/ablations.sh, where it has run
        extra = ROOT / OUT / f"kitti_{name}.json"
        if extra.exists():
            split[name] = evaluate.rows_from_results(json.loads(extra.read_text()), "r")
            commands[ABLATIONS[name]] = _ablation_command(name, f"--data {TEST}")

    def pick(spec):
        return {label: split[run][{"": "r", "ego": "r (Ego-motion)",
                                   "align": "r (Ego+align)"}[row]]
                for label, run, row in spec if run in split}

    t1 = pick([("Zero prediction", "zero", ""), ("OpenCV DIS medium", "opencv", ""),
               ("PWC-only", "stage1", ""),
               (ABLATIONS["pwc_longer"], "pwc_longer", ""),
               ("Ego-motion (rigid flow, stage 2)", "stage2", "ego"),
               ("Ego+align (rigid flow, stage 2)", "stage2", "align"),
               ("Full (optical flow, stage 3)", "stage3", ""),
               ("Full's rigid flow, Ego-motion", "stage3", "ego"),
               ("Full's rigid flow, Ego+align", "stage3", "align"),
               (f"PWC-only {_VAR}", "stage1_variational", ""),
               (f"Ego+align (rigid flow, stage 2) {_VAR}", "stage2_variational", "align"),
               (f"Full (optical flow, stage 3) {_VAR}", "stage3_variational", ""),
               (f"Full's rigid flow, Ego+align {_VAR}", "stage3_variational", "align"),
               (f"Ego+align (rigid flow), PWC-Disp started at random ({_S9})", "s9_stage2",
                "align"),
               (ABLATIONS["s9_stage3"], "s9_stage3", ""),
               (f"Full's rigid flow, Ego+align, PWC-Disp started at random ({_S9})",
                "s9_stage3", "align"),
               ("Ego-motion, ungated stage 2 (ablation, claim 4)", "ungated", "ego"),
               ("Ego+align, ungated stage 2 (ablation, claim 4)", "ungated", "align"),
               (ABLATIONS["ungated_full"], "ungated_full", ""),
               ("Full ungated: rigid flow, Ego+align (ablation)", "ungated_full", "align"),
               (ABLATIONS["moving"], "moving", ""),
               (ABLATIONS["stage2_iter"], "stage2_iter", "align"),
               ("Full's rigid flow, Ego+align, region chosen 3 times at evaluation (lever)",
                "stage3_iter", "align"),
               (ABLATIONS["align_iter"], "align_iter", ""),
               ("Full, region chosen 3 times in stage 3: rigid flow, Ego+align (lever)",
                "align_iter", "align"),
               (ABLATIONS["stage2_relative"], "stage2_relative", "align"),
               ("Full's rigid flow, Ego+align, R ranked by distance / depth (lever)",
                "stage3_relative", "align"),
               (ABLATIONS["flow_backward"], "flow_backward", ""),
               ("Full, backward flow trained in stage 3: rigid flow, Ego+align (lever)",
                "flow_backward", "align"),
               (ABLATIONS["census"], "census", ""),
               (f"Ego+align, ungated stage 2, PWC-Disp started at random ({_S9})", "s9_ungated",
                "align"),
               (ABLATIONS["s9_moving"], "s9_moving", "")])
    t2 = pick([("Zero prediction", "zero", ""), ("OpenCV SGBM", "opencv", ""),
               ("Stereo-only", "stereo_only", ""), ("Ego-motion (stage 2)", "stage2", ""),
               ("Full (stage 3)", "stage3", ""),
               ("Full (stage 3), float32 weights", "stage3_fp32", ""),
               (f"Stereo-only {_VAR}", "stereo_only_variational", ""),
               (f"Ego-motion (stage 2) {_VAR}", "stage2_variational", ""),
               (f"Full (stage 3) {_VAR}", "stage3_variational", ""),
               (ABLATIONS["ungated"], "ungated", ""), (ABLATIONS["ungated_full"], "ungated_full", ""),
               (ABLATIONS["moving"], "moving", ""), (ABLATIONS["align_iter"], "align_iter", ""),
               (ABLATIONS["flow_backward"], "flow_backward", ""),
               (ABLATIONS["census"], "census", ""),
               *((ABLATIONS[n], n, "") for n in ("s9_stereo_only", "s9_stage2", "s9_stage3",
                                                 "s9_ungated", "s9_ungated_full", "s9_moving"))])
    t5 = pick([("Ego+align (stage 2 + alignment)", "stage2", ""), ("Full (stage 3)", "stage3", ""),
               (f"Ego+align (stage 2 + alignment) {_VAR}", "stage2_variational", ""),
               (f"Full (stage 3) {_VAR}", "stage3_variational", ""),
               (ABLATIONS["ungated_full"], "ungated_full", ""), (ABLATIONS["moving"], "moving", ""),
               (ABLATIONS["stage2_iter"], "stage2_iter", ""),
               (ABLATIONS["stage3_iter"], "stage3_iter", ""),
               (ABLATIONS["align_iter"], "align_iter", ""),
               (ABLATIONS["stage2_relative"], "stage2_relative", ""),
               (ABLATIONS["stage3_relative"], "stage3_relative", ""),
               (ABLATIONS["flow_backward"], "flow_backward", ""),
               (ABLATIONS["census"], "census", ""),
               (ABLATIONS["s9_stage3"], "s9_stage3", ""),
               (ABLATIONS["s9_moving"], "s9_moving", "")])
    odo_rows = {}
    for label, (name, row) in {"Ego-motion (stage 2, MotionNet)": ("stage2", "ego"),
                               "Ego+align (stage 2, aligned)": ("stage2", "align"),
                               "Full (stage 3, MotionNet)": ("stage3", "ego"),
                               "Full (stage 3, aligned)": ("stage3", "align"),
                               f"Ego+align (stage 2, aligned) {_VAR}": ("stage2_variational",
                                                                        "align"),
                               f"Full (stage 3, aligned) {_VAR}": ("stage3_variational",
                                                                   "align")}.items():
        prefix = f"{ODO_ROWS[name][0]} ({'Ego-motion' if row == 'ego' else 'Ego+align'})"
        if prefix in odo:
            odo_rows[label] = odo[prefix]
    for label, table_labels in ODO_ABLATIONS.values():
        for row, table_label in table_labels.items():
            if f"{label} ({row})" in odo:
                odo_rows[table_label] = odo[f"{label} ({row})"]
    parts = ["# Tables (generated by experiments/results.py)", "",
             f"Test set `{TEST}` (200 pairs, seed 201) and odometry `{ODO}` sequences "
             f"{', '.join(SEQUENCES)} (seeds 209, 210), 416x128.", "",
             evaluate.format_table1(t1), evaluate.format_table2(t2),
             evaluate.format_table3(odo_rows, SEQUENCES),
             evaluate.format_table4(odo_rows, SEQUENCES),
             evaluate.format_table5(t5), "## Time per frame (udf evaluate, whole predictor)", ""]
    for label, res in results.items():
        parts.append(f"- {label}: {1e3 * res['time.per_frame_s']:.1f} ms")
    parts += ["", "## Region R", ""]
    for label, res in results.items():
        v = res.get("rigid_align.region.moving_fraction")
        if v is not None:
            parts.append(f"- {label}: {100 * v:.2f}% of the moving pixels fall into R")
    for name, label in ABLATIONS.items():
        extra = ROOT / OUT / f"kitti_{name}.json"
        v = json.loads(extra.read_text()).get("rigid_align.region.moving_fraction") \
            if extra.exists() else None
        if v is not None:
            parts.append(f"- {label}: {100 * v:.2f}% of the moving pixels fall into R")
    parts += ["", "## Commands", ""] + [f"- {k}: `{v}`" for k, v in commands.items()]
    (ROOT / OUT / "tables.md").write_text("\n".join(parts) + "\n")
    print(f"wrote {OUT / 'tables.md'}")


if __name__ == "__main__":
    main()
