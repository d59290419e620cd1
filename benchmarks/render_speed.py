"""Rendering speed of the synthetic world: stereo pairs per second on one core.

A *pair* is what :func:`udf_lib.data.synthetic.render_sample` returns: left and right images of
frames t and t + 1 with every ground truth (depth, disparities, flow, both validity masks of
each, object map, pose). Frames are spread over the drive. The target is at least 2 pairs/s at
416x128 on one core.

``--before REV`` also times the renderer of git revision ``REV`` (the single-file
``udf_lib/data/synthetic.py`` before the KITTI-like world; default ``d27606b``) in the same run,
frame by frame in alternation, so that the ratio holds on a shared machine. Each frame's time is
the best of ``--repeat`` runs, by this process's CPU time (what one core delivers when other jobs
share the machine).

``--world 'name=value;...'`` renders a world with those :class:`WorldConfig` overrides (as ``udf
render --world``; e.g. ``street_furniture=0.06``), for the current renderer only.

Usage: ``python benchmarks/render_speed.py [--pairs N] [--seed S] [--before REV] [--size WxH]
[--world OVERRIDES]``
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from udf_lib.data import synthetic  # noqa: E402
from udf_lib.machine import cpu_description  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def cpu_line() -> str:
    """The CPU model and its vector / bf16 features (``udf info``'s figures)."""
    d = cpu_description()
    return (f"CPU: {d['model']}; avx2 {d['avx2']}, avx512 {d['avx512']}, amx {d['amx']}, "
            f"bf16 units {d['native_bf16']}")


def old_renderer(rev: str):
    """The single-file renderer of git revision ``rev``, imported as a module."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:udf_lib/data/synthetic.py"],
                         capture_output=True, text=True, check=True).stdout
    path = Path(tempfile.mkdtemp()) / "synthetic_before.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("synthetic_before", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["synthetic_before"] = module
    spec.loader.exec_module(module)
    return module


def frames_of(module, world, pairs: int) -> list[int]:
    step = max((world.n_frames - 9) // pairs, 1)
    return list(range(7, world.n_frames - 2, step))[:pairs]


def best_time(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=12, help="pairs per renderer (default 12)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="runs per frame (best counts)")
    parser.add_argument("--size", default="416x128", help="WxH (default 416x128)")
    parser.add_argument("--before", nargs="?", const="d27606b", default=None,
                        help="also time the renderer of this git revision (default d27606b)")
    parser.add_argument("--world", default="",
                        help="WorldConfig overrides 'name=value;...' of the current renderer")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    import torch
    torch.set_num_threads(1)
    print(cpu_line())
    print(f"threads: 1; load average (1, 5, 15 min): {os.getloadavg()}")
    renderers = [("now", synthetic)]
    if args.before:
        renderers.insert(0, (f"before ({args.before})", old_renderer(args.before)))
    overrides = synthetic.world_overrides(args.world)
    worlds = {name: mod.make_world(seed=args.seed, **(overrides if mod is synthetic else {}))
              for name, mod in renderers}
    if overrides:
        print(f"world overrides of 'now': {overrides}")
    for name, mod in renderers:
        mod.render_sample(worlds[name], 3, size)                    # warm-up
    frames = {name: frames_of(mod, worlds[name], args.pairs) for name, mod in renderers}
    total = {name: 0.0 for name, _ in renderers}
    stereo = {name: 0.0 for name, _ in renderers}
    for i in range(args.pairs):                     # alternate: the same load for both
        for name, mod in renderers:
            f = frames[name][i]
            total[name] += best_time(lambda: mod.render_sample(worlds[name], f, size), args.repeat)
            stereo[name] += best_time(lambda: mod.render_stereo(worlds[name], f, size), 1)
    for name, _ in renderers:
        print(f"{name:>16s} {size[0]}x{size[1]}: {args.pairs / total[name]:6.2f} pairs/s "
              f"(render_sample, all ground truth), {args.pairs / stereo[name]:6.2f} stereo "
              f"frames/s (render_stereo, images only), CPU time of one core")
    if args.before:
        (a, _), (b, _) = renderers
        print(f"now / before: {total[a] / total[b]:.2f} of the pair rate")


if __name__ == "__main__":
    main()
