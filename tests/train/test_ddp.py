"""DistributedDataParallel: two CPU processes (gloo) train a few steps of stages 1 and 3 and end
with identical parameters; only rank 0 writes checkpoints and logs."""
from __future__ import annotations

from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from udf_lib import train
from udf_lib.demo import DATA_SAMPLES
from udf_lib.train_config import Phase, StageConfig, TrainConfig

RAW = DATA_SAMPLES / "raw"


def _config() -> TrainConfig:
    stage = StageConfig(3, (Phase(0, 64, 32, 2),), lr=1e-3, val_every=0, checkpoint_every=100)
    config = TrainConfig.preset("tutorial")
    for path, value in {"data.size": (64, 32), "networks.flow.width": 0.25,
                        "networks.disp.width": 0.25, "networks.pose.width": 0.25,
                        "schedule.stage1": stage, "schedule.stage2": stage,
                        "schedule.stage3": stage}.items():
        config = config.set(path, value)
    return config


def _run_and_save(rank: int, world: int, folder: str) -> None:
    """Train stages 1 and 3 in a 2-process job and save this rank's final parameters."""
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{folder}/rendezvous", rank=rank,
                            world_size=world)
    try:
        env = train.Distributed(rank, world, torch.device("cpu"))
        out = Path(folder) / "run"
        train.run_stage(1, _config(), RAW, None, out, env=env, progress=False,
                        log=lambda m: None)
        result = train.run_stage(3, _config(), RAW, None, out, init=out / "stage1" / "last.pt",
                                 env=env, progress=False, log=lambda m: None)
        torch.save({k: v.detach().clone() for k, v in result.networks.state_dict().items()},
                   Path(folder) / f"rank{rank}.pt")
    finally:
        dist.destroy_process_group()


def test_two_processes_keep_identical_parameters(tmp_path):
    mp.spawn(_run_and_save, args=(2, str(tmp_path)), nprocs=2, join=True)
    p0, p1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    assert p0.keys() == p1.keys()
    for k in p0:
        assert torch.equal(p0[k], p1[k]), k
    start = train.build_networks(_config(), seed=_config().runtime.seed + 1).state_dict()
    assert any(not torch.equal(start[k], p0[k]) for k in p0 if k.startswith("flow."))
    for stage in (1, 3):  # rank 0 alone wrote the files
        files = sorted(p.name for p in (tmp_path / "run" / f"stage{stage}").iterdir())
        assert files == [".udf.json", "config.json", "last.pt", "log.csv"], files
    ckpt = train.load_checkpoint(tmp_path / "run" / "stage3" / "last.pt")
    assert ckpt["step"] == 3 and ckpt["position"] == 6
    for k, v in ckpt["models"]["flow"].items():
        assert torch.equal(v, p0["flow." + k])
