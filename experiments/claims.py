"""The paper's six claims, checked one by one against the numbers of ``runs/results/``.

    python experiments/claims.py            # after experiments/results.py (and ablations.sh)
    python experiments/claims.py --json runs/results/claims.json
    python experiments/claims.py --full seed1  # another run as the Full model (kitti_seed1.json,
                                               # odometry_SS_seed1.json): how a claim's verdict
                                               # moves from run to run (ablations.sh item 12)

Each claim is a comparison of rows that ``experiments/results.py`` (and, where it has run,
``experiments/ablations.sh``) wrote: the script prints the numbers it compares, the criterion,
and whether the claim holds here. Nothing is typed in by hand: RESULTS.md's verdicts are this output's.

The criteria, in the paper's words and as tested here (per-image means over the test pairs):

1. "the rigid flow ... is significantly better than PWC-only in occluded and static regions":
   the Ego+align rigid flow's EPE on static and on occluded pixels below PWC-only's, for the
   stage-2 model and for the Full model (reported separately; also for the paper's ungated
   stage 2 where its ablation has run).
2. the rigid alignment improves the rigid flow on static pixels and the odometry: Ego+align below
   Ego-motion in static EPE, and in the 5-frame ATE and t_err / r_err of both sequences.
3. "the Full model's optical flow is better than PWC-only": EPE-all and Fl-all below PWC-only's;
   where the ablation ran, also below PWC-only trained as many more steps with its own loss.
4. depth improves from Stereo-only to Ego-motion to Full: D1-all and Abs Rel fall at each step.
5. "only 1.4 % of the moving object pixels fall into R": at most twice that (2.8 %), with the
   Full model's depth, pose and flow (``experiments/region_r.py``).
6. the motion mask segments moving objects (paper: mean IoU 0.56, EPC 0.52): the Full model's
   mean IoU at least EPC's 0.52 and at least 0.05 above a mask that calls everything static
   (the zero prediction's mask).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

RESULTS = Path("runs/results")
#: the paper's region-R figure and the tolerance of claim 5
PAPER_REGION_R = 0.014
#: claim 6: EPC's mean IoU in the paper's Table 5, and the margin over the all-static mask
EPC_MEAN_IOU = 0.52
IOU_MARGIN = 0.05


def load_result(folder: Path, name: str) -> dict[str, Any] | None:
    """``folder/NAME.json`` as a dict, None where it is missing.

    Raises:
        SystemExit: the file is not valid JSON (the message names it).
    """
    path = folder / f"{name}.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise SystemExit(f"{path}: not valid JSON ({e})") from None


def _need(folder: Path, name: str) -> dict[str, Any]:
    data = load_result(folder, name)
    if data is None:
        raise SystemExit(f"{folder / (name + '.json')}: missing; run python experiments/results.py")
    return data


def check(folder: Path = RESULTS, full_run: str = "stage3") -> list[dict[str, Any]]:
    """One dict per claim: ``claim``, ``rows`` (label -> value strings), ``criterion``,
    ``holds`` (True, False, or None where a needed run is missing).

    ``full_run`` names the results of the Full model (``kitti_NAME.json``,
    ``odometry_SS_NAME.json``, ``region_r_NAME.json``): ``stage3``, the shipped one, or another
    run of the same recipe."""
    k = {n: _need(folder, f"kitti_{n}") for n in ("zero", "stage1", "stereo_only", "stage2")}
    k["stage3"] = _need(folder, f"kitti_{full_run}")
    # the paper's ungated stage 2 (experiments/ablations.sh), where it has run: claims 1 and 2
    # are checked for it too
    ungated = load_result(folder, "kitti_ungated")
    names = {"stage2": "stage-2 model",
             "stage3": "Full model" if full_run == "stage3" else f"Full model, run {full_run}",
             "ungated": "the paper's ungated stage-2 model, ablation",
             "ungated_full": "the paper's ungated stages 2 and 3, ablation",
             "stage2_iter": "stage-2 model, region chosen 3 times (lever)",
             "stage3_iter": "Full model, region chosen 3 times at evaluation (lever)",
             "align_iter": "Full model trained with the region chosen 3 times (lever)",
             "stage2_relative": "stage-2 model, R ranked by distance / depth (lever)",
             "stage3_relative": "Full model, R ranked by distance / depth (lever)",
             "flow_backward": "Full model, stage 3 also training the backward flow (lever)"}
    models: tuple[str, ...] = ("stage2", "stage3")
    for extra in list(names)[len(models):]:   # the ablations, where ablations.sh has run them
        data = load_result(folder, f"kitti_{extra}")
        if data is not None:
            k[extra] = data
            models += (extra,)
    odo = {(s, n): load_result(folder, f"odometry_{s}_{full_run if n == 'stage3' else n}")
           for s in ("09", "10") for n in models}
    out: list[dict[str, Any]] = []

    def claim(number: int, text: str, rows: dict[str, str], criterion: str,
              tests: list[bool] | None) -> None:
        out.append({"claim": number, "text": text, "rows": rows, "criterion": criterion,
                    "holds": None if tests is None else all(tests)})

    pwc = k["stage1"]
    for model in models:
        r = k[model]
        name = names[model]
        claim(1, f"rigid flow beats PWC-only on static and occluded pixels ({name})",
              {"PWC-only static / occluded EPE": f"{pwc['flow.epe_static']:.2f} / "
                                                 f"{pwc['flow.epe_occ']:.2f}",
               f"{name} Ego+align rigid flow": f"{r['rigid_align.flow.epe_static']:.2f} / "
                                               f"{r['rigid_align.flow.epe_occ']:.2f}"},
              "both below PWC-only's",
              [r["rigid_align.flow.epe_static"] < pwc["flow.epe_static"],
               r["rigid_align.flow.epe_occ"] < pwc["flow.epe_occ"]])
    for model in models:
        r = k[model]
        rows = {"static EPE Ego-motion / Ego+align": f"{r['rigid_ego.flow.epe_static']:.2f} / "
                                                    f"{r['rigid_align.flow.epe_static']:.2f}"}
        tests = [r["rigid_align.flow.epe_static"] < r["rigid_ego.flow.epe_static"]]
        for seq in ("09", "10"):
            o = odo[(seq, model)]
            if o is None:
                tests = None
                break
            for key, unit in (("ate_mean", "m"), ("t_err", "%"), ("r_err", "deg/100 m")):
                rows[f"seq {seq} {key} ({unit}) Ego-motion / Ego+align"] = (
                    f"{o[f'rigid_ego.odometry.{key}']:.3f} / "
                    f"{o[f'rigid_align.odometry.{key}']:.3f}")
                tests.append(o[f"rigid_align.odometry.{key}"] < o[f"rigid_ego.odometry.{key}"])
        claim(2, f"the rigid alignment improves the static rigid flow and the odometry "
                 f"({names[model]})", rows,
              "Ego+align below Ego-motion in every figure", tests)
    full = k["stage3"]
    rows = {"EPE-all / Fl-all, PWC-only": f"{pwc['flow.epe_all']:.2f} / "
                                          f"{100 * pwc['flow.fl_all']:.1f} %",
            "EPE-all / Fl-all, Full": f"{full['flow.epe_all']:.2f} / "
                                      f"{100 * full['flow.fl_all']:.1f} %"}
    tests = [full["flow.epe_all"] < pwc["flow.epe_all"],
             full["flow.fl_all"] < pwc["flow.fl_all"]]
    longer = load_result(folder, "kitti_pwc_longer")
    if longer is not None:
        rows["EPE-all / Fl-all, PWC-only trained as long (ablation)"] = (
            f"{longer['flow.epe_all']:.2f} / {100 * longer['flow.fl_all']:.1f} %")
        tests += [full["flow.epe_all"] < longer["flow.epe_all"],
                  full["flow.fl_all"] < longer["flow.fl_all"]]
    claim(3, "the Full model's optical flow beats PWC-only", rows,
          "EPE-all and Fl-all below PWC-only's" + (" and the ablation's" if longer else
                                                    " (the ablation has not run)"), tests)
    def depth_chain(variant: str, chain: list[tuple[str, dict[str, float]]],
                    extra: dict[str, str] | None = None) -> None:
        """Claim 4 along ``chain`` (Stereo-only -> Ego-motion -> Full): both figures fall."""
        rows = {f"{n} D1-all / Abs Rel": f"{100 * r['disp.d1_all']:.1f} % / "
                                         f"{r['depth.abs_rel']:.3f}" for n, r in chain}
        claim(4, "depth improves from Stereo-only to Ego-motion to Full" + variant,
              {**rows, **(extra or {})}, "D1-all and Abs Rel fall at each step",
              [b[1][key] < a[1][key] for a, b in zip(chain, chain[1:])
               for key in ("disp.d1_all", "depth.abs_rel")])

    steps = [("Stereo-only", k["stereo_only"]), ("Ego-motion", k["stage2"]), ("Full", full)]
    depth_chain("", steps, None if ungated is None else {
        "Ego-motion, ungated stage 2 (the paper's, ablation)":
            f"{100 * ungated['disp.d1_all']:.1f} % / {ungated['depth.abs_rel']:.3f}"})
    if "ungated" in k and "ungated_full" in k:   # the paper's schedule: no gate in any stage
        depth_chain(" (the paper's ungated stages 2 and 3, ablation)",
                    [steps[0], ("Ego-motion, ungated", k["ungated"]),
                     ("Full from the ungated stage 2, last step", k["ungated_full"])])
    if "align_iter" in k:   # the lever: stage 3 trained with the region chosen 3 times
        depth_chain(" (lever in stage 3)",
                    steps[:2] + [("Full, region chosen 3 times (lever)", k["align_iter"])])
    if "flow_backward" in k:   # the lever: stage 3 also trains the backward flow
        depth_chain(" (lever: stage 3 also training the backward flow)",
                    steps[:2] + [("Full, backward flow trained (lever)", k["flow_backward"])])
    region = load_result(folder, f"region_r_{full_run}")
    relative = load_result(folder, f"region_r_{full_run}_relative")
    if region is None:   # udf evaluate's own figure (experiments/region_r.py adds the true flow)
        share = full["rigid_align.region.moving_fraction"]
        claim(5, "few moving pixels fall into region R (paper: 1.4 %)",
              {"moving pixels in R, paper's rule (udf evaluate)": f"{100 * share:.2f} %"},
              f"at most {100 * 2 * PAPER_REGION_R:.1f} % with the paper's rule",
              [share <= 2 * PAPER_REGION_R])
    else:
        rows = {"moving share of the image": f"{100 * region['moving share of the image']:.1f} %",
                "moving pixels in R, paper's rule": f"{100 * region['predicted flow']:.2f} %"
                                                    f" (true flow: "
                                                    f"{100 * region['ground-truth flow']:.2f} %)"}
        tests = [region["predicted flow"] <= 2 * PAPER_REGION_R]
        if relative is not None:
            rows["moving pixels in R, ranked by distance / depth (lever)"] = (
                f"{100 * relative['predicted flow']:.2f} % (true flow: "
                f"{100 * relative['ground-truth flow']:.2f} %)")
        lever = load_result(folder, "region_r_align_iter")
        if lever is not None:
            rows["moving pixels in R, stage 3 trained and evaluated with the region chosen 3 "
                 "times (lever)"] = (f"{100 * lever['predicted flow']:.2f} % (true flow: "
                                     f"{100 * lever['ground-truth flow']:.2f} %)")
        claim(5, "few moving pixels fall into region R (paper: 1.4 %)", rows,
              f"at most {100 * 2 * PAPER_REGION_R:.1f} % with the paper's rule", tests)
        if relative is not None:
            claim(5, "few moving pixels fall into region R (lever: R ranked by distance / "
                     "depth)",
                  {"moving pixels in R, ranked by distance / depth":
                   f"{100 * relative['predicted flow']:.2f} %"},
                  f"at most {100 * 2 * PAPER_REGION_R:.1f} %",
                  [relative["predicted flow"] <= 2 * PAPER_REGION_R])
    trivial = k["zero"]["mask.mean_iou"]
    rows = {"mean IoU, all-static mask": f"{trivial:.3f}",
            "mean IoU, Ego+align (stage 2)": f"{k['stage2']['mask.mean_iou']:.3f}",
            "mean IoU, Full": f"{full['mask.mean_iou']:.3f}"}
    moving = load_result(folder, "kitti_moving")
    if moving is not None:
        rows["mean IoU, Full + moving-region term (lever)"] = f"{moving['mask.mean_iou']:.3f}"
    claim(6, "the motion mask segments the moving objects (paper: 0.56, EPC 0.52)", rows,
          f"Full's mean IoU >= {EPC_MEAN_IOU} and >= the all-static mask's + {IOU_MARGIN}",
          [full["mask.mean_iou"] >= EPC_MEAN_IOU,
           full["mask.mean_iou"] >= trivial + IOU_MARGIN])
    return out


def to_markdown(claims: list[dict[str, Any]]) -> str:
    verdict = {True: "holds", False: "does not hold", None: "not measured"}
    lines = []
    for c in claims:
        lines += [f"**Claim {c['claim']}: {c['text']}: {verdict[c['holds']]}** "
                  f"(criterion: {c['criterion']})", ""]
        lines += [f"- {label}: {value}" for label, value in c["rows"].items()]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=RESULTS, help="folder of results.py's JSON")
    p.add_argument("--json", type=Path, default=None, help="also write the claims here")
    p.add_argument("--full", default="stage3",
                   help="the Full model's results: stage3 (the shipped model, default) or NAME "
                        "of another run's kitti_NAME.json and odometry_SS_NAME.json")
    args = p.parse_args(argv)
    claims = check(args.results, args.full)
    print(to_markdown(claims))
    if args.json:
        args.json.write_text(json.dumps(claims, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
