"""``udf adapt`` measured honestly: against ground truth, on rendered worlds that look unlike the
training world.

Adapting on the frames one then scores is test-time training, and a photometric score on those
frames is circular. So, per world of :data:`WORLDS` (``udf render --world`` overrides: grey
cameras, other textures, saturation, light and speed), at 416 x 128:

* **held-out pairs** (``udf render kitti2015``, their own seed) are scored unadapted (the
  shipped Full model), by OpenCV (DIS medium + SGBM), and
* **after adapting on a video of the world** -- another drive of it (``udf render raw``, another
  seed), written as a left and a right video file and given to ``udf adapt`` -- and
* **after adapting on each pair alone** (test-time training of that pair, from the shipped
  model, then scored).

Printed: per world and method flow EPE-all, Fl-all, D1-all; how many pairs each adaptation made
worse (flow EPE or D1-all above the unadapted); the **same frame twice** (frame 1 given as both
frames: mean |flow| before and after adapting on it). With ``--real FOLDER`` (real frames, never
shipped: numbers only) also the photometric errors before and after adapting (as
``benchmarks/real_frames.py`` measures them), on frames not used for adapting where the folder
has three consecutive frames ``PREFIX_0, _1, _2``. With ``--kitti FOLDER`` (a KITTI 2015
layout with ground truth: real KITTI 2015 training pairs, or any rendered set) its first
``--pairs`` pairs are scored as a world without a video.

    python benchmarks/adapt.py                              # every world, 60 s per pair
    python benchmarks/adapt.py --worlds grey_fast --pairs 4 --seconds 30
    python benchmarks/adapt.py --no-video                   # every world, without the videos
    python benchmarks/adapt.py --real REAL_FRAMES_DIR       # also the real-frame rows
    python benchmarks/adapt.py --worlds "" --real DIR       # the real-frame rows alone
    python benchmarks/adapt.py --worlds "" --kitti KITTI2015/training --pairs 20
                                # scored against ground truth on a KITTI 2015 layout folder
    python benchmarks/adapt.py --set options.census_weight=1 --set options.stereo_census_weight=1
                                                            # adapting with census terms
    python benchmarks/adapt.py --variational                # every row's outputs refined by
                                                            # udf_lib.variational
    python benchmarks/adapt.py --table-only                 # re-print from OUT/results.json
    python benchmarks/adapt.py --timing                     # seconds per step, three sizes
    python benchmarks/adapt.py --checkpoint runs/street/full/stage3/best.pt --out runs/adapt_street
                                                            # adapting another model (default:
                                                            # the shipped Full model)
    python benchmarks/adapt.py --own-size 832x256 --steps 50 --own-steps 17
                                # adapting at 416x128 or at 832x256, scored at 832x256

Results accumulate in ``OUT/results.json`` (a world or the real rows measured again replace
their entry).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("GOMP_SPINCOUNT", "10000")   # as the udf command sets it

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from udf_lib.adapt import AdaptConfig, adapt_networks, adapted_config  # noqa: E402
from udf_lib.checkpoints import load_checkpoint, networks_from_checkpoint  # noqa: E402
from udf_lib.evaluate import evaluate_kitti, make_predictor, networks_predictor  # noqa: E402
from udf_lib.evaluate.predictors import Predictor  # noqa: E402
from udf_lib.machine import cpu_description  # noqa: E402
from udf_lib.predict import FramePair, pair_batch  # noqa: E402
from udf_lib.variational import refine_flow  # noqa: E402

SHIPPED = ROOT / "data_samples" / "checkpoints" / "stage3.pt"
SIZE = (416, 128)
#: ``name -> (udf render --world overrides, held-out seed, video seed)``.
WORLDS = {
    # grey cameras, fast driving, flat textures, busy traffic
    "grey_fast": ("saturation=0;cruise_speed=1.6,2.8;texture_contrast=0.8;lead_cars=1,3;"
                  "traffic_spacing=25", 311, 312),
    # oversaturated colours, a high sun, over-exposed, soft textures, a bright sky
    "vivid_noon": ("saturation=1.8;sun_elevation=55,85;exposure=1.9,2.6;texture_contrast=1.0;"
                   "ambient=0.3,0.6", 321, 322),
    # a low sun and a dim sky, contrasty textures, slow driving
    "dim_contrasty": ("sun_elevation=8,20;ambient=0.06,0.18;exposure=0.9,1.4;"
                      "texture_contrast=1.9;cruise_speed=0.5,1.3;traffic_spacing=70", 301, 302),
}
VIDEO_FRAMES = 60
KEYS = ("flow.epe_all", "flow.fl_all", "disp.d1_all")


def udf(*args: str) -> str:
    """Run ``udf ARGS`` and return its output (raises on failure)."""
    cmd = [sys.executable, "-m", "udf_lib.cli", *args]
    print("+ udf " + " ".join(args), flush=True)
    return subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, text=True).stdout


def write_video(frames: list[Path], path: Path) -> None:
    """The frames as a lossless-enough MJPG video (quality 95) at 10 frames per second."""
    first = cv2.imread(str(frames[0]))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0,
                             (first.shape[1], first.shape[0]))
    writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)
    for f in frames:
        writer.write(cv2.imread(str(f)))
    writer.release()


def render_pairs(out: Path, name: str, size: tuple[int, int] = SIZE) -> Path:
    """The world's held-out pairs (kitti2015 layout, ground truth included) at ``size``."""
    overrides, held_out, _ = WORLDS[name]
    text = f"{size[0]}x{size[1]}"
    pairs = out / name / ("kitti2015" if tuple(size) == SIZE else f"kitti2015_{text}")
    if not (pairs / "pose").is_dir():
        udf("render", "kitti2015", str(pairs), "--seed", str(held_out), "--count",
            str(ARGS.pairs), "--size", text, "--world", overrides, "--no-progress")
    return pairs


def render(out: Path, name: str) -> tuple[Path, Path]:
    """The world's held-out pairs (kitti2015 layout) and its video folder (left.avi,
    right.avi, calib_cam_to_cam.txt)."""
    overrides, _, video_seed = WORLDS[name]
    pairs, video = render_pairs(out, name), out / name / "video"
    size = f"{SIZE[0]}x{SIZE[1]}"
    if not (video / "right.avi").is_file():
        raw = out / name / "raw"
        udf("render", "raw", str(raw), "--seed", str(video_seed), "--count", str(VIDEO_FRAMES),
            "--size", size, "--world", overrides, "--no-progress")
        drive = next(raw.glob("*/*_drive_*_sync"))
        video.mkdir(parents=True, exist_ok=True)
        for side, folder in (("left", "image_02"), ("right", "image_03")):
            write_video(sorted((drive / folder / "data").glob("*.png")), video / f"{side}.avi")
        (video / "calib_cam_to_cam.txt").write_bytes(
            (drive.parent / "calib_cam_to_cam.txt").read_bytes())
    return pairs, video


class Adapting(Predictor):
    """Test-time training: each pair adapts a fresh copy of the checkpoint, then is predicted."""

    def __init__(self, ckpt: dict, cfg: AdaptConfig, size: tuple[int, int] | None = None) -> None:
        nets, config = networks_from_checkpoint(ckpt)
        base = networks_predictor(nets, ckpt["trained"], config)
        self.ckpt, self.cfg, self.outputs = ckpt, cfg, base.outputs
        self.size = tuple(size) if size is not None else base.size      # the networks' (W, H)
        self.name, self.records = "adapted on the pair", []

    def predict(self, batch):
        nets, config = networks_from_checkpoint(self.ckpt)
        config = adapted_config(config, ARGS.set).set("data.size", list(self.size))
        pair = {k: batch[k] for k in ("L1", "R1", "L2", "R2", "K", "baseline")}
        record = adapt_networks(nets, config, [pair], self.ckpt["trained"], self.cfg,
                                progress=False)
        self.records.append({"steps": record.steps, "seconds": record.seconds,
                             "kept": record.kept})
        return _predictor(nets, self.ckpt["trained"], config).predict(batch)


def score(predictor, pairs: Path, size: tuple[int, int] | None = SIZE) -> dict:
    """Mean and per-pair EPE-all, Fl-all, D1-all of ``predictor`` on the held-out pairs, its
    input resized to ``size`` (None: the pairs' own), scored at the pairs' own size."""
    rows: list[dict] = []
    means = evaluate_kitti(predictor, pairs, "kitti2015", size, progress=False, per_image=rows)
    return {"mean": {k: means[k] for k in KEYS},
            "pairs": [{k: r[k] for k in KEYS} for r in rows]}


def _twice_flow(nets, batch) -> torch.Tensor:
    """The finest ``F12`` of ``batch`` (refined where ``--variational``)."""
    flow = nets.flow(batch["L1"], batch["L2"])[0]
    return refine_flow(batch["L1"], batch["L2"], flow) if ARGS.variational else flow


def same_frame_twice(ckpt: dict, image: Path, cfg: AdaptConfig) -> tuple[float, float]:
    """Mean |flow| (px at 416 x 128) of ``image`` given as both frames, before and after
    adapting on that pair (refined where ``--variational``)."""
    nets, config = networks_from_checkpoint(ckpt)
    original = cv2.imread(str(image)).shape[1::-1]
    batch = pair_batch(FramePair("x", image, image), None, config.data.size, original)
    with torch.no_grad():
        before = float(_twice_flow(nets, batch).norm(dim=1).mean())
    adapt_networks(nets, adapted_config(config, ARGS.set), [batch], ckpt["trained"], cfg,
                   progress=False)
    with torch.no_grad():
        after = float(_twice_flow(nets, batch).norm(dim=1).mean())
    return before, after


def world_rows(out: Path, name: str, ckpt: dict, cfg: AdaptConfig) -> dict:
    """A world's rows: its held-out pairs (:func:`pair_rows`) and, unless ``--no-video``, the
    adaptation on its video."""
    pairs, _ = render(out, name)
    return pair_rows(pairs, ckpt, cfg, None if ARGS.no_video else video_row(out, name))


def pair_rows(pairs: Path, ckpt: dict, cfg: AdaptConfig, video: dict | None = None) -> dict:
    """Unadapted, OpenCV, adapted on each pair (and ``video``, a :func:`video_row`, where given)
    on the kitti2015-layout folder ``pairs``, and the same frame twice on its first frame."""
    result = {"unadapted": score(_predictor(*_nets(ckpt)), pairs),
              "OpenCV": score(make_predictor("opencv"), pairs)}
    if video is not None:
        result["adapted on the video"] = video
    per_pair = Adapting(ckpt, cfg)
    result["adapted on each pair"] = score(per_pair, pairs)
    result["adapted on each pair"]["adapt"] = per_pair.records
    first = sorted((pairs / "image_2").glob("*_10.png"))[0]
    result["same frame twice"] = same_frame_twice(ckpt, first, cfg)
    return result


def first_pairs(folder: Path, n: int, out: Path) -> Path:
    """``folder`` (a KITTI 2015 layout with ground truth, e.g. KITTI 2015's ``training/``) as it
    is when it has at most ``n`` pairs, else its first ``n`` pairs linked into ``out``: every
    file of every sub-folder whose name starts with a chosen pair's id."""
    ids = sorted(f.name[:-len("_10.png")] for f in (folder / "image_2").glob("*_10.png"))
    if not ids:
        raise SystemExit(f"{folder}: no image_2/*_10.png (--kitti wants a KITTI 2015 layout "
                         f"folder with ground truth)")
    if len(ids) <= n:
        return folder
    chosen = set(ids[:n])
    for sub in (d for d in folder.iterdir() if d.is_dir()):
        (out / sub.name).mkdir(parents=True, exist_ok=True)
        for f in sub.iterdir():
            link = out / sub.name / f.name
            if f.name.split("_")[0].split(".")[0] in chosen and not link.exists():
                link.symlink_to(f.resolve())
    return out


def own_size_rows(out: Path, name: str, ckpt: dict, cfg: AdaptConfig, own_cfg: AdaptConfig,
                  size: tuple[int, int]) -> dict:
    """``--own-size``: the world's held-out pairs rendered at ``size`` (their ground truth at
    that size), predicted and adapted with the networks at 416 x 128 (input resized down, the
    predictions up) and at ``size`` itself (``udf adapt --size``), all scored at ``size``."""
    pairs = render_pairs(out, name, size)
    nets, trained, config = _nets(ckpt)
    at_size = _predictor(nets, trained, config.set("data.size", list(size)))
    rows = {"OpenCV": score(make_predictor("opencv"), pairs, None),
            "unadapted, networks at 416x128": score(_predictor(*_nets(ckpt)), pairs),
            f"unadapted, networks at {size[0]}x{size[1]}": score(at_size, pairs, size)}
    for label, adapting, at in (("416x128", Adapting(ckpt, cfg), SIZE),
                                (f"{size[0]}x{size[1]}", Adapting(ckpt, own_cfg, size), size)):
        rows[f"adapted on each pair, networks at {label}"] = score(adapting, pairs, at)
        rows[f"adapted on each pair, networks at {label}"]["adapt"] = adapting.records
    return rows


def format_own_size(results: dict) -> str:
    """The ``--own-size`` table: per world and method the means, and the pairs made worse than
    the unadapted networks at 416 x 128."""
    lines = ["| world | method | flow EPE-all | Fl-all | D1-all | steps, seconds per pair "
             "(mean) | pairs worse than unadapted at 416x128 (EPE / D1) |",
             "|---|---|---|---|---|---|---|"]
    for name, world in results["worlds"].items():
        base = world["unadapted, networks at 416x128"]["pairs"]
        for method, row in world.items():
            m, rec = row["mean"], row.get("adapt")
            e = sum(r["flow.epe_all"] > b["flow.epe_all"] + 1e-9
                    for r, b in zip(row["pairs"], base))
            d = sum(r["disp.d1_all"] > b["disp.d1_all"] + 1e-9 for r, b in zip(row["pairs"], base))
            steps = (f"{np.mean([r['steps'] for r in rec]):.0f}, "
                     f"{np.mean([r['seconds'] for r in rec]):.0f} s" if rec else "–")
            lines.append(f"| {name} | {method} | {m['flow.epe_all']:.2f} | "
                         f"{100 * m['flow.fl_all']:.1f} % | {100 * m['disp.d1_all']:.1f} % | "
                         f"{steps} | {e} / {d} of {len(base)} |")
    return "\n".join(lines)


def video_row(out: Path, name: str) -> dict:
    """``udf adapt`` on the world's video, the adapted checkpoint scored on the held-out pairs."""
    pairs, video = render(out, name)
    adapted = out / name / "video_adapted"
    budget = ["--steps", str(ARGS.video_steps)] if ARGS.video_steps else \
        ["--seconds", str(ARGS.video_seconds)]
    start = time.perf_counter()
    print(udf("adapt", str(video / "left.avi"), "--right", str(video / "right.avi"), "--calib",
              str(video / "calib_cam_to_cam.txt"), *budget, *_settings(), "--out", str(adapted),
              "--overwrite", "--no-progress"), end="")
    video_s = time.perf_counter() - start
    video_ckpt = load_checkpoint(adapted / "adapt" / "checkpoint.pt")
    row = score(_predictor(*_nets(video_ckpt)), pairs)
    row["adapt"] = {**video_ckpt["adapted"], "wall_s": video_s}
    return row


def _settings() -> list[str]:
    """``--checkpoint`` and ``--set KEY=VALUE`` of every setting of this run, for ``udf adapt``."""
    return ["--checkpoint", str(ARGS.checkpoint)] + [a for text in ARGS.set
                                                     for a in ("--set", text)]


def _predictor(nets, trained, config):
    """The predictor every row scores with (``--variational``: its outputs refined by
    :mod:`udf_lib.variational`, as ``udf predict --variational``)."""
    return networks_predictor(nets, trained, config, variational=ARGS.variational)


def _nets(ckpt: dict):
    nets, config = networks_from_checkpoint(ckpt)
    return nets, ckpt["trained"], config


#: Real-frame cases: ``(label, udf adapt inputs, the files scored)``. ``seq_a`` has three
#: consecutive frames, so its flow is adapted on one pair and scored on the next; the others
#: are adapted on the pair they are scored on (test-time training: circular, said so).
REAL_CASES = (
    ("flow, held out: adapted on seq_a_0->1, scored on seq_a_1->2",
     ["seq_a_0.png", "seq_a_1.png"], ["seq_a_1.png", "seq_a_2.png"]),
    ("flow, pair_c, adapted on itself", ["pair_c_0.png", "pair_c_1.png"],
     ["pair_c_0.png", "pair_c_1.png"]),
    ("flow, pair_d, adapted on itself", ["pair_d_0.png", "pair_d_1.png"],
     ["pair_d_0.png", "pair_d_1.png"]),
    ("stereo, stereo_b, adapted on itself",
     ["stereo_b_left.png", "--right", "stereo_b_right.png", "--fx", "721.5377", "--baseline",
      "0.5327"], ["stereo_b_left.png", "stereo_b_right.png"]),
)


def real_rows(folder: Path, ckpt: dict, cfg: AdaptConfig, out: Path) -> dict:
    """Photometric errors on real frames before and after adapting, as
    ``benchmarks/real_frames.py`` measures them (:data:`REAL_CASES`), and the same frame twice."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import real_frames

    rows = {}
    budget = ["--steps", str(ARGS.steps)] if ARGS.steps else ["--seconds", str(ARGS.seconds)]
    for i, (label, inputs, scored) in enumerate(REAL_CASES):
        target = out / "real" / f"case{i}"
        args = [a if a.startswith("-") or a[0].isdigit() else str(folder / a) for a in inputs]
        udf("adapt", *args, *budget, *_settings(), "--out", str(target), "--overwrite",
            "--no-progress")
        scratch = out / "real" / f"scored{i}"
        scratch.mkdir(parents=True, exist_ok=True)
        for name in scored:
            link = scratch / name
            if not link.exists():
                link.symlink_to((folder / name).resolve())
        measured = real_frames.measure(scratch, [ARGS.checkpoint,
                                                 target / "adapt" / "checkpoint.pt"],
                                       variational=ARGS.variational)
        kind = "flow" if label.startswith("flow") else "stereo"
        rows[label] = real_frames.mean_rows(measured[kind])
    twice = {name: same_frame_twice(ckpt, folder / name, cfg)
             for name in ("seq_a_0.png", "pair_c_0.png", "stereo_b_left.png")}
    return {"cases": rows, "same frame twice": twice}


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


def format_table(results: dict) -> str:
    cpu = results["cpu"]
    lines = [f"CPU: {cpu['model']} ({cpu['torch_capability']}, bf16 units {cpu['native_bf16']});"
             f" torch threads {results['threads']}; per pair {results['budget']}", "",
             "| world | method | flow EPE-all | Fl-all | D1-all | pairs worse (EPE / D1) |",
             "|---|---|---|---|---|---|"]
    for name, world in results["worlds"].items():
        base = world["unadapted"]["pairs"]
        for method in ("unadapted", "OpenCV", "adapted on the video", "adapted on each pair"):
            if method not in world:             # --no-video
                continue
            row = world[method]
            m = row["mean"]
            worse = ""
            if method.startswith("adapted"):
                e = sum(r["flow.epe_all"] > b["flow.epe_all"] + 1e-9
                        for r, b in zip(row["pairs"], base))
                d = sum(r["disp.d1_all"] > b["disp.d1_all"] + 1e-9
                        for r, b in zip(row["pairs"], base))
                worse = f"{e} / {d} of {len(base)}"
            lines.append(f"| {name} | {method} | {m['flow.epe_all']:.2f} | "
                         f"{100 * m['flow.fl_all']:.1f} % | {100 * m['disp.d1_all']:.1f} % | "
                         f"{worse} |")
    lines += ["", "| world | per pair: steps, seconds (mean) | video: pairs, steps, seconds | "
              "kept (flow, disp) of the pairs | same frame twice: mean abs flow before -> after |",
              "|---|---|---|---|---|"]
    for name, world in results["worlds"].items():
        records = world["adapted on each pair"]["adapt"]
        video = world.get("adapted on the video", {}).get("adapt")
        kept = [f"{r['kept'].get('flow', '-')}/{r['kept'].get('disp', '-')}" for r in records]
        before, after = world["same frame twice"]
        videos = (f"{video['pairs']}, {video['steps']}, {video['seconds']:.0f} s" if video
                  else "not run")
        lines.append(f"| {name} | {np.mean([r['steps'] for r in records]):.0f}, "
                     f"{np.mean([r['seconds'] for r in records]):.1f} s | {videos} | "
                     f"{' '.join(kept)} | {before:.2f} -> {after:.2f} px |")
    if "real" in results:
        lines += ["", format_real(results["real"])]
    return "\n".join(lines)


def format_real(real: dict) -> str:
    """The real-frame rows: census (and DSSIM) of every method, before and after adapting."""
    lines = ["| real frames | method | census | DSSIM |", "|---|---|---|---|"]
    for label, methods in real["cases"].items():
        for name, row in methods.items():
            lines.append(f"| {label} | {name} | {row['census']:.4f} | {row['dssim']:.4f} |")
    lines += ["", "| real frame given twice | mean abs flow before | after |", "|---|---|---|"]
    for name, (before, after) in real["same frame twice"].items():
        lines.append(f"| {name} | {before:.2f} px | {after:.2f} px |")
    return "\n".join(lines)


#: ``--timing``: network sizes whose step time is measured (416 x 128 the shipped models',
#: 832 x 256 the paper's, 1240 x 376 about a KITTI image's own).
TIMING_SIZES = ((416, 128), (832, 256), (1240, 376))


def timing(ckpt: dict, steps: int = 6) -> list[dict]:
    """Seconds per adaptation step of each kind of input at each of :data:`TIMING_SIZES` (one
    warm-up step, then ``steps``; no guard), on a shipped rendered pair resized."""
    k15 = ROOT / "data_samples" / "kitti2015"
    pair = FramePair("t", k15 / "image_2" / "000000_10.png", k15 / "image_2" / "000000_11.png",
                     k15 / "image_3" / "000000_10.png", k15 / "image_3" / "000000_11.png")
    from udf_lib.predict import camera_for

    camera = camera_for((416, 128), k15 / "calib_cam_to_cam" / "000000.txt")
    rows = []
    for size in TIMING_SIZES:
        full = pair_batch(pair, camera, size, (416, 128))
        for keys in (("L1", "L2"), ("L1", "R1"), ("L1", "R1", "L2", "R2", "K", "baseline")):
            batch = {k: full[k] for k in keys}
            nets, config = networks_from_checkpoint(ckpt)
            adapt_networks(nets, config, [batch], ckpt["trained"],
                           AdaptConfig(seconds=None, steps=1, guard_every=1000), progress=False)
            start = time.perf_counter()
            record = adapt_networks(nets, config, [batch], ckpt["trained"],
                                    AdaptConfig(seconds=None, steps=steps, guard_every=1000),
                                    progress=False)
            rows.append({"size": f"{size[0]}x{size[1]}", "objective": record.objective,
                         "s_per_step": (time.perf_counter() - start) / steps})
            print(rows[-1], flush=True)
    return rows


def main() -> None:
    global ARGS
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "adapt")
    p.add_argument("--worlds", default=",".join(WORLDS))
    p.add_argument("--pairs", type=int, default=8, help="held-out pairs per world")
    p.add_argument("--seconds", type=float, default=60.0, help="adaptation budget per pair")
    p.add_argument("--steps", type=int, default=None, help="steps per pair instead of seconds")
    p.add_argument("--video-seconds", type=float, default=240.0)
    p.add_argument("--video-steps", type=int, default=None)
    p.add_argument("--lr", type=float, default=AdaptConfig().lr)
    p.add_argument("--real", type=Path, default=None, help="a folder of real frames")
    p.add_argument("--kitti", type=Path, action="append", default=[], metavar="FOLDER",
                   help="also score a KITTI 2015 layout folder with ground truth (e.g. real "
                        "KITTI 2015 training pairs; its first --pairs pairs): unadapted, "
                        "OpenCV and adapted on each pair, as a world without a video; "
                        "repeatable")
    p.add_argument("--checkpoint", type=Path, default=SHIPPED,
                   help="the model that is scored unadapted and adapted (default: the shipped "
                        "Full model)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="udf adapt --set for every adaptation (e.g. options.census_weight=1); "
                        "results go to OUT/results_SETTINGS.json")
    p.add_argument("--variational", action="store_true",
                   help="score every model with its outputs refined by udf_lib.variational "
                        "(udf predict --variational; on real frames: beside the plain ones); "
                        "results go to OUT/results_variational.json")
    p.add_argument("--table-only", action="store_true")
    p.add_argument("--no-video", action="store_true",
                   help="skip the adaptation on each world's video (its row is left out)")
    p.add_argument("--video-only", action="store_true",
                   help="measure the video rows again (the other rows kept from results.json)")
    p.add_argument("--timing", action="store_true",
                   help="only the seconds per step of each input kind at three sizes")
    p.add_argument("--own-size", default=None, metavar="WxH",
                   help="only this: the held-out pairs rendered at WxH, adapted with the "
                        "networks at 416x128 and at WxH, scored at WxH (OUT/own_size_WxH.json)")
    p.add_argument("--own-steps", type=int, default=None,
                   help="--own-size: steps per pair with the networks at WxH (default --steps)")
    ARGS = p.parse_args()
    stem = "_".join(ARGS.set + (["variational"] if ARGS.variational else []))
    path = ARGS.out / ("results.json" if not stem else f"results_{stem.replace('/', '-')}.json")
    if ARGS.timing:
        rows = timing(load_checkpoint(ARGS.checkpoint))
        cpu = cpu_description()
        print(f"CPU: {cpu['model']} ({cpu['torch_capability']}); torch threads "
              f"{torch.get_num_threads()}")
        print("| network size | terms | s per step | steps in 60 s |\n|---|---|---|---|")
        for r in rows:
            print(f"| {r['size']} | {r['objective']} | {r['s_per_step']:.2f} | "
                  f"{int(60 // r['s_per_step'])} |")
        return
    if ARGS.own_size:
        own_size_main()
        return
    if ARGS.table_only:
        print(format_table(json.loads(path.read_text())))
        return
    ARGS.out.mkdir(parents=True, exist_ok=True)
    cfg = AdaptConfig(seconds=None if ARGS.steps else ARGS.seconds, steps=ARGS.steps, lr=ARGS.lr)
    ckpt = load_checkpoint(ARGS.checkpoint)
    results = json.loads(path.read_text()) if path.is_file() else {"worlds": {}}
    results.update(cpu=cpu_description(), threads=torch.get_num_threads(),
                   budget=f"{ARGS.steps} steps" if ARGS.steps else f"{ARGS.seconds:g} s")
    for name in [w for w in ARGS.worlds.split(",") if w]:     # --worlds "": real frames only
        if ARGS.video_only and name in results["worlds"]:
            results["worlds"][name]["adapted on the video"] = video_row(ARGS.out, name)
        else:
            results["worlds"][name] = world_rows(ARGS.out, name, ckpt, cfg)
        path.write_text(json.dumps(_plain(results), indent=1))
        print(format_table(results), flush=True)
    for folder in ARGS.kitti:
        name = f"folder {folder.resolve().name}"
        pairs = first_pairs(folder, ARGS.pairs, ARGS.out / "folders" / folder.resolve().name)
        results["worlds"][name] = pair_rows(pairs, ckpt, cfg)
        path.write_text(json.dumps(_plain(results), indent=1))
        print(format_table(results), flush=True)
    if ARGS.real is not None:
        results["real"] = real_rows(ARGS.real, ckpt, cfg, ARGS.out)
        path.write_text(json.dumps(_plain(results), indent=1))
        print(json.dumps(_plain(results["real"]), indent=1))
    print(format_table(results))


def own_size_main() -> None:
    """``--own-size WxH``: :func:`own_size_rows` per world of ``--worlds``, accumulated in
    ``OUT/own_size_WxH.json`` (``--table-only`` re-prints it)."""
    try:
        w, h = (int(v) for v in ARGS.own_size.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--own-size: expected WxH, e.g. 832x256, got {ARGS.own_size!r}")
    if w % 8 or h % 8:
        raise SystemExit(f"--own-size {w}x{h}: the networks need multiples of 8")
    path = ARGS.out / f"own_size_{w}x{h}.json"
    if ARGS.table_only:
        print(format_own_size(json.loads(path.read_text())))
        return
    ARGS.out.mkdir(parents=True, exist_ok=True)
    own_steps = ARGS.own_steps or ARGS.steps
    cfg = AdaptConfig(seconds=None if ARGS.steps else ARGS.seconds, steps=ARGS.steps, lr=ARGS.lr)
    own_cfg = AdaptConfig(seconds=None if own_steps else ARGS.seconds, steps=own_steps,
                          lr=ARGS.lr)
    ckpt = load_checkpoint(ARGS.checkpoint)
    results = json.loads(path.read_text()) if path.is_file() else {"worlds": {}}
    results.update(cpu=cpu_description(), threads=torch.get_num_threads(),
                   budget=f"{ARGS.steps} steps at 416x128, {own_steps} at {w}x{h}"
                   if ARGS.steps else f"{ARGS.seconds:g} s")
    for name in [n for n in ARGS.worlds.split(",") if n]:
        results["worlds"][name] = own_size_rows(ARGS.out, name, ckpt, cfg, own_cfg, (w, h))
        path.write_text(json.dumps(_plain(results), indent=1))
        print(format_own_size(results), flush=True)
    cpu = results["cpu"]
    print(f"CPU: {cpu['model']} ({cpu['torch_capability']}); torch threads "
          f"{results['threads']}; per pair {results['budget']}")


if __name__ == "__main__":
    main()
