"""udf_lib.adapt.loop: what the frames allow, the augmentation, and adapting the shipped networks
on rendered frames (the same frame twice: the flow must go to zero)."""
import numpy as np
import pytest
import torch

from udf_lib.adapt import AdaptConfig, adapt_networks, adapt_objective, augment
from udf_lib.checkpoints import load_checkpoint, networks_from_checkpoint
from udf_lib.data.datasets import mirror_intrinsics
from udf_lib.demo import DATA_SAMPLES
from udf_lib.predict import FramePair, pair_batch

ALL = ("flow", "disp", "pose")


@pytest.mark.parametrize("keys, trained, expected", [
    (("L1", "L2"), ALL, ("stage 1", ("flow",))),
    (("L1", "R1"), ALL, ("stereo", ("disp",))),
    (("L1", "R1", "L2", "R2"), ALL, ("stage 1 + stereo", ("flow", "disp"))),
    (("L1", "R1", "L2", "R2", "K", "baseline"), ALL, ("stage 3", ALL)),
    (("L1", "R1", "L2", "R2", "K", "baseline"), ("flow",), ("stage 1", ("flow",))),
])
def test_the_terms_are_those_the_frames_allow(keys, trained, expected):
    assert adapt_objective(dict.fromkeys(keys), trained) == expected


def test_nothing_to_adapt_is_refused():
    with pytest.raises(ValueError, match="nothing to adapt"):
        adapt_objective(dict.fromkeys(("L1", "R1")), ("flow",))


class Draws:
    """A generator stand-in whose ``random()`` returns the given values in turn."""

    def __init__(self, *values):
        self.values = list(values)

    def random(self):
        return self.values.pop(0)


def test_the_mirror_swap_keeps_a_stereo_pair_a_stereo_pair():
    g = torch.Generator().manual_seed(0)
    batch = {k: torch.rand(1, 3, 8, 16, generator=g) for k in ("L1", "R1", "L2", "R2")}
    batch["K"] = torch.tensor([[[20.0, 0, 6.0], [0, 20.0, 4.0], [0, 0, 1]]])
    out = augment(batch, Draws(0.1, 0.9))          # mirror, no time swap
    for t in "12":
        assert torch.equal(out[f"L{t}"], batch[f"R{t}"].flip(-1))
        assert torch.equal(out[f"R{t}"], batch[f"L{t}"].flip(-1))
    assert torch.equal(out["K"], mirror_intrinsics(batch["K"], 16))
    swapped = augment(batch, Draws(0.9, 0.1))      # time swap only
    assert torch.equal(swapped["L1"], batch["L2"]) and torch.equal(swapped["R2"], batch["R1"])
    flow_only = augment({"L1": batch["L1"], "L2": batch["L2"]}, Draws(0.1, 0.9))
    assert torch.equal(flow_only["L1"], batch["L1"].flip(-1)) and set(flow_only) == {"L1", "L2"}
    stereo_only = augment({"L1": batch["L1"], "R1": batch["R1"]}, Draws(0.1))
    assert torch.equal(stereo_only["L1"], batch["R1"].flip(-1))


def test_config_is_checked():
    with pytest.raises(ValueError, match="seconds or steps"):
        AdaptConfig(seconds=None, steps=None)
    with pytest.raises(ValueError, match="lr"):
        AdaptConfig(lr=0.0)
    with pytest.raises(ValueError, match="guard_every"):
        AdaptConfig(guard_every=0)


@pytest.fixture(scope="module")
def shipped():
    ckpt = load_checkpoint(DATA_SAMPLES / "checkpoints" / "stage3.pt")
    return ckpt


def test_the_same_frame_twice_adapts_towards_zero_flow(shipped):
    """Frame 1 given as both frames: the true flow is zero everywhere. The shipped network
    predicts some motion; a few stage-1 steps on the pair must shrink it, and the guard, which
    scores the reconstruction, must keep the smaller flow."""
    image = DATA_SAMPLES / "kitti2015" / "image_2" / "000002_10.png"
    nets, config = networks_from_checkpoint(shipped)
    batch = pair_batch(FramePair("x", image, image), None, config.data.size, (416, 128))
    with torch.no_grad():
        before = nets.flow(batch["L1"], batch["L2"])[0].norm(dim=1).mean()
    record = adapt_networks(nets, config, [batch], shipped["trained"],
                            AdaptConfig(seconds=None, steps=6, lr=1e-4, guard_every=3),
                            progress=False)
    with torch.no_grad():
        after = nets.flow(batch["L1"], batch["L2"])[0].norm(dim=1).mean()
    assert record.objective == "stage 1" and record.steps == 6
    assert float(after) < 0.7 * float(before)
    assert record.best["flow"] <= record.start["flow"] and record.kept["flow"] > 0
    assert [g["step"] for g in record.guard] == [0, 3, 6]
    assert len(record.losses) == 6 and np.isfinite([r["total"] for r in record.losses]).all()
    assert not any(p.requires_grad for p in nets.parameters())


def test_the_disparity_network_learns_at_its_own_rate(shipped):
    from udf_lib.adapt.loop import _optimizer

    nets, _ = networks_from_checkpoint(shipped)
    optimizer = _optimizer(nets, ALL, AdaptConfig(lr=1e-5, disp_lr=3e-4))
    rates = [g["lr"] for g in optimizer.param_groups]
    assert rates == [1e-5, 3e-4, 1e-5]
    assert sum(len(g["params"]) for g in optimizer.param_groups) == \
        len(list(nets.parameters()))


def test_the_guard_watches_held_out_pairs_of_a_video():
    from udf_lib.adapt import guard_split

    pairs = [{"i": i} for i in range(12)]
    watched, trained = guard_split(pairs, 4)
    assert [p["i"] for p in watched] == [0, 4, 7, 11]
    assert [p["i"] for p in trained] == [1, 2, 3, 5, 6, 8, 9, 10]
    few = pairs[:5]                            # too few to hold any out: all are trained on
    watched, trained = guard_split(few, 4)
    assert [p["i"] for p in watched] == [0, 1, 3, 4] and trained == few
