"""The paper's five tables as Markdown, our rows first, then the paper's own KITTI numbers
(:data:`PAPER_TABLE1` ... :data:`PAPER_TABLE5`) as reference rows."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from .predictors import MAIN_ROW, ROW_LABELS

__all__ = ["PAPER_TABLE1", "PAPER_TABLE2", "PAPER_TABLE3", "PAPER_TABLE4", "PAPER_TABLE5",
           "rows_from_results", "format_table1", "format_table2", "format_table3",
           "format_table4", "format_table5"]


#: Table 1 of the paper (optical flow EPE; Fl-all a fraction). Noc / Occ / All are the paper's
#: KITTI 2012 training columns (Occ = occluded pixels only), Move / Static / All its KITTI 2015
#: training columns, Fl-all the KITTI 2015 test set.
PAPER_TABLE1: Mapping[str, Mapping[str, float]] = {
    "Ours (PWC-only)": {"flow.epe_noc": 1.15, "flow.epe_occ": 11.2, "flow.epe_all_2012": 2.68,
                        "flow.epe_move": 5.92, "flow.epe_static": 7.68, "flow.epe_all": 7.88},
    "Ours (Ego-motion)": {"flow.epe_noc": 2.27, "flow.epe_occ": 6.67, "flow.epe_all_2012": 2.86,
                          "flow.epe_move": 35.9, "flow.epe_static": 4.53, "flow.epe_all": 11.9},
    "Ours (Ego+align)": {"flow.epe_noc": 1.46, "flow.epe_occ": 4.88, "flow.epe_all_2012": 1.93,
                         "flow.epe_move": 36.5, "flow.epe_static": 2.99, "flow.epe_all": 10.69},
    "Ours (Full)": {"flow.epe_noc": 1.04, "flow.epe_occ": 5.18, "flow.epe_all_2012": 1.64,
                    "flow.epe_move": 5.30, "flow.epe_static": 5.39, "flow.epe_all": 5.58,
                    "flow.fl_all": 0.1800},
}
#: Table 2 of the paper (depth on KITTI 2015 training, D1-all a fraction).
PAPER_TABLE2: Mapping[str, Mapping[str, float]] = {
    "Godard et al. 2017 (stereo)": {
        "depth.abs_rel": 0.068, "depth.sq_rel": 0.835, "depth.rmse": 4.392,
        "depth.rmse_log": 0.146, "disp.d1_all": 0.09194, "depth.a1": 0.942, "depth.a2": 0.978,
        "depth.a3": 0.989},
    "Ours (Stereo-only)": {
        "depth.abs_rel": 0.060, "depth.sq_rel": 0.833, "depth.rmse": 4.187,
        "depth.rmse_log": 0.135, "disp.d1_all": 0.07073, "depth.a1": 0.955, "depth.a2": 0.981,
        "depth.a3": 0.990},
    "Ours (Ego-motion)": {
        "depth.abs_rel": 0.052, "depth.sq_rel": 0.593, "depth.rmse": 3.488,
        "depth.rmse_log": 0.121, "disp.d1_all": 0.06431, "depth.a1": 0.964, "depth.a2": 0.985,
        "depth.a3": 0.992},
    "Ours (Full)": {
        "depth.abs_rel": 0.049, "depth.sq_rel": 0.515, "depth.rmse": 3.404,
        "depth.rmse_log": 0.121, "disp.d1_all": 0.05943, "depth.a1": 0.965, "depth.a2": 0.984,
        "depth.a3": 0.992},
}
#: Table 3 of the paper (ATE in metres on 5-frame snippets), by sequence.
PAPER_TABLE3: Mapping[str, Mapping[str, Mapping[str, float]]] = {
    "ORB-SLAM (full)": {"09": {"odometry.ate_mean": 0.014, "odometry.ate_std": 0.008},
                        "10": {"odometry.ate_mean": 0.012, "odometry.ate_std": 0.011}},
    "Ours (Ego-motion)": {"09": {"odometry.ate_mean": 0.023, "odometry.ate_std": 0.010},
                          "10": {"odometry.ate_mean": 0.022, "odometry.ate_std": 0.016}},
    "Ours (Ego+align)": {"09": {"odometry.ate_mean": 0.013, "odometry.ate_std": 0.006},
                         "10": {"odometry.ate_mean": 0.015, "odometry.ate_std": 0.010}},
    "Ours (Full)": {"09": {"odometry.ate_mean": 0.012, "odometry.ate_std": 0.006},
                    "10": {"odometry.ate_mean": 0.013, "odometry.ate_std": 0.008}},
}
#: Table 4 of the paper (t_err in %, r_err in degrees per 100 m), by sequence.
PAPER_TABLE4: Mapping[str, Mapping[str, Mapping[str, float]]] = {
    "ORB-SLAM (full)": {"09": {"odometry.t_err": 15.30, "odometry.r_err": 0.26},
                        "10": {"odometry.t_err": 3.68, "odometry.r_err": 0.48}},
    "Ours (Ego-motion)": {"09": {"odometry.t_err": 13.98, "odometry.r_err": 5.36},
                          "10": {"odometry.t_err": 19.67, "odometry.r_err": 9.13}},
    "Ours (Ego+align)": {"09": {"odometry.t_err": 8.15, "odometry.r_err": 3.02},
                         "10": {"odometry.t_err": 9.54, "odometry.r_err": 4.80}},
    "Ours (Full)": {"09": {"odometry.t_err": 5.21, "odometry.r_err": 1.80},
                    "10": {"odometry.t_err": 5.20, "odometry.r_err": 2.18}},
}
#: Table 5 of the paper (motion segmentation on KITTI 2015 training).
PAPER_TABLE5: Mapping[str, Mapping[str, float]] = {
    "Yang et al. 2018 (EPC)": {"mask.pixel_acc": 0.89, "mask.mean_acc": 0.75,
                               "mask.mean_iou": 0.52, "mask.fw_iou": 0.87},
    "Ours (Full)": {"mask.pixel_acc": 0.90, "mask.mean_acc": 0.82, "mask.mean_iou": 0.56,
                    "mask.fw_iou": 0.88},
}

#: The label suffix of the paper's reference rows.
PAPER_LABEL = "paper, KITTI"


def rows_from_results(results: Mapping[str, float], label: str) -> dict[str, dict[str, float]]:
    """Split prefixed results into table rows: ``{label: main row, "label (Ego-motion)": the
    rigid_ego row, "label (Ego+align)": the rigid_align row}``, keys without the prefix."""
    rows: dict[str, dict[str, float]] = {}
    for key, value in results.items():
        head, _, rest = key.partition(".")
        row, metric = (head, rest) if head in ROW_LABELS and head else (MAIN_ROW, key)
        name = f"{label} ({ROW_LABELS[row]})" if row else label
        rows.setdefault(name, {})[metric] = value
    return rows


def _cell(values: Mapping[str, float], key: str, kind: str) -> str:
    v = values.get(key)
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "--"
    if kind == "percent":
        return f"{100.0 * v:.2f}%"
    return f"{v:.3f}" if kind == "3" else f"{v:.2f}"


def _table(title: str, columns: Sequence[tuple[str, str, str]],
           ours: Mapping[str, Mapping[str, float]], paper: Mapping[str, Mapping[str, float]],
           note: str) -> str:
    """A Markdown table: ``columns`` = (header, key, format) with format ``"2"``, ``"3"`` or
    ``"percent"``; our rows first (without those that have none of the table's numbers, such
    as the rigid rows of a table of depth), then the paper's, labelled ``(paper, KITTI)``."""
    lines = [f"**{title}**", "", "| Method | " + " | ".join(c[0] for c in columns) + " |",
             "|---|" + "---:|" * len(columns)]
    shown = [(label, values) for label, values in ours.items()
             if any(_cell(values, key, kind) != "--" for _, key, kind in columns)]
    for label, values in shown + [(f"{k} ({PAPER_LABEL})", v) for k, v in paper.items()]:
        lines.append(f"| {label} | " + " | ".join(_cell(values, key, kind)
                                                  for _, key, kind in columns) + " |")
    return "\n".join(lines + ["", note, ""])


def format_table1(ours: Mapping[str, Mapping[str, float]],
                  kitti2012: Mapping[str, Mapping[str, float]] | None = None) -> str:
    """Table 1 (optical flow) as Markdown: EPE Noc, Occ (occluded pixels only), All (2012),
    then EPE on moving / static pixels, All (2015), and Fl-all (the paper's KITTI 2012 and
    KITTI 2015 groups of columns). ``ours``: ``{label: results}`` (e.g. from
    :func:`rows_from_results`).

    Without ``kitti2012``, both groups of columns come from ``ours`` (one data set). With
    ``kitti2012`` (``{label: results}`` of :func:`~udf_lib.evaluate.scoring.evaluate_kitti2012`),
    Noc / Occ / All come from it, as in the paper, and Move / Static / All / Fl-all from ``ours``
    (a kitti2015 set; ``{}`` for a table of the KITTI 2012 columns alone); a label in only one
    of the two gets ``--`` in the other's columns."""
    columns = [("Noc", "flow.epe_noc", "2"), ("Occ", "flow.epe_occ", "2"),
               ("All (2012)", "flow.epe_all_2012", "2"), ("Move", "flow.epe_move", "2"),
               ("Static", "flow.epe_static", "2"), ("All (2015)", "flow.epe_all", "2"),
               ("Fl-all", "flow.fl_all", "percent")]
    if kitti2012 is None:
        # The paper's first "All" is its KITTI 2012 column; ours are both the same data set's.
        mine = {k: {**v, "flow.epe_all_2012": v.get("flow.epe_all", math.nan)}
                for k, v in ours.items()}
        note = ("Ours: one data set (Noc/Occ/All (2012) and Move/Static/All (2015) on the same "
                "images). "
                "Paper: Noc/Occ/All on KITTI 2012 train, Move/Static/All on KITTI 2015 train, "
                "Fl-all on the KITTI 2015 test set. Occ = occluded pixels only.")
    else:
        shared = ("flow.epe_noc", "flow.epe_occ")
        mine = {}
        for label in list(ours) + [k for k in kitti2012 if k not in ours]:
            row = {k: v for k, v in ours.get(label, {}).items() if k not in shared}
            row.update({k: v for k, v in kitti2012.get(label, {}).items() if k in shared})
            row["flow.epe_all_2012"] = kitti2012.get(label, {}).get("flow.epe_all", math.nan)
            mine[label] = row
        ours_note = ("Ours: Noc/Occ/All on a kitti2012-layout set, Move/Static/All and Fl-all "
                     "on a kitti2015-layout set." if ours else
                     "Ours: Noc/Occ/All on a kitti2012-layout set.")
        note = (f"{ours_note} Paper: Noc/Occ/All on KITTI 2012 train, Move/Static/All on KITTI "
                "2015 train, Fl-all on the KITTI 2015 test set. Occ = occluded pixels only.")
    return _table("Table 1: optical flow (EPE in px; Fl-all: outliers > 3 px and > 5%)", columns,
                  mine, PAPER_TABLE1, note)


def format_table2(ours: Mapping[str, Mapping[str, float]]) -> str:
    """Table 2 (depth and disparity) as Markdown: Abs Rel, Sq Rel, RMSE, RMSE log, D1-all,
    δ < 1.25, δ < 1.25², δ < 1.25³."""
    columns = [("Abs Rel", "depth.abs_rel", "3"), ("Sq Rel", "depth.sq_rel", "3"),
               ("RMSE", "depth.rmse", "3"), ("RMSE log", "depth.rmse_log", "3"),
               ("D1-all", "disp.d1_all", "percent"), ("δ < 1.25", "depth.a1", "3"),
               ("δ < 1.25²", "depth.a2", "3"), ("δ < 1.25³", "depth.a3", "3")]
    return _table("Table 2: depth (capped to [1e-3, 80] m) and disparity", columns, ours,
                  PAPER_TABLE2, "Paper: KITTI 2015 training set (200 images).")


def _by_sequence(rows: Mapping[str, Mapping[str, Mapping[str, float]]], sequences: Sequence[str]
                 ) -> dict[str, dict[str, float]]:
    """``{label: {seq: {key: v}}}`` -> ``{label: {"seq/key": v}}``."""
    return {label: {f"{s}/{k}": v for s in sequences for k, v in per_seq.get(s, {}).items()}
            for label, per_seq in rows.items()}


def format_table3(ours: Mapping[str, Mapping[str, Mapping[str, float]]],
                  sequences: Sequence[str] = ("09", "10")) -> str:
    """Table 3 (ATE on 5-frame snippets, ``mean ± std`` metres) as Markdown; ``ours``:
    ``{label: {sequence: results}}``."""
    def cell(values: Mapping[str, float], s: str) -> str:
        m, sd = values.get(f"{s}/odometry.ate_mean"), values.get(f"{s}/odometry.ate_std")
        if m is None or sd is None or math.isnan(m):
            return "--"
        return f"{m:.3f} ± {sd:.3f}"
    lines = ["**Table 3: absolute trajectory error on 5-frame snippets (m)**", "",
             "| Method | " + " | ".join(f"Sequence {s}" for s in sequences) + " |",
             "|---|" + "---:|" * len(sequences)]
    mine = _by_sequence(ours, sequences)
    paper = {f"{k} ({PAPER_LABEL})": v for k, v in _by_sequence(PAPER_TABLE3, sequences).items()}
    for label, values in list(mine.items()) + list(paper.items()):
        lines.append(f"| {label} | " + " | ".join(cell(values, s) for s in sequences) + " |")
    return "\n".join(lines + ["", "Paper: KITTI odometry sequences 09 and 10.", ""])


def format_table4(ours: Mapping[str, Mapping[str, Mapping[str, float]]],
                  sequences: Sequence[str] = ("09", "10")) -> str:
    """Table 4 (KITTI odometry t_err %, r_err °/100 m per sequence) as Markdown."""
    columns = [(f"Seq {s} {name}", f"{s}/odometry.{key}", "2") for s in sequences
               for name, key in (("t_err (%)", "t_err"), ("r_err (°/100 m)", "r_err"))]
    return _table("Table 4: KITTI odometry errors over 100-800 m segments", columns,
                  _by_sequence(ours, sequences), _by_sequence(PAPER_TABLE4, sequences),
                  "Paper: KITTI odometry sequences 09 and 10.")


def format_table5(ours: Mapping[str, Mapping[str, float]]) -> str:
    """Table 5 (motion segmentation) as Markdown: Pixel Acc., Mean Acc., Mean IoU, f.w. IoU."""
    columns = [("Pixel Acc.", "mask.pixel_acc", "2"), ("Mean Acc.", "mask.mean_acc", "2"),
               ("Mean IoU", "mask.mean_iou", "2"), ("f.w. IoU", "mask.fw_iou", "2")]
    return _table("Table 5: motion segmentation", columns, ours, PAPER_TABLE5,
                  "Paper: KITTI 2015 training set (200 images), GT = obj_map > 0.")
