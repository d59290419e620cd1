"""Speed of the three networks and of the cost volume on this machine's CPU.

Prints, in one run:

* forward and forward+backward time per image pair of PWCFlow, PWCDisp and MotionNet, for the
  ``tutorial`` preset at 416 x 128 and the ``paper`` preset at 832 x 256, batch 1 and 4, in fp32,
  fp32 channels_last and bf16 autocast (best of a few repetitions);
* the achieved forward GFLOP/s (FLOPs counted with ``torch.utils.flop_counter``) divided by the
  GFLOP/s of a large plain 3x3 convolution measured in the same run (the machine's practical
  limit for that dtype and layout);
* the fast cost volume's forward and forward+backward speed-up over the shift-loop reference on
  the level-2 and level-3 feature maps of a 416 x 128 input (``--tiles``: for each tile size).

Usage: ``python benchmarks/networks.py [--reps N] [--paper-reps N] [--cost-volume-only [--tiles]]``. The machine is shared, so
compare numbers from one run only, and note the load (``uptime``).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import time
from typing import Callable

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from udf_lib.models import MotionNet, PWCDisp, PWCFlow, cost_volume, cost_volume_reference

MODES = ("fp32", "channels_last", "bf16")


def best_time(fn: Callable[[], object], reps: int) -> float:
    """Minimum wall time of ``fn`` over ``reps`` runs after one warm-up run (seconds)."""
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def autocast(mode: str) -> contextlib.AbstractContextManager:
    return torch.autocast("cpu", dtype=torch.bfloat16) if mode == "bf16" else contextlib.nullcontext()


def layout(x: torch.Tensor, mode: str) -> torch.Tensor:
    return x.contiguous(memory_format=torch.channels_last) if mode == "channels_last" else x


def forward_flops(fn: Callable[[], object]) -> int:
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        fn()
    return counter.get_total_flops()


def conv_peak(mode: str, reps: int) -> float:
    """GFLOP/s of a 3x3 conv 64 -> 64 on a (4, 64, 64, 208) input, forward only."""
    conv = nn.Conv2d(64, 64, 3, padding=1)
    x = layout(torch.randn(4, 64, 64, 208), mode)
    if mode == "channels_last":
        conv = conv.to(memory_format=torch.channels_last)

    def run() -> None:
        with torch.no_grad(), autocast(mode):
            conv(x)

    return forward_flops(run) / best_time(run, reps) / 1e9


def total(out: object) -> torch.Tensor:
    outs = out if isinstance(out, list) else [out]
    return sum(o.float().abs().mean() for o in outs)


def network_rows(reps: int, paper_reps: int, peaks: dict[str, float]) -> list[str]:
    rows = []
    for preset, (h, w), n_reps in (("tutorial", (128, 416), reps), ("paper", (256, 832), paper_reps)):
        for cls in (PWCFlow, PWCDisp, MotionNet):
            torch.manual_seed(0)
            net = cls(preset)
            for batch in (1, 4):
                a, b = torch.rand(batch, 3, h, w), torch.rand(batch, 3, h, w)
                flops = forward_flops(lambda: net(a[:1], b[:1]))
                for mode in MODES:
                    model = net.to(memory_format=torch.channels_last) if mode == "channels_last" \
                        else net.to(memory_format=torch.contiguous_format)
                    x1, x2 = layout(a, mode), layout(b, mode)

                    def fwd() -> None:
                        with torch.no_grad(), autocast(mode):
                            model(x1, x2)

                    def fwd_bwd() -> None:
                        model.zero_grad(set_to_none=True)
                        with autocast(mode):
                            loss = total(model(x1, x2))
                        loss.backward()

                    t_f = best_time(fwd, n_reps) / batch
                    t_fb = best_time(fwd_bwd, n_reps) / batch
                    frac = flops / t_f / 1e9 / peaks[mode]
                    rows.append(f"| {cls.__name__} | {preset} {w}x{h} | {batch} | {mode} | "
                                f"{t_f * 1e3:.1f} | {t_fb * 1e3:.1f} | {flops / 1e9:.2f} | "
                                f"{frac:.2f} |")
                    print(rows[-1], flush=True)
    return rows


#: (label, channels, h, w, radius_y): the level-2 / level-3 maps of a 416 x 128 input, batch 4
COST_VOLUME_CASES = [("level 2, tutorial (12 ch)", 12, 32, 104, 4),
                     ("level 2, paper (32 ch)", 32, 32, 104, 4),
                     ("level 3, tutorial (24 ch)", 24, 16, 52, 4),
                     ("level 3, paper (64 ch)", 64, 16, 52, 4),
                     ("level 2, 1-D, tutorial (12 ch)", 12, 32, 104, 0)]
#: tiles tried by ``--tiles`` (2-D search / 1-D search)
TILES_2D = [(4, 4), (8, 4), (4, 8), (2, 8), (8, 8)]
TILES_1D = [(1, 8), (1, 16), (1, 26), (2, 8)]


def _cost_volume_timer(c: int, h: int, w: int, ry: int, reps: int):
    """``time(fn, backward)``: best time of ``fn(f1, f2, 4, ry)``, with the backward of a fixed
    random upstream gradient when ``backward`` (a decoder's gradient is a full tensor)."""
    torch.manual_seed(0)
    f1 = torch.randn(4, c, h, w, requires_grad=True)
    f2 = torch.randn(4, c, h, w, requires_grad=True)
    grad = torch.randn(4, (2 * ry + 1) * 9, h, w)

    def time_it(fn: Callable, backward: bool) -> float:
        def run() -> None:
            if backward:
                fn(f1, f2, 4, ry).backward(grad)
            else:
                with torch.no_grad():
                    fn(f1, f2, 4, ry)
        return best_time(run, reps)
    return time_it


def cost_volume_rows(reps: int, rounds: int = 3) -> list[str]:
    """Forward and forward+backward of the production kernel against the loop: best of ``reps``
    (at least 20: a few milliseconds each) in each of ``rounds`` alternating rounds, so that a
    busy spell of the shared machine hits both."""
    reps = max(reps, 20)
    rows = []
    for label, c, h, w, ry in COST_VOLUME_CASES:
        time_it = _cost_volume_timer(c, h, w, ry, reps)
        best = {}
        for _ in range(rounds):
            for name, fn in (("reference", cost_volume_reference), ("production", cost_volume)):
                for backward in (False, True):
                    t = time_it(fn, backward)
                    best[name, backward] = min(best.get((name, backward), t), t)
        fwd = best["reference", False] / best["production", False]
        fb = best["reference", True] / best["production", True]
        rows.append(f"| {label} | {best['reference', False] * 1e3:.2f} | "
                    f"{best['production', False] * 1e3:.2f} ({fwd:.1f}x) | "
                    f"{best['reference', True] * 1e3:.2f} | "
                    f"{best['production', True] * 1e3:.2f} ({fb:.1f}x) |")
        print(rows[-1], flush=True)
    return rows


def _cost_volume_table(reps: int) -> None:
    print("\n| cost volume, batch 4 | loop fwd ms | production fwd ms (speed-up) | "
          "loop fwd+bwd ms | production fwd+bwd ms (speed-up) |")
    print("|---|---|---|---|---|")
    cost_volume_rows(reps)


def _tile_table(reps: int) -> None:
    """Forward+backward of the production kernel for each tile size (the choice of
    ``default_tile``), against the loop."""
    print("\n| cost volume, fwd+bwd, batch 4 | tile | loop ms | production ms (speed-up) |")
    print("|---|---|---|---|")
    for label, c, h, w, ry in COST_VOLUME_CASES:
        time_it = _cost_volume_timer(c, h, w, ry, max(reps, 20))
        ref = time_it(cost_volume_reference, True)
        for th, tw in TILES_2D if ry else TILES_1D:
            t = time_it(lambda a, b, rx, r, tile=(th, tw): cost_volume(a, b, rx, r, tile=tile), True)
            print(f"| {label} | {th}x{tw} | {ref * 1e3:.2f} | {t * 1e3:.2f} ({ref / t:.1f}x) |",
                  flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5, help="repetitions at 416 x 128")
    parser.add_argument("--paper-reps", type=int, default=1, help="repetitions at 832 x 256")
    parser.add_argument("--cost-volume-only", action="store_true", help="only the cost volumes")
    parser.add_argument("--tiles", action="store_true",
                        help="with --cost-volume-only: also time each tile size")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, load {os.getloadavg()}")
    if args.cost_volume_only:
        _cost_volume_table(args.reps)
        if args.tiles:
            _tile_table(args.reps)
        return
    peaks = {mode: conv_peak(mode, args.reps) for mode in MODES}
    print("plain 3x3 conv 64->64, 4x64x64x208, forward GFLOP/s: "
          + ", ".join(f"{m} {p:.0f}" for m, p in peaks.items()))
    _cost_volume_table(args.reps)
    print("\n| network | preset, input | batch | mode | fwd ms/pair | fwd+bwd ms/pair | "
          "GFLOP/pair | fwd GFLOP/s / conv GFLOP/s |")
    print("|---|---|---|---|---|---|---|---|")
    network_rows(args.reps, args.paper_reps, peaks)
    print(f"\nload at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
