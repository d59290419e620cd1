"""Stage-1 learning curves in class time.

Trains PWC-Flow with the stage-1 loss (``udf_lib.losses.stage1_loss``: forward-flow photometric
term + edge-aware smoothness, occlusion mask ``O1`` from the backward flow, 4 scales) on the
shipped training drive ``data_samples/raw`` and evaluates it about once a minute on the shipped
evaluation set ``data_samples/kitti2015`` (20 pairs, 416 x 128, per-image mean of
``udf_lib.metrics.flow_errors``). Zero flow and OpenCV DIS (medium) are measured first as the
two reference rows.

Every *recipe* is one training run from the same seed for ``--minutes`` minutes of training
(the evaluations are not counted). The paper's settings (``paper``) and one recipe per lever are
built in :func:`recipes`; ``--levers all`` runs them all, one after the other. The CPU may be
shared, so every row reports steps, wall time and ``os.getloadavg()``.

Levers (each a field of :class:`Recipe`):

* ``schedule``: resolution / batch curriculum, e.g. 208 x 64 then 416 x 128;
* ``lr``, ``warmup_steps``: Adam's rate and a linear warm-up;
* ``loss``: :class:`udf_lib.losses.LossConfig` (paper smoothness on raw F, or the original's
  ``F / 20`` and x/y average, ``LossConfig.original()``);
* ``census_weight``: weight of :func:`udf_lib.losses.census_loss` added to the photometric term;
* ``backward_grad``: loss on both directions (``F12`` and ``F21``, each masked by the occlusion of
  the other) instead of the forward flow alone with ``F21`` under ``no_grad``;
* ``bf16``: CPU autocast of the network;
* ``soft_argmax``: each decoder's output gets the soft-argmax of its (per-pixel standardised)
  cost volume added (:func:`add_soft_argmax`), so the untrained network is already a
  coarse-to-fine block matcher on its random features;
* ``model``: overrides of :class:`udf_lib.models.config.PWCFlowConfig` (width).

Usage::

    python benchmarks/convergence.py --minutes 10 --levers all
    python benchmarks/convergence.py --minutes 3 --levers paper,census,soft_argmax
    python benchmarks/convergence.py --list
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from udf_lib.baselines import opencv_flow
from udf_lib.data.datasets import Kitti2015Eval, RawPairs
from udf_lib.losses import LossConfig, census_loss, image_pyramid, stage1_loss
from udf_lib.metrics import aggregate_images, flow_errors
from udf_lib.models import PWCFlow
from udf_lib.models.pwc import Decoder
from udf_lib.warp import backward_warp, occlusion_mask

ROOT = Path(__file__).resolve().parents[1]
FULL = (416, 128)
HALF = (208, 64)

#: One phase of a schedule: ``(fraction of the run's minutes, (W, H), batch size)``.
Phase = tuple[float, tuple[int, int], int]


@dataclass(frozen=True)
class Recipe:
    """One stage-1 training configuration (see the module docstring for the levers)."""

    name: str
    schedule: tuple[Phase, ...] = ((1.0, FULL, 4),)
    lr: float = 1e-4
    warmup_steps: int = 0
    loss: LossConfig = field(default_factory=LossConfig)
    census_weight: float = 0.0
    backward_grad: bool = False
    bf16: bool = False
    soft_argmax: tuple[int, ...] = ()
    model: tuple[tuple[str, Any], ...] = ()


def recipes() -> dict[str, Recipe]:
    """The paper's settings and one recipe per lever (each changes ``paper`` in one place,
    except the named combinations ``best*``)."""
    paper = Recipe("paper")
    orig = LossConfig.original()
    c2f = ((0.4, HALF, 8), (0.6, FULL, 4))
    c2f_half = ((0.5, HALF, 8), (0.5, FULL, 4))
    small = (("prediction_gain", 0.1),)
    base = replace(paper, loss=orig, lr=1e-3, warmup_steps=200)
    base2 = replace(paper, loss=orig, lr=1e-3, warmup_steps=20, model=small)
    out = [
        paper,
        replace(paper, name="orig_smooth", loss=orig),
        replace(paper, name="lr1e-3", lr=1e-3, warmup_steps=200),
        replace(base, name="orig+lr1e-3"),
        replace(paper, name="soft_argmax", soft_argmax=(3, 2)),
        replace(base, name="B+sa32", soft_argmax=(3, 2)),
        replace(base, name="B+sa432", soft_argmax=(4, 3, 2)),
        replace(base, name="B+sa32+census", soft_argmax=(3, 2), census_weight=1.0),
        replace(base, name="B+sa32+bf16", soft_argmax=(3, 2), bf16=True),
        replace(base, name="B+sa32+c2f", soft_argmax=(3, 2), schedule=c2f),
        replace(base, name="B+census", census_weight=1.0),
        replace(base, name="B+gain0.1", model=small),
        replace(base, name="G", model=small, soft_argmax=(3, 2), bf16=True),
        replace(base, name="G+census", model=small, soft_argmax=(3, 2), bf16=True,
                census_weight=1.0),
        replace(base2, name="B2"),
        replace(base2, name="B2+c2f", schedule=c2f),
        replace(base2, name="B2+bf16", bf16=True),
        replace(base2, name="B2+census", census_weight=1.0),
        replace(base2, name="B2+sa32", soft_argmax=(3, 2)),
        replace(base2, name="B2+both_dirs", backward_grad=True),
        replace(base, name="G+c2f", model=small, soft_argmax=(3, 2), bf16=True,
                schedule=c2f),
        replace(base2, name="best", bf16=True, schedule=c2f_half),
        replace(base2, name="best+census", bf16=True, schedule=c2f_half, census_weight=1.0),
    ]
    return {r.name: r for r in out}


# --------------------------------------------------------------------------- data


def load_training(root: Path) -> dict[str, Tensor]:
    """All training pairs in memory at 416 x 128: ``L1, R1, L2, R2`` of shape (N, 3, H, W)."""
    ds = RawPairs(root, size=FULL, augment=False)
    items = [ds[i] for i in range(len(ds))]
    return {k: torch.stack([it[k] for it in items]) for k in ("L1", "R1", "L2", "R2")}


def sample_batch(data: dict[str, Tensor], batch: int, size: tuple[int, int],
                 gen: torch.Generator) -> tuple[Tensor, Tensor]:
    """A random batch ``(L1, L2)`` with the paper's augmentations (left-right mirror that swaps
    the stereo cameras, time-order swap), area-resized to ``size = (W, H)``."""
    idx = torch.randint(len(data["L1"]), (batch,), generator=gen)
    mirror = torch.rand(batch, generator=gen) < 0.5
    swap = torch.rand(batch, generator=gen) < 0.5
    m = mirror.view(-1, 1, 1, 1)
    a = torch.where(m, data["R1"][idx].flip(-1), data["L1"][idx])
    b = torch.where(m, data["R2"][idx].flip(-1), data["L2"][idx])
    s = swap.view(-1, 1, 1, 1)
    a, b = torch.where(s, b, a), torch.where(s, a, b)
    factor = FULL[0] // size[0]
    if factor > 1:
        a, b = F.avg_pool2d(a, factor), F.avg_pool2d(b, factor)
    return a.contiguous(), b.contiguous()


@dataclass
class EvalSet:
    """The evaluation pairs stacked at 416 x 128 and their ground truth (numpy)."""

    L1: Tensor
    L2: Tensor
    gt: list[dict[str, np.ndarray]]


def load_eval(root: Path) -> EvalSet:
    ds = Kitti2015Eval(root, size=FULL)
    items = [ds[i] for i in range(len(ds))]
    for it in items:
        if it["flow_occ"].shape[:2] != (FULL[1], FULL[0]):
            raise ValueError(f"{root}: ground truth must be {FULL[0]}x{FULL[1]}, got "
                             f"{it['flow_occ'].shape[:2]}")
    gt = [{k: it[k] for k in ("flow_occ", "flow_occ_valid", "flow_noc_valid")} for it in items]
    return EvalSet(torch.stack([it["L1"] for it in items]),
                   torch.stack([it["L2"] for it in items]), gt)


def score(flows: np.ndarray, ev: EvalSet) -> dict[str, float]:
    """Per-image mean of ``flow_errors`` for ``(N, H, W, 2)`` predictions."""
    per = [flow_errors(f, g["flow_occ"], g["flow_occ_valid"], g["flow_noc_valid"])
           for f, g in zip(flows, ev.gt)]
    return aggregate_images(per)


def baselines(ev: EvalSet) -> dict[str, dict[str, float]]:
    """Zero flow and OpenCV DIS-medium on the evaluation set."""
    zero = np.zeros((len(ev.gt), FULL[1], FULL[0], 2))
    img1 = ev.L1.permute(0, 2, 3, 1).numpy()
    img2 = ev.L2.permute(0, 2, 3, 1).numpy()
    dis = np.stack([opencv_flow(a, b, "dis_medium") for a, b in zip(img1, img2)])
    return {"zero flow": score(zero, ev), "OpenCV DIS medium": score(dis, ev)}


@torch.no_grad()
def evaluate(net: nn.Module, ev: EvalSet, bf16: bool, factor: int = 1) -> dict[str, float]:
    """Scores of ``net`` on the evaluation set. ``factor > 1``: the images are area-downsampled
    by ``factor`` before the network and the flow is bilinearly upsampled back (values times
    ``factor``) to the ground truth's 416 x 128."""
    net.eval()
    a, b = ev.L1, ev.L2
    if factor > 1:
        a, b = F.avg_pool2d(a, factor), F.avg_pool2d(b, factor)
    with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
        flow = net(a, b)[0].float()
    if factor > 1:
        flow = factor * F.interpolate(flow, size=(FULL[1], FULL[0]), mode="bilinear",
                                      align_corners=False)
    net.train()
    return score(flow.permute(0, 2, 3, 1).numpy(), ev)


# --------------------------------------------------------------------------- soft-argmax


class SoftArgmaxDecoder(nn.Module):
    """A PWC decoder whose output gets the soft-argmax of its cost volume added.

    The first ``(2r+1)^2`` input channels of a PWC-Flow decoder are the cost volume ``cv``
    (vertical offset outer). Per pixel, ``cv`` is standardised over the offsets (zero mean, unit
    variance), ``p = softmax(beta * cv_std)`` and ``sum_d p_d d`` (pixels of the level) is added
    to the decoder's residual flow; ``beta`` is learnt (one scalar per level, initially
    ``beta0``).
    """

    def __init__(self, decoder: Decoder, radius: int, beta0: float = 3.0) -> None:
        super().__init__()
        self.decoder = decoder
        self.k = (2 * radius + 1) ** 2
        d = torch.arange(-radius, radius + 1, dtype=torch.float32)
        dy, dx = torch.meshgrid(d, d, indexing="ij")
        self.register_buffer("offsets", torch.stack([dx.reshape(-1), dy.reshape(-1)]))
        self.log_beta = nn.Parameter(torch.tensor(math.log(beta0)))

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        out, hidden = self.decoder(x)
        cv = x[:, :self.k].float()
        cv = (cv - cv.mean(1, keepdim=True)) / (cv.std(1, keepdim=True) + 1e-6)
        p = torch.softmax(self.log_beta.exp() * cv, dim=1)
        flow = torch.einsum("bkhw,ck->bchw", p, self.offsets)
        return out + flow.to(out.dtype), hidden


def add_soft_argmax(net: PWCFlow, levels: Sequence[int], beta0: float = 1.0,
                    residual_gain: float = 0.1) -> PWCFlow:
    """Wrap the decoders of pyramid ``levels`` of ``net`` in :class:`SoftArgmaxDecoder` (in
    place; returns ``net``); their prediction convs are scaled by ``residual_gain`` so that the
    learnt residual starts small beside the soft-argmax. Measured at initialisation on the evaluation set (EPE-noc, zero
    flow 6.79): levels (2,) 7.7, (3, 2) 9.8, (4, 3, 2) 15.3 with ``beta0 = 1``; larger ``beta0``
    is worse: the random features are poor matchers, more so at the coarse levels."""
    for key in [k for k in net.flow.decoders.keys() if int(k) in levels]:
        decoder = net.flow.decoders[key]
        with torch.no_grad():
            decoder.out.weight.mul_(residual_gain)
        net.flow.decoders[key] = SoftArgmaxDecoder(decoder, net.config.search_radius, beta0)
    return net


# --------------------------------------------------------------------------- training


def build_net(recipe: Recipe, seed: int) -> PWCFlow:
    torch.manual_seed(seed)
    net = PWCFlow("tutorial", **dict(recipe.model))
    if recipe.soft_argmax:
        add_soft_argmax(net, recipe.soft_argmax)
    return net


def step_loss(net: PWCFlow, a: Tensor, b: Tensor, recipe: Recipe) -> Tensor:
    """Stage-1 loss of one batch (plus the census term when ``recipe.census_weight > 0``)."""
    with torch.autocast("cpu", torch.bfloat16, enabled=recipe.bf16):
        if recipe.backward_grad:
            f12, f21 = net.bidirectional(a, b)
        else:
            f12 = net(a, b)
            with torch.no_grad():
                f21 = net(b, a)
    f12 = [f.float() for f in f12]
    f21 = [f.float() for f in f21]
    pa, pb = image_pyramid(a), image_pyramid(b)
    directions = [(pa, pb, f12, f21)]
    if recipe.backward_grad:
        directions.append((pb, pa, f21, f12))
    total = a.new_zeros(())
    for i1, i2, fwd, bwd in directions:
        vis = [occlusion_mask(f.detach()) for f in bwd]
        loss, _ = stage1_loss(i1, i2, fwd, vis, recipe.loss)
        if recipe.census_weight > 0:
            loss = loss + recipe.census_weight * sum(
                census_loss(x1, backward_warp(x2, f)[0], v) for x1, x2, f, v in zip(i1, i2, fwd, vis))
        total = total + loss
    return total / len(directions)


def train(recipe: Recipe, data: dict[str, Tensor], ev: EvalSet, minutes: float,
          eval_every: float, seed: int, log: Callable[[str], None],
          max_steps: int | None = None) -> list[dict[str, float]]:
    """Train ``recipe`` for ``minutes`` of training time (or ``max_steps`` steps, whichever
    comes first); evaluate every ``eval_every`` minutes. A schedule's phases are fractions of
    ``minutes``, or of ``max_steps`` when that is given.

    Returns one row per evaluation: ``minutes, steps, epe_all, epe_noc, fl_all, load, wall``.
    """
    net = build_net(recipe, seed)
    log(f"  network: {net.config}")
    opt = torch.optim.Adam(net.parameters(), lr=recipe.lr, betas=(0.9, 0.999))
    gen = torch.Generator().manual_seed(seed)
    bounds = np.cumsum([p[0] for p in recipe.schedule]) * minutes * 60.0
    rows: list[dict[str, float]] = []
    trained = 0.0
    steps = skipped = 0
    next_eval = eval_every * 60.0
    wall0 = time.perf_counter()

    def record() -> None:
        m = evaluate(net, ev, recipe.bf16)
        half = evaluate(net, ev, recipe.bf16, factor=2)
        row = {"minutes": trained / 60.0, "steps": steps, "epe_all": m["epe_all"],
               "epe_noc": m["epe_noc"], "fl_all": m["fl_all"], "epe_noc_half": half["epe_noc"],
               "load": os.getloadavg()[0], "wall": (time.perf_counter() - wall0) / 60.0}
        rows.append(row)
        log(f"  {recipe.name:12s} {row['minutes']:5.2f} min {steps:5d} steps  EPE-all "
            f"{row['epe_all']:6.2f}  EPE-noc {row['epe_noc']:6.2f}  Fl-all "
            f"{100 * row['fl_all']:5.1f}%  (208x64 input: EPE-noc {half['epe_noc']:5.2f})  "
            f"load {row['load']:.2f}  wall {row['wall']:.1f} min")

    record()
    if max_steps is not None:
        bounds = np.cumsum([p[0] for p in recipe.schedule]) * max_steps
    while trained < minutes * 60.0 and (max_steps is None or steps < max_steps):
        progress = trained if max_steps is None else steps
        phase = int(np.searchsorted(bounds, progress, side="right"))
        _, size, batch = recipe.schedule[min(phase, len(recipe.schedule) - 1)]
        t0 = time.perf_counter()
        a, b = sample_batch(data, batch, size, gen)
        for g in opt.param_groups:
            g["lr"] = recipe.lr * min(1.0, (steps + 1) / max(recipe.warmup_steps, 1))
        loss = step_loss(net, a, b, recipe)
        opt.zero_grad(set_to_none=True)
        if torch.isfinite(loss):
            loss.backward()
            opt.step()
        else:
            skipped += 1
        steps += 1
        trained += time.perf_counter() - t0
        if trained >= next_eval:
            record()
            next_eval += eval_every * 60.0
    if rows[-1]["steps"] != steps:
        record()
    if skipped:
        log(f"  {recipe.name}: {skipped} non-finite steps skipped")
    return rows


def format_table(results: dict[str, list[dict[str, float]]],
                 refs: dict[str, dict[str, float]]) -> str:
    lines = ["| recipe | minutes | steps | EPE-all | EPE-noc | Fl-all | EPE-noc, 208x64 input "
             "| load (1 min) | wall min |", "|---|---|---|---|---|---|---|---|---|"]
    for name, m in refs.items():
        lines.append(f"| {name} | - | - | {m['epe_all']:.2f} | {m['epe_noc']:.2f} | "
                     f"{100 * m['fl_all']:.1f}% | - | - | - |")
    for name, rows in results.items():
        for r in rows:
            lines.append(f"| {name} | {r['minutes']:.2f} | {r['steps']} | {r['epe_all']:.2f} | "
                         f"{r['epe_noc']:.2f} | {100 * r['fl_all']:.1f}% | "
                         f"{r['epe_noc_half']:.2f} | {r['load']:.2f} | {r['wall']:.1f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    all_recipes = recipes()
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="training minutes per recipe")
    p.add_argument("--levers", default="paper,best",
                   help=f"comma-separated recipes or 'all' ({', '.join(all_recipes)})")
    p.add_argument("--max-steps", type=int, default=None,
                   help="also stop each recipe after this many steps (compare levers per step "
                        "when the CPU is shared)")
    p.add_argument("--eval-every", type=float, default=1.0, help="minutes between evaluations")
    p.add_argument("--data", type=Path, default=ROOT / "data_samples" / "raw")
    p.add_argument("--val", type=Path, default=ROOT / "data_samples" / "kitti2015")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--list", action="store_true", help="list the recipes and exit")
    args = p.parse_args(argv)
    if args.list:
        for r in all_recipes.values():
            print(r)
        return 0
    names = list(all_recipes) if args.levers == "all" else args.levers.split(",")
    unknown = [n for n in names if n not in all_recipes]
    if unknown:
        p.error(f"--levers: unknown recipe(s) {unknown}; choose from {list(all_recipes)}")
    if args.minutes <= 0 or args.eval_every <= 0:
        p.error("--minutes and --eval-every must be > 0")
    torch.set_num_threads(args.threads)

    def log(msg: str) -> None:
        print(msg, flush=True)

    ev = load_eval(args.val)
    refs = baselines(ev)
    for name, m in refs.items():
        log(f"{name}: EPE-all {m['epe_all']:.2f}  EPE-noc {m['epe_noc']:.2f}  "
            f"Fl-all {100 * m['fl_all']:.1f}%")
    log(f"target EPE-noc <= {refs['zero flow']['epe_noc'] / 2:.2f} (half of zero flow)")
    data = load_training(args.data)
    results = {}
    for name in names:
        log(f"{name}: {all_recipes[name]}")
        results[name] = train(all_recipes[name], data, ev, args.minutes, args.eval_every,
                              args.seed, log, args.max_steps)
    print(format_table(results, refs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
