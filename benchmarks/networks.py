"""Speed of the three networks and of the cost volume on this machine's CPU.

Prints, in one run:

* forward and forward+backward time per image pair of PWCFlow, PWCDisp and MotionNet, for the
  ``tutorial`` preset at 416 x 128 and the ``paper`` preset at 832 x 256, batch 1 and 4, in fp32,
  fp32 channels_last and bf16 autocast (best of a few repetitions);
* the achieved forward GFLOP/s (FLOPs counted with ``torch.utils.flop_counter``) divided by the
  GFLOP/s of a large plain 3x3 convolution measured in the same run (the machine's practical
  limit for that dtype and layout);
* the fast cost volume's forward+backward speed-up over the shift-loop reference on the level-2
  and level-3 feature maps of a 416 x 128 input.

Usage: ``python benchmarks/networks.py [--reps N] [--paper-reps N] [--cost-volume-only]``. The machine is shared, so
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


def cost_volume_rows(reps: int) -> list[str]:
    """Forward+backward of each kernel against the loop, best of ``reps`` (at least 20: a few
    milliseconds each, and single runs vary by 2x on a shared machine)."""
    reps = max(reps, 20)
    rows = []
    # (label, channels, h, w, radius_y): level 2 / 3 maps of a 416 x 128 input, batch 4
    cases = [("level 2, tutorial (12 ch)", 12, 32, 104, 4), ("level 2, paper (32 ch)", 32, 32, 104, 4),
             ("level 3, tutorial (24 ch)", 24, 16, 52, 4), ("level 3, paper (64 ch)", 64, 16, 52, 4),
             ("level 2, 1-D, tutorial (12 ch)", 12, 32, 104, 0)]
    for label, c, h, w, ry in cases:
        f1 = torch.randn(4, c, h, w, requires_grad=True)
        f2 = torch.randn(4, c, h, w, requires_grad=True)
        times = {}
        kernels = {"reference": cost_volume_reference,
                   "per_offset": lambda a, b, rx, ry_: cost_volume(a, b, rx, ry_, method="per_offset"),
                   "stacked": lambda a, b, rx, ry_: cost_volume(a, b, rx, ry_, method="stacked"),
                   "auto": cost_volume}
        for name, fn in kernels.items():
            def run() -> None:
                fn(f1, f2, 4, ry).sum().backward()
            times[name] = best_time(run, reps)
        ref = times["reference"]
        rows.append(f"| {label} | {ref * 1e3:.1f} | " + " | ".join(
            f"{times[k] * 1e3:.1f} ({ref / times[k]:.1f}x)" for k in ("per_offset", "stacked", "auto"))
            + " |")
        print(rows[-1], flush=True)
    return rows


def _cost_volume_table(reps: int) -> None:
    print("\n| cost volume, fwd+bwd, batch 4 | loop reference ms | per-offset ms (speed-up) | "
          "stacked ms (speed-up) | production = auto ms (speed-up) |")
    print("|---|---|---|---|---|")
    cost_volume_rows(reps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5, help="repetitions at 416 x 128")
    parser.add_argument("--paper-reps", type=int, default=1, help="repetitions at 832 x 256")
    parser.add_argument("--cost-volume-only", action="store_true", help="only the cost volumes")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, load {os.getloadavg()}")
    if args.cost_volume_only:
        _cost_volume_table(args.reps)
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
