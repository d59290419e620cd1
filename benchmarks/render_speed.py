"""Rendering speed of the synthetic world: stereo pairs per second on one core.

A *pair* is what :func:`udf_lib.data.synthetic.render_sample` returns: left and right images of
frames t and t + 1 with every ground truth (depth, disparities, flow, both validity masks of
each, object map, pose). Frames are spread over the drive. The target is at least 2 pairs/s at
416x128 on one core.

``--before REV`` also times the renderer of git revision ``REV`` (the single-file
``udf_lib/data/synthetic.py`` before the KITTI-like world, default ``d27606b``; or the
``synthetic/`` package of a later revision, e.g. ``--before HEAD``) in the same run,
frame by frame in alternation, so that the ratio holds on a shared machine. Each frame's time is
the best of ``--repeat`` runs, by this process's CPU time (what one core delivers when other jobs
share the machine).

``--world 'name=value;...'`` renders a world with those :class:`WorldConfig` overrides (as ``udf
render --world``; e.g. ``street_furniture=0.06``, or ``street`` for the street world), for the
current renderer and a ``--before`` revision that has named worlds (not the single-file one).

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
    """The renderer of git revision ``rev``, imported as a module: the single-file
    ``udf_lib/data/synthetic.py`` of early revisions, else the ``udf_lib/data/synthetic/``
    package (extracted with ``git archive``; the working tree is not touched)."""
    tmp = Path(tempfile.mkdtemp())
    single = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:udf_lib/data/synthetic.py"],
                            capture_output=True, text=True)
    if single.returncode == 0:
        path, search = tmp / "synthetic_before.py", None
        path.write_text(single.stdout)
    else:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev,
                                  "udf_lib/data/synthetic"], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive.stdout, check=True)
        package = tmp / "udf_lib" / "data" / "synthetic"
        path, search = package / "__init__.py", [str(package)]
    spec = importlib.util.spec_from_file_location("synthetic_before", path,
                                                  submodule_search_locations=search)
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
                        help="WorldConfig overrides 'name=value;...' or a named world "
                        "('street'), of the current renderer (and of a --before package "
                        "revision)")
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
    def world_of(mod):   # a --before package revision takes the same overrides
        return mod.make_world(seed=args.seed, **(mod.world_overrides(args.world) if hasattr(
            mod, "world_overrides") else {}))
    worlds = {name: world_of(mod) for name, mod in renderers}
    if overrides:
        print(f"world overrides: {overrides} (of " + ", ".join(
            name for name, mod in renderers if hasattr(mod, "world_overrides")) + ")")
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
