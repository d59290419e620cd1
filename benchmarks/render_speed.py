"""Rendering speed of the synthetic world (issue 3): stereo pairs per second on one core.

A *pair* is what :func:`udf_lib.data.synthetic.render_sample` returns: left and right images of
frames t and t + 1 with every ground truth (depth, disparities, flow, both validity masks of
each, object map, pose). Frames are spread over the drive (no caching between calls). The
target is at least 4 pairs/s at 416x128 on one core. Rates are printed by wall clock and by
the process's CPU time; on a shared machine the CPU-time rate is the single-core figure.

Usage: ``python benchmarks/render_speed.py [--pairs N] [--seed S]``
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402

from udf_lib.data.synthetic import make_world, render_sample, render_stereo  # noqa: E402


def _rates(fn, frames: list[int]) -> tuple[float, float]:
    """Calls per second of ``fn(frame)``: by wall clock and by this process's CPU time (the
    latter is what one core delivers even when other jobs share the machine)."""
    wall, cpu = time.perf_counter(), time.process_time()
    for f in frames:
        fn(f)
    return len(frames) / (time.perf_counter() - wall), len(frames) / (time.process_time() - cpu)


def measure(size: tuple[int, int], pairs: int, seed: int) -> dict[str, tuple[float, float]]:
    """``{"pairs": (wall, cpu), "frames": (wall, cpu)}`` rates at ``size``."""
    world = make_world(seed=seed)
    step = max((world.n_frames - 9) // pairs, 1)
    frames = list(range(7, world.n_frames - 2, step))[:pairs]
    render_sample(world, 3, size)                       # warm-up
    return {"pairs": _rates(lambda f: render_sample(world, f, size), frames),
            "frames": _rates(lambda f: render_stereo(world, f, size), frames)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=30, help="pairs per size (default 30)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"threads: torch {torch.get_num_threads()}, "
          f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    print(f"load average (1, 5, 15 min): {os.getloadavg()}")
    for size in ((416, 128), (832, 256)):
        r = measure(size, args.pairs, args.seed)
        print(f"{size[0]}x{size[1]}: {r['pairs'][0]:6.2f} pairs/s wall, {r['pairs'][1]:6.2f} "
              f"pairs/s CPU time (render_sample, all ground truth);  {r['frames'][0]:6.2f} / "
              f"{r['frames'][1]:6.2f} stereo frames/s (render_stereo, images only)")


if __name__ == "__main__":
    main()
