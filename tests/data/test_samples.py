"""udf_lib.data.samples: parts rendered on first use, verified, never half-written."""
from __future__ import annotations

import json

import pytest

from udf_lib.data import samples


@pytest.fixture()
def tiny(monkeypatch):
    """A two-pair kitti2015 part at 64 x 32 instead of the real recipes (seconds, not minutes)."""
    monkeypatch.setattr(samples, "SIZE", (64, 32))
    monkeypatch.setattr(samples, "render_tasks", lambda part, chunk=30: [
        ("write_kitti2015", {"seed": 1, "count": 2, "only": [0]}, 1),
        ("write_kitti2015", {"seed": 1, "count": 2, "only": [1]}, 1)])


def _manifest(tmp_path, tiny_root):
    samples.render_part("kitti2015", tiny_root / "kitti2015", progress=False, workers=1)
    samples.write_manifest(tiny_root, parts=("kitti2015",))
    return json.loads((tiny_root / samples.MANIFEST).read_text())


def test_render_on_first_use_verify_and_keep(tmp_path, tiny):
    ref = tmp_path / "ref"
    manifest = _manifest(tmp_path, ref)
    assert len(manifest["kitti2015"]) == 2 * 12
    root = tmp_path / "fresh"
    root.mkdir()
    (root / samples.MANIFEST).write_text(json.dumps(manifest))
    logs = []
    samples.ensure_samples(("kitti2015",), root, progress=False, log=logs.append, workers=1)
    samples.verify_part(root / "kitti2015", manifest["kitti2015"], "kitti2015")
    assert logs and "first use" in logs[0]
    assert [p.name for p in root.iterdir() if p.name.startswith(".")] == []
    logs.clear()                                    # a part that exists is not rendered again
    samples.ensure_samples(("kitti2015",), root, progress=False, log=logs.append, workers=1)
    assert logs == []


def test_a_render_that_differs_is_refused_and_leaves_nothing(tmp_path, tiny):
    manifest = _manifest(tmp_path, tmp_path / "ref")
    key = next(k for k in manifest["kitti2015"] if k.startswith("image_2/"))
    manifest["kitti2015"][key]["stats"][0] += 3.0        # as if another world were rendered
    root = tmp_path / "fresh"
    root.mkdir()
    (root / samples.MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=f"kitti2015/{key} differs from the manifest"):
        samples.ensure_samples(("kitti2015",), root, progress=False, log=lambda m: None,
                               workers=1)
    assert sorted(p.name for p in root.iterdir()) == [samples.MANIFEST]


def test_missing_and_extra_files_are_named(tmp_path, tiny):
    manifest = _manifest(tmp_path, tmp_path / "ref")["kitti2015"]
    folder = tmp_path / "ref" / "kitti2015"
    (folder / "extra.txt").write_text("1 2 3\n")
    with pytest.raises(ValueError, match="1 unexpected"):
        samples.verify_part(folder, manifest, "kitti2015")
    (folder / "extra.txt").unlink()
    (folder / "pose" / "000001.txt").unlink()
    with pytest.raises(ValueError, match="1 files missing"):
        samples.verify_part(folder, manifest, "kitti2015")


def test_no_manifest_no_render(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest"):
        samples.ensure_samples(("raw",), tmp_path, progress=False)
    with pytest.raises(ValueError, match="unknown data_samples part"):
        samples.ensure_samples(("nope",), tmp_path, progress=False)


def test_two_processes_needing_one_part_render_it_once(tmp_path, tiny, monkeypatch):
    """Two callers at once (two test runs, a notebook and `udf train`): the second waits for the
    first and finds the part, instead of deleting its temporary folder as stale."""
    import threading
    import time

    manifest = _manifest(tmp_path, tmp_path / "ref")
    root = tmp_path / "fresh"
    root.mkdir()
    (root / samples.MANIFEST).write_text(json.dumps(manifest))
    real, running, renders = samples.render_part, [], []

    def slow_render(part, out, progress=True, workers=None):
        running.append(out)
        renders.append(len(running))            # how many renders run at this moment
        time.sleep(0.5)                         # the other caller arrives meanwhile
        real(part, out, progress=progress, workers=workers)
        running.remove(out)

    monkeypatch.setattr(samples, "render_part", slow_render)
    calls = [threading.Thread(target=samples.ensure_samples, args=(("kitti2015",), root),
                              kwargs={"progress": False, "log": lambda m: None, "workers": 1})
             for _ in range(2)]
    for t in calls:
        t.start()
    for t in calls:
        t.join()
    assert renders == [1]
    samples.verify_part(root / "kitti2015", manifest["kitti2015"], "kitti2015")


def test_a_rendered_part_damaged_since_is_refused_at_a_stat_per_file(tmp_path, tiny):
    """A rendered part carries its files' sizes: a PNG truncated since it was rendered is
    refused on the next use without decoding anything; a part rendered before parts were
    marked is verified against the manifest once (the truncated file is refused), then
    marked."""
    from udf_lib.folders import MARKER, FolderError

    root = tmp_path / "root"
    samples.render_part("raw", root / "raw", progress=False, workers=1)
    samples.write_manifest(root, parts=("raw",))
    png = sorted((root / "raw" / "image_2").glob("*.png"))[0]
    whole = png.read_bytes()
    png.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(ValueError, match=f"{png}: not a readable PNG"):   # unmarked: verified
        samples.ensure_samples(("raw",), root, progress=False, log=lambda m: None)
    assert not (root / "raw" / MARKER).exists()
    png.write_bytes(whole)
    samples.ensure_samples(("raw",), root, progress=False, log=lambda m: None)
    assert (root / "raw" / MARKER).is_file()
    png.write_bytes(whole[:-100])
    with pytest.raises(FolderError, match=rf"{png}: {len(whole) - 100} bytes, not the "
                                          rf"{len(whole)} that udf samples wrote: damaged .*"
                                          rf"delete data_samples/raw"):
        samples.ensure_samples(("raw",), root, progress=False, log=lambda m: None)
