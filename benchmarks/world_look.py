"""How a rendered world looks beside real KITTI: flat, gradient, detail, saturation, motion.

Per world (the defaults, :data:`udf_lib.data.synthetic.STREET_WORLD`, or any ``--world`` text)
and seed, ``udf render kitti2015 --count N`` at 416 x 128 into ``OUT/NAME_SEED``, then the
figures of :func:`udf_lib.data.look.look_statistics` over its left and right images of both
frames, and the mean flow magnitude over the valid pixels of ``flow_occ`` (the zero-flow
EPE-all). Printed as a table beside real KITTI's figures and the world's targets (flat <= 15 %,
grad 0.044-0.063, grad at 208 x 64 >= 0.050 and at 104 x 32 >= 0.060, detail 0.030-0.040, sat
45-65, mean flow >= 14 px); a figure outside its target is marked ``*``.

    python benchmarks/world_look.py                        # defaults and street, seeds 901, 902
    python benchmarks/world_look.py --seeds 903 --pairs 40
    python benchmarks/world_look.py --world mine='saturation=0.7;street_furniture=0.05'
    python benchmarks/world_look.py --folder data_samples/kitti2015   # a folder as it is
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from udf_lib.data import kitti  # noqa: E402
from udf_lib.data.look import REAL_KITTI, look_statistics  # noqa: E402
from udf_lib.data.synthetic import STREET_WORLD_TEXT  # noqa: E402
from udf_lib.machine import cpu_description  # noqa: E402

#: figure -> (low, high) of the target; None: no bound
TARGETS = {"flat": (None, 0.15), "grad": (0.044, 0.063), "grad208": (0.050, None),
           "grad104": (0.060, None), "detail": (0.030, 0.040), "sat": (45.0, 65.0),
           "flow": (14.0, None)}
WORLDS = {"default": "", "street": STREET_WORLD_TEXT}


def folder_figures(folder: Path) -> dict[str, float]:
    """The look figures of a kitti2015-layout ``folder`` and its mean flow (px, at its size)."""
    images = [kitti.read_image(p) for p in sorted((folder / "image_2").glob("*.png"))
              + sorted((folder / "image_3").glob("*.png"))]
    if not images:
        raise SystemExit(f"{folder}: no images in image_2/ or image_3/")
    figures = look_statistics(images)
    magnitudes = []
    for path in sorted((folder / "flow_occ").glob("*_10.png")):
        flow, valid = kitti.read_flow_png(path)
        magnitudes.append(np.linalg.norm(flow, axis=-1)[valid > 0])
    figures["flow"] = float(np.concatenate(magnitudes).mean()) if magnitudes else float("nan")
    return figures


def render(out: Path, overrides: str, seed: int, pairs: int) -> Path:
    """``udf render kitti2015`` of one world into ``out`` (kept if it is there)."""
    if not (out / ".udf.json").is_file():
        cmd = [sys.executable, "-m", "udf_lib.cli", "render", "kitti2015", str(out), "--count",
               str(pairs), "--seed", str(seed), "--no-progress", "--overwrite"]
        subprocess.run(cmd + (["--world", overrides] if overrides else []), check=True)
    return out


def cell(name: str, value: float) -> str:
    lo, hi = TARGETS.get(name, (None, None))
    text = f"{100 * value:.1f} %" if name == "flat" else (
        f"{value:.1f}" if name in ("sat", "flow") else f"{value:.4f}")
    missed = (lo is not None and value < lo) or (hi is not None and value > hi)
    return text + (" *" if missed else "")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="901,902", help="comma-separated seeds (default 901,902)")
    p.add_argument("--pairs", type=int, default=20, help="pairs per world and seed (default 20)")
    p.add_argument("--world", action="append", default=[], metavar="NAME=OVERRIDES",
                   help="a world of its own (repeatable); default: default and street")
    p.add_argument("--folder", action="append", default=[], type=Path,
                   help="also a kitti2015-layout folder as it is (repeatable)")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "world_look")
    args = p.parse_args()
    worlds = dict(w.split("=", 1) for w in args.world) if args.world else dict(WORLDS)
    columns = ("flat", "grad", "grad208", "grad104", "detail", "sat", "flow")
    d = cpu_description()
    print(f"CPU: {d['model']}; {args.pairs} pairs per row, 416x128\n")
    print("| world | seed | " + " | ".join(columns) + " |")
    print("|---" * (len(columns) + 2) + "|")
    print("| real KITTI (nine frames) | | " + " | ".join(
        cell(c, REAL_KITTI[c]) if c in REAL_KITTI else "17 (KITTI 2015)" for c in columns) + " |")
    rows = [(str(f), "", f) for f in args.folder]
    rows += [(name, str(seed), render(args.out / f"{name}_{seed}", text, int(seed), args.pairs))
             for name, text in worlds.items() for seed in args.seeds.split(",") if seed]
    for name, seed, folder in rows:
        figures = folder_figures(folder)
        print(f"| {name} | {seed} | " + " | ".join(cell(c, figures[c]) for c in columns) + " |")


if __name__ == "__main__":
    main()
