"""The summary table at the top of RESULTS.md, from the JSON files of ``experiments/results.py``
and, with ``--real FOLDER``, the shipped models on real frames (``benchmarks/real_frames.py``).

    python experiments/headline.py                        # after python experiments/results.py
    python experiments/headline.py --real REAL_FRAMES_DIR # also the real-frame columns

Rows: the Full model (stage 3; its odometry and mask with the aligned pose), the same with its
outputs refined by the variational energy (``udf evaluate --variational``, an option beyond the
paper), PWC-only (stage 1) and OpenCV (DIS medium + SGBM), each from
``runs/results/kitti_NAME.json`` (the held-out test set) and, for the Full model,
``odometry_SS_stage3.json`` (``odometry_SS_stage3_variational.json``). A missing file leaves its cells
"–". With ``--real``, ``benchmarks/real_frames.py`` runs on the four shipped checkpoints, each also
refined (``--variational``; ``runs/results/real_frames.json``; numbers only: the frames stay outside the project) and the
table gains three columns: the census error of the flow and of the stereo reconstruction, and
the mean flow length when frame 1 is given twice (nothing moved: 0 is right). A second table
says whether stage 3 costs the real frames anything: the Full model's flow census against
PWC-only's and its stereo census against the stage-2 model's.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))
from claims import load_result  # noqa: E402
RESULTS = ROOT / "runs" / "results"
CKPT = ROOT / "data_samples" / "checkpoints"
#: the shipped checkpoints that the real-frame columns measure, by their label there
REAL_CHECKPOINTS = ("stage1", "stage2", "stage3", "stereo_only")
SEQUENCES = ("09", "10")


def _load(name: str) -> dict | None:
    """``RESULTS/NAME.json`` (None where missing), as ``experiments/claims.py`` reads it."""
    return load_result(RESULTS, name)


def _cell(d: dict | None, key: str, fmt: str, scale: float = 1.0) -> str:
    if d is None or d.get(key) is None:
        return "–"
    return format(scale * d[key], fmt)


def real_frames(folder: Path) -> dict:
    """``benchmarks/real_frames.py``'s means per method on ``folder`` for the shipped
    checkpoints, written to ``runs/results/real_frames.json``: ``{"flow": {method: row},
    "stereo": {method: row}}``."""
    spec = importlib.util.spec_from_file_location("real_frames",
                                                  ROOT / "benchmarks" / "real_frames.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    results = bench.measure(folder, [CKPT / f"{n}.pt" for n in REAL_CHECKPOINTS],
                            variational=True)
    means = {kind: bench.mean_rows(results[kind]) if results[kind] else {}
             for kind in ("flow", "stereo")}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "real_frames.json").write_text(json.dumps(means, indent=1) + "\n")
    return means


def headline(real: dict | None) -> str:
    """The markdown summary table (module docstring)."""
    full, pwc, cv = _load("kitti_stage3"), _load("kitti_stage1"), _load("kitti_opencv")
    refined = _load("kitti_stage3_variational")
    odo = {s: _load(f"odometry_{s}_stage3") for s in SEQUENCES}
    odo_refined = {s: _load(f"odometry_{s}_stage3_variational") for s in SEQUENCES}
    cols = ["flow EPE-noc / EPE-all (px)", "Fl-all", "D1-all", "Abs Rel",
            "ATE seq 09 / 10 (m)", "mask mean IoU"]
    if real is not None:
        cols += ["real frames: flow / stereo census", "real frame twice: mean flow length (px)"]
    lines = ["| | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    #: kind -> (label, evaluation, real-frame flow method, real-frame stereo method)
    rows = {"full": ("udf Full (stage 3; aligned pose)", full, "udf stage3", "udf stage3"),
            "refined": ("udf Full + variational refinement (option)", refined,
                        "udf stage3 + variational", "udf stage3 + variational"),
            "pwc": ("udf PWC-only (stage 1)", pwc, "udf stage1", None),
            "opencv": ("OpenCV DIS medium + SGBM", cv, "OpenCV DIS medium", "OpenCV SGBM")}
    for kind, (label, d, flow_name, stereo_name) in rows.items():
        trajectory = {"full": odo, "refined": odo_refined}.get(kind)
        cells = [f"{_cell(d, 'flow.epe_noc', '.2f')} / {_cell(d, 'flow.epe_all', '.2f')}",
                 _cell(d, "flow.fl_all", ".2f", 100) + " %",
                 _cell(d, "disp.d1_all", ".2f", 100) + " %" if kind != "pwc" else "–",
                 _cell(d, "depth.abs_rel", ".3f") if kind != "pwc" else "–",
                 " / ".join(_cell(trajectory[s], "rigid_align.odometry.ate_mean", ".3f")
                            for s in SEQUENCES) if trajectory else "–",
                 _cell(d, "mask.mean_iou", ".2f") if trajectory else "–"]
        if real is not None:
            flow_row = real["flow"].get(flow_name)
            stereo_row = real["stereo"].get(stereo_name) if stereo_name else None
            cells += [f"{_cell(flow_row, 'census', '.4f')} / {_cell(stereo_row, 'census', '.4f')}",
                      _cell(flow_row, "same_twice_px", ".2f")]
        lines.append(f"| {label} | " + " | ".join(c.replace("– %", "–") for c in cells) + " |")
    return "\n".join(lines)


def stage3_costs(real: dict) -> str:
    """Does stage 3 cost the real frames anything? The Full model against the model it
    starts from: flow census against PWC-only's, stereo census against stage 2's; where the
    refined models were measured, the same for them ("..., both refined")."""
    flow, stereo = real["flow"], real["stereo"]
    rows = [("flow census", flow, "udf stage1", "PWC-only"),
            ("frame twice: mean flow length (px)", flow, "udf stage1", "PWC-only"),
            ("stereo census", stereo, "udf stage2", "Ego-motion (stage 2)")]
    lines = ["| real frames | Full (stage 3) | its start | start | stage 3 costs |",
             "|---|---:|---:|---|---|"]
    for suffix in ("", " + variational"):        # the plain models, then the refined ones
        for what, table, start, start_label in rows:
            key = "same_twice_px" if "twice" in what else "census"
            full, start = "udf stage3" + suffix, start + suffix
            if full not in table or start not in table:
                continue
            a, b = table[full][key], table[start][key]
            label = f"{what}{', both refined' if suffix else ''}"
            lines.append(f"| {label} | {a:.4f} | {b:.4f} | {start_label} | "
                         f"{'yes' if a > b else 'no'} ({a - b:+.4f}) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--real", type=Path, default=None, metavar="FOLDER",
                   help="real frames as benchmarks/real_frames.py reads them (numbers only)")
    args = p.parse_args(argv)
    if args.real is not None and not args.real.is_dir():
        raise SystemExit(f"{args.real}: no such folder")
    real = real_frames(args.real) if args.real is not None else None
    print(headline(real))
    if real is not None:
        print()
        print(stage3_costs(real))
    return 0


if __name__ == "__main__":
    sys.exit(main())
