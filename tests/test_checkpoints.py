"""Tests of udf_lib.checkpoints: export to a small prediction-only file, loading it back, and
the import direction (evaluate reads checkpoints without importing train)."""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import torch

from udf_lib import checkpoints as ck
from udf_lib.cli import main as cli_main
from udf_lib.data.datasets import Kitti2015Eval
from udf_lib.evaluate import ZeroPredictor, evaluate_kitti2015, load_predictor
from udf_lib.models.networks import TRAINED, build_networks
from udf_lib.train_config import NetworksConfig, Phase, StageConfig, TrainConfig, config_to_dict


pytestmark = pytest.mark.usefixtures("one_thread")


def tiny_config() -> TrainConfig:
    """The tutorial preset at 64 x 32, quarter-width networks, one step per stage."""
    stage = StageConfig(1, (Phase(0, 64, 32, 2),), val_every=0)
    config = TrainConfig.preset("tutorial")
    for path, value in {"data.size": (64, 32), "networks.flow.width": 0.25,
                        "networks.disp.width": 0.25, "networks.pose.width": 0.25,
                        "schedule.stage1": stage, "schedule.stage2": stage,
                        "schedule.stage3": stage}.items():
        config = config.set(path, value)
    return config


def fake_checkpoint(path: Path, stage: int, seed: int = 5) -> dict:
    """A training checkpoint as train writes one, with random (non-initial) weights."""
    config = tiny_config()
    nets = build_networks(config, seed=seed)
    with torch.no_grad():
        for p in nets.parameters():
            p.add_(0.01 * torch.randn_like(p))
    opt = torch.optim.Adam(nets.parameters())
    ckpt = {"format": ck.CHECKPOINT_FORMAT, "stage": stage, "step": 7, "finished": True,
            "trained": sorted({n for s in range(1, stage + 1) for n in TRAINED[s]}),
            "models": {n: getattr(nets, n).state_dict() for n in ("flow", "disp", "pose")},
            "optimizer": opt.state_dict(), "rng": {"torch": torch.get_rng_state()},
            "config": config_to_dict(config), "best": {"score": 1.0}, "nonfinite": 0,
            "elapsed_s": 3.0, "position": 14}
    ck.save_checkpoint(path, ckpt)
    return ckpt


def test_export_halves_the_file_and_keeps_the_predictions(tmp_path):
    src, dst = tmp_path / "stage3.pt", tmp_path / "export.pt"
    fake_checkpoint(src, stage=3)
    out = ck.export_checkpoint(src, dst)
    assert out["exported"] and "optimizer" not in out and "rng" not in out
    loaded = ck.load_checkpoint(dst)
    assert all(v.dtype == torch.float16 for sd in loaded["models"].values() for v in sd.values()
               if v.is_floating_point())
    # half-size weights (the fake's optimizer has no moments yet, a trained one triples the file)
    assert dst.stat().st_size < 0.55 * src.stat().st_size
    full, _ = ck.networks_from_checkpoint(ck.load_checkpoint(src))
    half, config = ck.networks_from_checkpoint(loaded)
    assert all(p.dtype == torch.float32 for p in half.parameters())
    torch.manual_seed(0)
    a, b = torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)
    full.eval(), half.eval()
    with torch.no_grad():
        f32, f16 = full.flow(a, b)[0], half.flow(a, b)[0]
        p32, p16 = full.pose(a, b), half.pose(a, b)
    assert not torch.equal(f32, f16)             # the weights really were rounded
    assert (f32 - f16).abs().max() <= 1e-2 * f32.abs().max() + 1e-4
    assert (p32 - p16).abs().max() <= 1e-2 * p32.abs().max() + 1e-5


def test_stage1_export_keeps_only_the_flow_network(tmp_path):
    src, dst = tmp_path / "stage1.pt", tmp_path / "s1.pt"
    fake_checkpoint(src, stage=1)
    out = ck.export_checkpoint(src, dst)
    assert out["models"]["disp"] == {} and out["models"]["pose"] == {}
    nets, _ = ck.networks_from_checkpoint(ck.load_checkpoint(dst))
    fresh = build_networks(tiny_config())
    for x, y in zip(nets.disp.parameters(), fresh.disp.parameters()):
        assert torch.equal(x, y)                 # untrained disparity net: a fresh one
    predictor = load_predictor(dst)
    assert predictor.disp_net is None and predictor.size == (64, 32)


def test_export_rejects_bad_input(tmp_path):
    src = tmp_path / "s.pt"
    fake_checkpoint(src, stage=2)
    with pytest.raises(ValueError, match="floating-point"):
        ck.export_checkpoint(src, tmp_path / "x.pt", dtype=torch.int8)
    with pytest.raises(ValueError, match="unknown networks"):
        ck.export_checkpoint(src, tmp_path / "x.pt", networks=("flow", "depth"))
    with pytest.raises(ck.CheckpointError, match="nothing.pt"):
        ck.export_checkpoint(tmp_path / "nothing.pt", tmp_path / "x.pt")
    assert not (tmp_path / "x.pt").exists()


def test_cli_export(tmp_path, capsys):
    run = tmp_path / "run"
    fake_checkpoint(run / "stage2" / "best.pt", stage=2)
    assert cli_main(["export", str(run), str(tmp_path / "e.pt")]) == 0
    text = capsys.readouterr().out
    assert "stage 2 step 7 (flow, disp, pose)" in text and "float16" in text
    assert cli_main(["export", str(tmp_path / "missing"), str(tmp_path / "f.pt")]) == 2
    assert "missing" in capsys.readouterr().err


def test_evaluate_does_not_import_train():
    code = ("import sys, udf_lib.evaluate, udf_lib.checkpoints; "
            "print('udf_lib.train' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


SHIPPED = Path(__file__).resolve().parent.parent / "data_samples" / "checkpoints"


@pytest.mark.parametrize("name, stage, trained", [
    ("stage1", 1, ["flow"]), ("stage2", 2, ["disp", "flow", "pose"]),
    ("stage3", 3, ["disp", "flow", "pose"]), ("stereo_only", 2, ["disp", "flow", "pose"])])
def test_shipped_checkpoints_are_safe_small_exports(name, stage, trained):
    ckpt = ck.load_checkpoint(SHIPPED / f"{name}.pt")      # weights_only=True
    assert ckpt["exported"] and ckpt["stage"] == stage and ckpt["trained"] == trained
    assert "optimizer" not in ckpt
    nets, config = ck.networks_from_checkpoint(ckpt)
    assert config.data.size == (416, 128)
    assert config.networks == NetworksConfig.preset("tutorial", normalize_features=True)


def test_shipped_full_model_beats_a_zero_prediction():
    val = SHIPPED.parent / "kitti2015"
    with tempfile.TemporaryDirectory() as tmp:   # two pairs keep it fast
        for folder in val.iterdir():
            (Path(tmp) / folder.name).mkdir()
            for f in folder.glob("00000[01]*"):
                shutil.copy(f, Path(tmp) / folder.name / f.name)
        ours = evaluate_kitti2015(load_predictor(SHIPPED / "stage3.pt"), tmp, progress=False)
        zero = evaluate_kitti2015(ZeroPredictor(), tmp, size=None, progress=False)
        assert len(Kitti2015Eval(tmp)) == 2
    assert ours["flow.epe_all"] < 0.6 * zero["flow.epe_all"]
    assert ours["disp.d1_all"] < 0.5 * zero["disp.d1_all"]


# ---------------------------------------------------------------------- checked before use


def test_non_finite_weights_are_refused(tmp_path):
    """NaN weights used to be scored (Fl-all 100 %, '--' in the tables, exit 0)."""
    ckpt = fake_checkpoint(tmp_path / "s.pt", stage=3)
    ckpt["models"]["disp"]["left.context.net.0.0.weight"][0, 0, 0, 0] = float("nan")
    ck.save_checkpoint(tmp_path / "nan.pt", ckpt)
    with pytest.raises(ck.CheckpointError, match="nan.pt: its disp network has non-finite "
                                                 "weights .*use an earlier checkpoint"):
        ck.load_checkpoint(tmp_path / "nan.pt")


def test_weights_that_do_not_fit_their_config_are_refused(tmp_path):
    ckpt = fake_checkpoint(tmp_path / "s.pt", stage=1)
    ckpt["config"]["networks"]["flow"]["width"] = 0.5
    ck.save_checkpoint(tmp_path / "wide.pt", ckpt)
    with pytest.raises(ck.CheckpointError, match=r"wide.pt: its flow network does not fit its "
                                                 r"own config \(networks.flow.width 0.5\)"):
        ck.load_checkpoint(tmp_path / "wide.pt")
    del ckpt["models"]["pose"]["pose.weight"]
    ckpt["config"]["networks"]["flow"]["width"] = 0.25
    ck.save_checkpoint(tmp_path / "short.pt", ckpt)
    with pytest.raises(ck.CheckpointError, match="short.pt: its pose network .*missing "
                                                 r"\['pose.weight'\]"):
        ck.load_checkpoint(tmp_path / "short.pt")


def test_an_absurd_width_is_refused_before_any_network_is_built(tmp_path, monkeypatch):
    """A width of 10000 used to build the huge networks first, and hang."""
    ckpt = fake_checkpoint(tmp_path / "s.pt", stage=1)
    ckpt["config"]["networks"]["flow"]["width"] = 10000.0
    ck.save_checkpoint(tmp_path / "huge.pt", ckpt)
    devices = []
    real = ck.build_networks

    def spy(config, seed=None):
        nets = real(config, seed)
        devices.append(next(nets.parameters()).device.type)
        return nets

    monkeypatch.setattr(ck, "build_networks", spy)
    with pytest.raises(ck.CheckpointError, match="huge.pt: its flow network does not fit"):
        ck.load_checkpoint(tmp_path / "huge.pt")
    assert devices == ["meta"]


@pytest.mark.parametrize("change, message", [
    (lambda c: c.pop("config"), "no training config in the checkpoint"),
    (lambda c: c["config"]["data"].pop("size"),
     r"its config is not valid \(training config: data: .*'size'"),
    (lambda c: c["config"]["networks"]["pose"].update(width=-1.0),
     r"its config is not valid \(training config: MotionNetConfig: width must be > 0"),
    (lambda c: c["models"].pop("disp"), "'models' must hold the flow, disp and pose"),
])
def test_a_checkpoint_without_a_usable_config_is_refused(tmp_path, change, message):
    """No config used to raise KeyError; a bad one RuntimeError or a traceback."""
    ckpt = fake_checkpoint(tmp_path / "s.pt", stage=2)
    change(ckpt)
    ck.save_checkpoint(tmp_path / "bad.pt", ckpt)
    with pytest.raises(ck.CheckpointError, match=f"bad.pt: {message}"):
        ck.load_checkpoint(tmp_path / "bad.pt")


def test_unreadable_files_are_described_by_what_they_are(tmp_path):
    """'Truncated' only for a file that is cut short; a text file is no checkpoint at all (it
    used to escape as a KeyError)."""
    good = tmp_path / "s.pt"
    fake_checkpoint(good, stage=1)
    cases = {"empty.pt": b"", "cut.pt": good.read_bytes()[:2000], "notes.pt": b"hello world\n"}
    expected = {"empty.pt": r"an empty file \(0 bytes\)",
                "cut.pt": "truncated: a zip archive of 2000 bytes without its end",
                "notes.pt": "not a torch checkpoint"}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ck.CheckpointError, match=f"{name}: {expected[name]}"):
            ck.load_checkpoint(tmp_path / name)


def test_a_whole_file_the_reader_fails_on_is_not_called_truncated(tmp_path, monkeypatch):
    """It used to be 'truncated ... delete it' even when the file was fine."""
    good = tmp_path / "s.pt"
    fake_checkpoint(good, stage=1)

    def failing_reader(*args, **kwargs):
        raise RuntimeError("unsupported storage type")

    monkeypatch.setattr(torch, "load", failing_reader)
    with pytest.raises(ck.CheckpointError, match="s.pt: a complete file that torch.load could "
                                                 "not read .*unsupported storage type"):
        ck.load_checkpoint(good)
    monkeypatch.undo()

    def no_permission(path, mode="r", *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(ck, "open", no_permission, raising=False)
    with pytest.raises(ck.CheckpointError, match=r"s.pt: cannot be read \(Permission denied\); "
                                                 "check its permissions"):
        ck.load_checkpoint(good)


def test_load_predictor_takes_the_alignment_iterations():
    """``udf evaluate --align-iterations K`` reaches the rigid alignment; MotionNet's row stays."""
    once = load_predictor(SHIPPED / "stage3.pt")
    thrice = load_predictor(SHIPPED / "stage3.pt", iterations=3)
    assert (once.iterations, thrice.iterations) == (1, 3)     # the shipped config: the paper's
    data = Kitti2015Eval(SHIPPED.parent / "kitti2015", once.size)
    batch = Kitti2015Eval.collate([data[0]])
    a, b = once.predict(batch), thrice.predict(batch)
    assert torch.equal(a["rigid_ego"].T12, b["rigid_ego"].T12)
    assert not torch.allclose(a["rigid_align"].T12, b["rigid_align"].T12, atol=1e-5)
    with pytest.raises(ValueError, match="iterations must be an integer >= 1, got 0"):
        load_predictor(SHIPPED / "stage3.pt", iterations=0)     # refused at load, not at use


def test_load_predictor_takes_the_region_rule():
    """``udf evaluate --align-selection RULE`` reaches the rigid alignment: another region, the
    same MotionNet row; the CLI offers exactly the rules the alignment has."""
    from udf_lib.alignment import SELECTIONS
    from udf_lib.cli import build_parser

    paper = load_predictor(SHIPPED / "stage3.pt")
    relative = load_predictor(SHIPPED / "stage3.pt", selection="relative")
    assert (paper.selection, relative.selection) == ("paper", "relative")
    data = Kitti2015Eval(SHIPPED.parent / "kitti2015", paper.size)
    batch = Kitti2015Eval.collate([data[0]])
    a, b = paper.predict(batch), relative.predict(batch)
    assert torch.equal(a["rigid_ego"].T12, b["rigid_ego"].T12)
    assert not torch.equal(a["rigid_align"].region, b["rigid_align"].region)
    with pytest.raises(ValueError, match="selection must be one of"):
        load_predictor(SHIPPED / "stage3.pt", selection="nearest")
    action = next(a for a in build_parser()._subparsers._group_actions[0].choices["evaluate"]
                  ._actions if a.dest == "align_selection")
    assert tuple(action.choices) == SELECTIONS
