"""Speed and memory of one training step of each stage.

For stages 1, 2, 3 at the ``tutorial`` preset's final resolution (416 x 128, tutorial networks)
and batch 4, in float32 and bfloat16 autocast: seconds per step, samples per second, peak resident
memory of the process, and the achieved GFLOP/s as a fraction of what a large plain convolution
(64 -> 64 channels, 3 x 3, batch 4, 128 x 416, forward + backward) reaches in the same process.
FLOPs are counted with ``torch.utils.flop_counter.FlopCounterMode`` on one step (a multiply-add is
2 FLOP; only the counted operators -- convolutions, matrix products -- are included).

Each (stage, dtype) runs in its own subprocess so that ``resource.getrusage(...).ru_maxrss`` is
that configuration's peak. Targets: stage-3 step <= 1.0 s in fp32; peak memory <= 3 GB.

    python benchmarks/train_step.py                 # all six configurations
    python benchmarks/train_step.py --steps 5 --threads 2
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import torch

TARGET_STAGE3_S = 1.0
TARGET_MEMORY_GB = 3.0


def _reference_conv(bf16: bool, repeats: int = 3) -> float:
    """FLOP/s of a large 3x3 convolution, forward + backward (the machine's practical peak)."""
    from torch.utils.flop_counter import FlopCounterMode

    conv = torch.nn.Conv2d(64, 64, 3, padding=1)
    x = torch.rand(4, 64, 128, 416, requires_grad=True)

    def run() -> None:
        with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
            y = conv(x)
        y.float().sum().backward()

    counter = FlopCounterMode(display=False)
    with counter:
        run()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t)
    return counter.get_total_flops() / best


def _one(stage: int, dtype: str, steps: int, batch_size: int) -> dict[str, float]:
    from torch.utils.flop_counter import FlopCounterMode

    from udf_lib import train
    from udf_lib.data.datasets import RawPairs
    from udf_lib.demo import DATA_SAMPLES
    from udf_lib.train_config import TrainConfig

    bf16 = dtype == "bf16"
    config = TrainConfig.preset("tutorial").set("runtime.bf16", bf16)
    if dtype == "fp32_contiguous":   # the preset without its channels-last option
        config = config.set("runtime.channels_last", False)
    w, h = config.data.size
    nets = train.build_networks(config)
    if config.runtime.channels_last:   # as run_stage does
        nets = nets.to(memory_format=torch.channels_last)
    objective = train.StageObjective(nets, stage, config)
    optimizer = train.make_optimizer(train.set_trainable(nets, stage), 1e-4)
    dataset = RawPairs(DATA_SAMPLES / "raw", (w, h), augment=True)
    batches = [train.load_batch(dataset, train.stream_items(len(dataset), 0, stage,
                                                            i * batch_size, batch_size),
                                torch.device("cpu"), config.runtime.channels_last)
               for i in range(steps + 1)]
    counter = FlopCounterMode(display=False)
    with counter:
        train.train_step(objective, optimizer, batches[0], 1e-4)  # also the warm-up
    times = []
    for batch in batches[1:]:
        t = time.perf_counter()
        train.train_step(objective, optimizer, batch, 1e-4)
        times.append(time.perf_counter() - t)
    seconds = sorted(times)[len(times) // 2]
    flops = counter.get_total_flops()
    reference = _reference_conv(bf16)
    maxrss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    return {"stage": stage, "dtype": dtype, "s_per_step": seconds,
            "samples_per_s": batch_size / seconds, "gflop_per_step": flops / 1e9,
            "gflops": flops / seconds / 1e9, "ref_gflops": reference / 1e9,
            "fraction": flops / seconds / reference, "peak_gb": maxrss_kb / 1e6,
            "size": f"{w}x{h}", "batch": batch_size}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3, help="timed steps (median reported)")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default all)")
    parser.add_argument("--stages", default="1,2,3")
    parser.add_argument("--dtypes", default="fp32,bf16",
                        help="comma-separated: fp32 (the tutorial preset: channels-last), bf16, "
                             "fp32_contiguous (the preset without channels-last)")
    parser.add_argument("--one", nargs=2, metavar=("STAGE", "DTYPE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.one:
        stage, dtype = int(args.one[0]), args.one[1]
        print(json.dumps(_one(stage, dtype, args.steps, args.batch)))
        return
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, load average "
          f"{os.getloadavg()[0]:.2f}")
    rows = []
    for dtype in args.dtypes.split(","):
        for stage in (int(s) for s in args.stages.split(",")):
            cmd = [sys.executable, __file__, "--one", str(stage), dtype, "--steps",
                   str(args.steps), "--batch", str(args.batch)]
            if args.threads:
                cmd += ["--threads", str(args.threads)]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
            r = rows[-1]
            print(f"stage {r['stage']} {r['dtype']}: {r['s_per_step']:.3f} s/step", flush=True)
    print()
    print("| stage | dtype | size | batch | s/step | samples/s | GFLOP/step | GFLOP/s | "
          "large conv GFLOP/s | fraction | peak memory GB |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['stage']} | {r['dtype']} | {r['size']} | {r['batch']} | "
              f"{r['s_per_step']:.3f} | {r['samples_per_s']:.2f} | {r['gflop_per_step']:.2f} | "
              f"{r['gflops']:.1f} | {r['ref_gflops']:.1f} | {r['fraction']:.2f} | "
              f"{r['peak_gb']:.2f} |")
    s3 = [r for r in rows if r["stage"] == 3 and r["dtype"] == "fp32"]
    if s3:
        ok = s3[0]["s_per_step"] <= TARGET_STAGE3_S
        print(f"\nstage-3 fp32 step {s3[0]['s_per_step']:.2f} s (target <= {TARGET_STAGE3_S} s: "
              f"{'met' if ok else 'NOT met'}); peak memory {max(r['peak_gb'] for r in rows):.2f}"
              f" GB (target <= {TARGET_MEMORY_GB} GB)")


if __name__ == "__main__":
    main()
