"""udf_lib.predict and `udf predict` on plain images, stereo pairs and folders of frames
(rendered frames only; real KITTI frames never enter the repository)."""
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from udf_lib.baselines import opencv_flow
from udf_lib.cli import main
from udf_lib.data.kitti import (
    read_disparity_png,
    read_flow_png,
    read_image,
    read_odometry_poses,
    write_calib_cam_to_cam,
    write_flow_png,
    write_odometry_calib,
)
from udf_lib.demo import DATA_SAMPLES
from udf_lib.evaluate import OpenCVPredictor, load_predictor
from udf_lib.predict import (
    OUTPUT_ENTRIES,
    PredictInputError,
    camera_for,
    frame_pairs,
    predict_frames,
)
from udf_lib.viz import flow_to_color

SIZE = (200, 64)     # not the network's 416 x 128: predictions are resized there and back
CHECKPOINT = DATA_SAMPLES / "checkpoints" / "stage3.pt"


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    """Two rendered pairs in the kitti2015 layout at 200 x 64 (images, calibration, GT)."""
    out = tmp_path_factory.mktemp("frames") / "k15"
    assert main(["render", "kitti2015", str(out), "--size", f"{SIZE[0]}x{SIZE[1]}",
                 "--count", "2", "--no-progress"]) == 0
    return out


def _images(root, pair="000000"):
    left = [root / "image_2" / f"{pair}_{t}.png" for t in ("10", "11")]
    right = [root / "image_3" / f"{pair}_{t}.png" for t in ("10", "11")]
    return left, right


def _leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if ".partial-" in p.name]


def test_two_images_give_the_predictors_flow_at_the_image_size(frames, tmp_path, capsys):
    left, _ = _images(frames)
    out = tmp_path / "out"
    assert main(["predict", str(left[0]), str(left[1]), "--method", "dis_fast", "--out",
                 str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "1 pair(s) of 200x64 images" in text and " s per pair)" in text
    assert sorted(p.name for p in out.iterdir()) == ["flow", "flow_color", "flow_legend.png"]
    flow, valid = read_flow_png(out / "flow" / "000000_10.png")
    assert flow.shape == (64, 200, 2) and valid.all()
    rgb = [read_image(p).astype(np.float32) / 255 for p in left]
    direct = opencv_flow(rgb[0], rgb[1], "dis_fast")
    # the KITTI PNG keeps 1/64 px (and DIS may differ in the last float bits between runs)
    assert np.abs(flow - direct).max() <= 1 / 64 + 1e-3
    assert np.abs(direct).max() > 1.0
    colour = cv2.imread(str(out / "flow_color" / "000000_10.png"), cv2.IMREAD_UNCHANGED)
    assert colour.shape == (64, 200, 3) and colour.dtype == np.uint8


def test_stereo_pairs_with_calibration_give_flow_disparity_depth_pose(frames, tmp_path, capsys):
    """The shipped checkpoint on 200 x 64 frames (network 416 x 128): every output at 200 x 64,
    flow and disparity far better than zero, depth = fx b / d of the written disparity, the
    pose's forward motion of the right sign and size."""
    left, right = _images(frames)
    out = tmp_path / "out"
    calib = frames / "calib_cam_to_cam" / "000000.txt"
    assert main(["predict", *map(str, left), "--right", *map(str, right), "--calib", str(calib),
                 "--out", str(out), "--no-progress"]) == 0
    assert "need the camera" not in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_ENTRIES)
    disp, _ = read_disparity_png(out / "disp_0" / "000000_10.png")
    gt_disp, gt_valid = read_disparity_png(frames / "disp_occ_0" / "000000_10.png")
    assert disp.shape == (64, 200)
    assert np.abs(disp - gt_disp)[gt_valid].mean() < 0.5 * gt_disp[gt_valid].mean()
    camera = camera_for(SIZE, calib)
    depth = cv2.imread(str(out / "depth" / "000000_10.png"), cv2.IMREAD_UNCHANGED) / 256.0
    near = (disp > 2.0) & (depth > 0)
    np.testing.assert_allclose(depth[near], camera.fx * camera.baseline / disp[near],
                               rtol=0.01, atol=1 / 256)
    poses = read_odometry_poses(out / "poses.txt")
    gt_T12 = np.loadtxt(frames / "pose" / "000000.txt").reshape(4, 4)
    assert poses.shape == (2, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    # camera-to-world P_1 = T12^-1: the camera moved forward by about the true distance
    forward = np.linalg.inv(gt_T12)[2, 3]
    assert forward > 0.2 and abs(poses[1][2, 3] - forward) < 0.5 * forward
    mask = cv2.imread(str(out / "mask" / "000000_10.png"), cv2.IMREAD_UNCHANGED)
    assert mask.shape == (64, 200) and set(np.unique(mask)) <= {0, 255}


def test_stereo_without_calibration_says_what_depth_needs(frames, tmp_path, capsys):
    left, right = _images(frames)
    out = tmp_path / "out"
    assert main(["predict", *map(str, left), "--right", *map(str, right), "--out", str(out),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "--calib" in text and "--fx" in text and "--baseline" in text
    assert sorted(p.name for p in out.iterdir()) == ["disp_0", "disp_color", "flow",
                                                     "flow_color", "flow_legend.png", "poses.txt"]


def test_one_stereo_pair_gives_disparity_and_depth(frames, tmp_path):
    left, right = _images(frames)
    out = tmp_path / "out"
    assert main(["predict", str(left[0]), "--right", str(right[0]), "--method", "sgbm",
                 "--fx", "100", "--baseline", "0.5", "--out", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["depth", "depth_color", "disp_0",
                                                     "disp_color"]


def test_a_kitti_raw_drive_folder_with_velodyne_and_oxts(tmp_path):
    """A folder of frames: its consecutive pairs; a raw drive's image_02/data and image_03/data
    are found, velodyne_points/ and oxts/ beside them ignored; JPEG frames work too."""
    raw = tmp_path / "raw"
    assert main(["render", "raw", str(raw), "--size", "96x32", "--count", "4",
                 "--no-progress"]) == 0
    drive = raw / "2011_09_26" / "2011_09_26_drive_0001_sync"
    for junk in ("velodyne_points/data/0000000000.bin", "oxts/data/0000000000.txt"):
        (drive / junk).parent.mkdir(parents=True)
        (drive / junk).write_bytes(b"\x00" * 16)
    out = tmp_path / "out"
    assert main(["predict", str(drive), "--method", "dis_fast+bm", "--calib",
                 str(raw / "2011_09_26" / "calib_cam_to_cam.txt"), "--out", str(out),
                 "--no-progress"]) == 0
    assert sorted(p.name for p in (out / "flow").iterdir()) == [f"{i:010d}.png" for i in range(3)]
    assert len(list((out / "depth").iterdir())) == 3
    jpegs = tmp_path / "jpegs"
    jpegs.mkdir()
    for i in range(3):
        image = cv2.imread(str(drive / "image_02" / "data" / f"{i:010d}.png"))
        cv2.imwrite(str(jpegs / f"frame_{i}.jpg"), image)
    grey = cv2.imread(str(jpegs / "frame_2.jpg"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(jpegs / "frame_2.jpg"), grey)      # a grey frame is read as colour
    pairs = frame_pairs([jpegs])
    assert [p.name for p in pairs] == ["frame_0", "frame_1"] and not pairs[0].stereo
    summary = predict_frames(OpenCVPredictor("dis_fast", None), pairs, tmp_path / "out2",
                             progress=False)
    assert summary.pairs == 2 and summary.outputs == ["flow", "flow_color", "flow_legend.png"]
    # one colour scale for the folder, the one the summary states
    note = next(n for n in summary.notes if n.startswith("flow_color/: one colour scale"))
    scale = float(note.split("full colour at ")[1].split(" px")[0])
    for pair in pairs:
        flow, _ = read_flow_png(tmp_path / "out2" / "flow" / f"{pair.name}.png")
        colour = cv2.imread(str(tmp_path / "out2" / "flow_color" / f"{pair.name}.png"))[..., ::-1]
        near = np.abs(colour.astype(int) - flow_to_color(flow, scale)).max(-1) <= 4
        assert near.mean() > 0.98   # (the stated scale is rounded: the rim's pixels may flip)
    legend = cv2.imread(str(tmp_path / "out2" / "flow_legend.png"))
    assert legend.shape == (129, 129, 3) and (legend[64, 64] == 255).all()


def _bad_inputs(frames: Path, bad: Path) -> dict[str, tuple[list[str], str]]:
    """Malformed inputs -> (arguments, the text the one-line error must hold)."""
    left, right = _images(frames)
    bad.mkdir()
    (bad / "truncated.png").write_bytes(left[1].read_bytes()[:400])
    image = cv2.imread(str(left[1]))
    cv2.imwrite(str(bad / "small.png"), cv2.resize(image, (SIZE[0] - 8, SIZE[1])))
    cv2.imwrite(str(bad / "deep.png"), image.astype(np.uint16) * 257)
    text = (frames / "calib_cam_to_cam" / "000000.txt").read_text().splitlines()
    (bad / "calib.txt").write_text("\n".join(l for l in text if not l.startswith("P_rect_03")))
    (bad / "R").mkdir()
    (bad / "R" / "000000_10.png").write_bytes(right[0].read_bytes())
    (bad / "L").mkdir()
    for f in left:
        (bad / "L" / f.name).write_bytes(f.read_bytes())
    l0, l1, r0, r1 = (str(p) for p in (*left, *right))
    return {
        "missing right image": ([str(bad / "L"), "--right", str(bad / "R")],
                                "R/000000_11.png: missing right image"),
        "one right image for two frames": ([l0, l1, "--right", r0], "--right needs two images"),
        "mismatched sizes": ([l0, str(bad / "small.png")], "small.png: 192x64, but"),
        "corrupt PNG": ([l0, str(bad / "truncated.png")], "truncated.png: not a readable"),
        "calibration without P_rect_03": ([l0, l1, "--right", r0, r1, "--calib",
                                           str(bad / "calib.txt")],
                                          "calib.txt: missing key 'P_rect_03'"),
        "16-bit image": ([str(bad / "deep.png"), l1], "deep.png: a 16-bit image"),
        "no such file": ([l0, str(bad / "nothing.png")], "nothing.png: no such file"),
        "fx without baseline": ([l0, l1, "--right", r0, r1, "--fx", "100"],
                                "--fx and --baseline go together"),
    }


def test_malformed_inputs_give_one_line_and_write_nothing(frames, tmp_path, capsys):
    for case, (args, expected) in _bad_inputs(frames, tmp_path / "bad").items():
        out = tmp_path / "out"
        rc = main(["predict", *args, "--method", "dis_fast+bm", "--out", str(out),
                   "--no-progress"])
        err = capsys.readouterr().err.strip()
        assert rc == 2, case
        assert len(err.splitlines()) == 1 and expected in err, (case, err)
        assert not out.exists() and not _leftovers(tmp_path), case


def test_an_error_midway_leaves_no_output(frames, tmp_path, monkeypatch):
    import udf_lib.predict.output as predict_module

    left, _ = _images(frames)
    left2, _ = _images(frames, "000001")
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate([left[0], left[1], left2[0]]):
        (folder / f"f{i}.png").write_bytes(f.read_bytes())
    written = []

    def failing_write(path, flow, valid=None, compression=9):
        if written:
            raise OSError(f"{path}: disk full")
        written.append(path)
        write_flow_png(path, flow, valid, compression)

    monkeypatch.setattr(predict_module, "write_flow_png", failing_write)
    with pytest.raises(OSError, match="disk full"):
        predict_frames(OpenCVPredictor("dis_fast", None), frame_pairs([folder]), tmp_path / "out",
                       progress=False)
    assert len(written) == 1
    assert not (tmp_path / "out").exists() and not _leftovers(tmp_path)


def test_a_used_output_folder_is_refused_or_replaced(frames, tmp_path):
    left, _ = _images(frames)
    out = tmp_path / "out"
    pairs = frame_pairs(left)
    predict_frames(OpenCVPredictor("dis_fast", None), pairs, out, progress=False)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(PredictInputError, match="not empty"):
        predict_frames(OpenCVPredictor("dis_fast", None), pairs, out, progress=False)
    before = (out / "flow" / "000000_10.png").read_bytes()
    predict_frames(OpenCVPredictor("farneback", None), pairs, out, overwrite=True,
                   progress=False)
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "flow" / "000000_10.png").read_bytes() != before
    assert not _leftovers(tmp_path)


def test_camera_from_each_calibration_form(tmp_path):
    K = np.array([[300.0, 0.0, 99.5], [0.0, 300.0, 31.5], [0.0, 0.0, 1.0]])
    write_calib_cam_to_cam(tmp_path / "calib_cam_to_cam.txt", K, 0.54, SIZE)
    write_odometry_calib(tmp_path / "calib.txt", K, 0.54)
    for camera in (camera_for(SIZE, tmp_path / "calib_cam_to_cam.txt"),
                   camera_for(SIZE, tmp_path / "calib.txt"),
                   camera_for(SIZE, fx=300.0, baseline=0.54)):
        np.testing.assert_allclose(camera.K, K, rtol=1e-12)
        assert camera.baseline == pytest.approx(0.54, rel=1e-12)
    assert camera_for(SIZE) is None
    (tmp_path / "other.txt").write_text("S_02: 1 2\n")
    with pytest.raises(PredictInputError, match="not a KITTI calibration file"):
        camera_for(SIZE, tmp_path / "other.txt")
    with pytest.raises(PredictInputError, match="not both"):
        camera_for(SIZE, tmp_path / "calib.txt", fx=300.0, baseline=0.5)
    with pytest.raises(PredictInputError, match="positive"):
        camera_for(SIZE, fx=-1.0, baseline=0.5)
    with pytest.raises(PredictInputError, match=r"calib_cam_to_cam\.txt: a calibration of "
                                                r"200x64 images \(S_rect_02\), but the images "
                                                r"are 400x128"):
        camera_for((400, 128), tmp_path / "calib_cam_to_cam.txt")


def test_shipped_checkpoint_is_the_default(frames, tmp_path, capsys):
    if not CHECKPOINT.is_file():
        pytest.skip(f"{CHECKPOINT}: not shipped in this checkout")
    left, _ = _images(frames)
    assert main(["predict", *map(str, left), "--out", str(tmp_path / "out"),
                 "--no-progress"]) == 0
    assert load_predictor(CHECKPOINT).name in capsys.readouterr().out
    assert os.listdir(tmp_path / "out" / "flow") == ["000000_10.png"]


def test_image_options_are_refused_with_data(frames, tmp_path, capsys):
    assert main(["predict", "--data", str(frames), "--calib", "x.txt", "--out",
                 str(tmp_path / "out"), "--no-progress"]) == 2
    assert "--calib: only for images" in capsys.readouterr().err
    assert main(["predict", "--out", str(tmp_path / "out")]) == 2
    assert "give two images" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_restricting_the_predictor_keeps_its_alignment_rule():
    """Restricted to what the inputs allow, the predictor keeps the checkpoint's region rule and
    the number of alignment passes it was loaded with (the passes were once dropped to 1)."""
    from udf_lib.predict.camera import restrict_predictor
    model = load_predictor(CHECKPOINT, align=True, iterations=3)
    full = restrict_predictor(model, stereo=True, camera=True)
    assert full.align and full.iterations == 3 and full.selection == model.selection
    no_camera = restrict_predictor(model, stereo=True, camera=False)
    assert not no_camera.align and no_camera.iterations == 3
