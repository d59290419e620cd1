"""World mixes (``udf_lib.data.synthetic.mix``, ``udf render raw --worlds MIX --drives N``):
several worlds in one training set, drive d the world ``MIX[d % len(MIX)]`` with seed
``--seed + d``, each drive's world recorded, every bad input one line with nothing written."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from udf_lib.cli import main
from udf_lib.data.synthetic.config import WorldConfig
from udf_lib.data.synthetic.mix import (BUILTIN_MIXES, load_mix, mix_drives, one_world_mix,
                                        overrides_text, parse_mix)
from udf_lib.folders import check_complete

MIX_FILE = """# two worlds and a comment
saturation=0          # grey cameras

  texture_contrast=0.5;saturation=1.3;cruise_speed=1.5,2.8
"""


def one_error_line(capsys) -> str:
    """The captured stderr, checked to be the single line ``udf render: error: ...``."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("udf render: error: "), err
    return lines[0]


def test_a_mix_file_skips_comments_and_blank_lines():
    mix = parse_mix(MIX_FILE, "m.txt")
    assert mix.name == "m.txt" and len(mix) == 2
    assert mix.texts == ("saturation=0", "texture_contrast=0.5;saturation=1.3;cruise_speed=1.5,2.8")
    assert mix.overrides == ({"saturation": 0.0}, {"texture_contrast": 0.5, "saturation": 1.3,
                                                   "cruise_speed": (1.5, 2.8)})


@pytest.mark.parametrize("text, line, why", [
    ("saturation=0\n# fine\ncruise=2\n", 3, "expected NAME=VALUE"),
    ("\n\nsaturation=0;cruise_speed=3,1\n", 3, "cruise_speed: need 0.05 <= low <= high"),
    ("saturation=x # not a number\n", 1, "'x' is not a number"),
    ("shadows=true\nseed=4\n", 2, "expected NAME=VALUE"),        # the seed is --seed's
])
def test_a_bad_line_is_named_by_its_number(text, line, why):
    with pytest.raises(ValueError) as e:
        parse_mix(text, "m.txt")
    assert str(e.value).startswith(f"m.txt line {line}: ") and why in str(e.value)


def test_a_mix_without_worlds_and_an_unknown_name_are_refused(tmp_path):
    with pytest.raises(ValueError, match="no world in the mix"):
        parse_mix("# only a comment\n\n", "empty.txt")
    with pytest.raises(ValueError, match="not a built-in mix .built-in: street_varied, varied"):
        load_mix("no_such_mix")
    with pytest.raises(ValueError, match="a folder, not a mix file"):
        load_mix(str(tmp_path))
    path = tmp_path / "mix.txt"
    path.write_text(MIX_FILE)
    assert load_mix(str(path)).texts == parse_mix(MIX_FILE).texts


def test_the_varied_mix_spans_light_colour_texture_speed_and_the_opt_in_fields():
    mix = load_mix("varied")
    assert 4 <= len(mix) <= 6 and mix.texts == BUILTIN_MIXES["varied"]
    configs = [WorldConfig(**o) for o in mix.overrides]          # every world is valid
    assert {c.saturation for c in configs} >= {0.0, 1.3}
    assert len({c.sun_elevation for c in configs}) >= 3 and len({c.ambient for c in configs}) >= 3
    assert len({c.exposure for c in configs}) >= 3
    assert len({c.texture_contrast for c in configs}) >= 3
    assert len({c.cruise_speed for c in configs}) >= 3
    assert len({c.traffic_spacing for c in configs}) >= 3
    assert any(c.street_furniture > 0 for c in configs)
    assert any(c.pair_exposure_jitter > 0 for c in configs)


def test_drive_d_is_world_d_mod_len_with_seed_plus_d():
    mix = parse_mix("saturation=0\nsaturation=0.5\nsaturation=1.3\n")
    drives = mix_drives(mix, 7, seed=40, first_drive=3)
    assert [d.index for d in drives] == list(range(7))
    assert [d.world for d in drives] == [0, 1, 2, 0, 1, 2, 0]
    assert [d.seed for d in drives] == [40 + d for d in range(7)]
    assert [d.drive for d in drives] == [3 + d for d in range(7)]
    assert [d.overrides["saturation"] for d in drives] == [0.0, 0.5, 1.3, 0.0, 0.5, 1.3, 0.0]
    assert drives[4].text == "saturation=0.5"
    for bad in (0, -1):
        with pytest.raises(ValueError, match="--drives must be a whole number >= 1"):
            mix_drives(mix, bad, seed=0)
    with pytest.raises(ValueError, match="different stereo baselines"):
        mix_drives(parse_mix("baseline=0.54\nbaseline=0.3\n"), 2, seed=0)
    assert len(mix_drives(parse_mix("baseline=0.54\nbaseline=0.3\n"), 1, seed=0)) == 1


def test_one_world_mix_round_trips_its_overrides():
    overrides = {"cruise_speed": (1.0, 2.0), "shadows": False, "saturation": 0.0}
    mix = one_world_mix(overrides)
    assert len(mix) == 1 and parse_mix(mix.texts[0]).overrides[0] == overrides
    assert overrides_text({}) == "" and one_world_mix().overrides == ({},)


def _images(drive: Path) -> list[np.ndarray]:
    return [cv2.imread(str(p)) for cam in ("image_02", "image_03")
            for p in sorted((drive / cam / "data").glob("*.png"))]


def test_a_tiny_mix_render_gives_each_drive_its_world_and_records_it(tmp_path, capsys):
    """2 drives, 3 frames at 64x32: drive 1 grey cameras (R = G = B in every image), drive 2
    oversaturated; OUT/worlds.json, OUT's marker and each drive's marker name the world."""
    mix = tmp_path / "mix.txt"
    mix.write_text(MIX_FILE)
    out = tmp_path / "raw"
    assert main(["render", "raw", str(out), "--worlds", str(mix), "--drives", "2", "--count",
                 "3", "--size", "64x32", "--seed", "7", "--no-progress"]) == 0
    drives = sorted((out / "2011_09_26").glob("*_drive_*_sync"))
    assert [d.name for d in drives] == ["2011_09_26_drive_0001_sync",
                                        "2011_09_26_drive_0002_sync"]
    grey, vivid = (_images(d) for d in drives)
    assert len(grey) == len(vivid) == 6
    for img in grey:
        assert img.shape == (32, 64, 3)
        assert np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 1], img[..., 2])
    spread = np.mean([(img.max(-1).astype(int) - img.min(-1)).mean() for img in vivid])
    assert spread > 5.0                                          # 8-bit levels: colourful
    record = json.loads((out / "worlds.json").read_text())
    assert [(d["drive"], d["seed"], d["world"], d["text"]) for d in record["drives"]] == [
        ("2011_09_26_drive_0001_sync", 7, 0, "saturation=0"),
        ("2011_09_26_drive_0002_sync", 8, 1,
         "texture_contrast=0.5;saturation=1.3;cruise_speed=1.5,2.8")]
    assert record["drives"][1]["overrides"]["cruise_speed"] == [1.5, 2.8]
    marker = check_complete(out)                                 # complete, every file as written
    assert marker["drives"] == record["drives"] and "worlds.json" in marker["files"]
    assert any(f.startswith("2011_09_26/2011_09_26_drive_0002_sync/image_03/")
               for f in marker["files"])
    for drive, entry in zip(drives, record["drives"]):
        own = check_complete(drive)
        assert (own["seed"], own["world"], own["count"]) == (entry["seed"], entry["text"], 3)
    # the same render again is refused, --overwrite replaces it
    assert main(["render", "raw", str(out), "--worlds", str(mix), "--drives", "2", "--count",
                 "3", "--size", "64x32", "--no-progress"]) == 2
    assert "holds the outputs of an earlier run" in one_error_line(capsys)
    assert main(["render", "raw", str(out), "--worlds", "varied", "--drives", "1", "--count",
                 "2", "--size", "64x32", "--overwrite", "--no-progress"]) == 0
    record = json.loads((out / "worlds.json").read_text())
    assert [(d["seed"], d["text"]) for d in record["drives"]] == \
        [(0, BUILTIN_MIXES["varied"][0])]


def test_drives_without_worlds_render_the_one_world(tmp_path):
    out = tmp_path / "raw"
    assert main(["render", "raw", str(out), "--drives", "2", "--count", "2", "--size", "64x32",
                 "--world", "saturation=0", "--no-progress"]) == 0
    record = json.loads((out / "worlds.json").read_text())
    assert [(d["seed"], d["overrides"]) for d in record["drives"]] == \
        [(0, {"saturation": 0.0}), (1, {"saturation": 0.0})]
    for drive in sorted((out / "2011_09_26").glob("*_drive_*_sync")):
        img = _images(drive)[0]
        assert np.array_equal(img[..., 0], img[..., 2])


@pytest.mark.parametrize("more, message", [
    (["--worlds", "no_such_mix"], "--worlds: no_such_mix: no such file, and not a built-in mix"),
    (["--worlds", "BAD"], "--worlds: BAD line 3: world override 'cruise=2'"),
    (["--worlds", "varied", "--drives", "0"], "--drives: must be between 1 and"),
    (["--worlds", "varied", "--world", "saturation=0"], "--world goes without it"),
    (["--worlds", "varied", "--only", "1"], "--only re-renders some frames of one drive"),
    (["--worlds", "varied", "--drives", "3", "--drive", "9998"], "drive numbers 9998..10000"),
])
def test_every_bad_mix_input_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch,
                                                             more, message):
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad.txt"
    bad.write_text("saturation=0\n# fine\ncruise=2\n")
    more = [str(bad) if m == "BAD" else m for m in more]
    message = message.replace("BAD", str(bad))
    try:
        code = main(["render", "raw", "out", "--count", "2", "--size", "64x32",
                     "--no-progress", *more])
    except SystemExit as e:                       # argparse's refusal of an argument
        code = e.code
    assert code == 2
    assert message in one_error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.txt"]


def test_worlds_go_with_raw_only(tmp_path, capsys):
    assert main(["render", "kitti2015", str(tmp_path / "k"), "--worlds", "varied",
                 "--no-progress"]) == 2
    assert "--worlds and --drives render KITTI raw drives, not kitti2015" in \
        one_error_line(capsys)
    assert not (tmp_path / "k").exists()


def test_a_render_that_fails_mid_mix_leaves_no_drive_behind(tmp_path, capsys, monkeypatch):
    """A full disk at the second drive: the first drive, the record and the markers go again,
    so running it again needs no --overwrite."""
    import errno

    from udf_lib.data import layouts

    write_raw = layouts.write_raw

    def failing(out, drive=1, **kw):
        if drive == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(out))
        return write_raw(out, drive=drive, **kw)

    monkeypatch.setattr(layouts, "write_raw", failing)
    out = tmp_path / "raw"
    argv = ["render", "raw", str(out), "--worlds", "varied", "--drives", "2", "--count", "2",
            "--size", "64x32", "--no-progress"]
    assert main(argv) == 2
    assert "No space left on device" in one_error_line(capsys)
    assert [p for p in out.rglob("*") if p.is_file()] == []
    monkeypatch.setattr(layouts, "write_raw", write_raw)
    assert main(argv) == 0 and check_complete(out)["complete"]


def test_the_benchmark_hides_worlds_that_are_not_in_the_mix():
    """benchmarks/world_mix.py: its hidden worlds are none of the mix's, their seeds none of
    the training drives', and a table cell shows D1-all only where asked."""
    import importlib.util

    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("world_mix_bench",
                                                  root / "benchmarks" / "world_mix.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    mix = load_mix("varied")
    for text, seed in bench.HIDDEN.values():
        assert parse_mix(text).overrides[0] not in mix.overrides
        assert not bench.TRAIN_SEED <= seed < bench.TRAIN_SEED + 100
    result = {"flow.epe_noc": 1.234, "flow.epe_all": 5.0, "flow.fl_all": 0.25,
              "disp.d1_all": 0.1}
    assert bench._cell(result, False) == "1.23 / 5.00 / 25.0 %"
    assert bench._cell(result, True) == "1.23 / 5.00 / 25.0 % / 10.0 %"
    assert bench._cell(None, True) == "–"
    mean = bench._mean([result, {**result, "flow.epe_noc": 3.234, "disp.d1_all": 0.3}])
    assert mean["flow.epe_noc"] == pytest.approx(2.234) and mean["disp.d1_all"] == 0.2


def test_street_varied_is_varied_on_top_of_the_street_look():
    from udf_lib.data.synthetic import STREET_WORLD

    street, varied = load_mix("street_varied"), load_mix("varied")
    assert len(street) == len(varied)
    for mine, plain in zip(street.overrides, varied.overrides):
        assert mine == {**STREET_WORLD, **plain}
