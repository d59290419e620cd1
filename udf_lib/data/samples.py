"""The shipped rendered world ``data_samples/``: what ships, what is rendered on first use.

The repository holds at most 60 MB of data and checkpoints together; KITTI-like images with
texture and sensor noise are about 100 KB each at 416 x 128. So the evaluation set
``kitti2015/`` ships, and the training drives ``raw/`` and the odometry sequence ``odometry/``
are rendered deterministically on first use, in place, by the commands that need them
(``udf demo``, ``udf train`` with the default data, ``udf samples``, the notebooks), with a
progress bar. Each part is rendered into a temporary folder, verified against
``data_samples/manifest.json`` and only then renamed into place, so a part is either complete
and verified or absent. A rendered part then carries a marker with the size of each of its files
(:func:`udf_lib.folders.mark_complete`), checked with a ``stat`` per file whenever it is used: a
file truncated or removed since is refused.

Verification is by content statistics, not bytes: numpy's transcendental functions differ in
their last bits between CPUs (AVX2, AVX-512), which can move a quantised value by one step
(``tests/data/test_data_samples.py``). Per file the manifest stores, for a PNG or ``.npy`` map, its
shape, dtype, mean, standard deviation and the means of its four quadrants; for a text file the
count, sum and absolute sum of its numbers. A file passes within ``0.5`` units of the stored
value (8-bit levels, 1/64 px of a flow, 1/256 px of a disparity; ``1e-5`` relative for ``.npy``
and ``1e-9`` for text); a different world or frame misses by tens.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Iterator

import cv2
import numpy as np
from tqdm.auto import tqdm

from ..fileio import atomic_write_text
from ..folders import check_complete, mark_complete, read_marker
from . import layouts

__all__ = ["SAMPLES_ROOT", "PARTS", "RAW_SEEDS", "SHIPPED", "ensure_samples", "render_tasks",
           "render_part", "render_estimate", "file_stats", "write_manifest", "verify_part"]

#: the repository's ``data_samples/`` folder (next to the package in an editable install)
SAMPLES_ROOT = Path(__file__).resolve().parents[2] / "data_samples"
#: the eight training drives: drive d is the world of seed RAW_SEEDS[d], 25 frames each
RAW_SEEDS = {1: 0, 2: 3, 3: 4, 4: 5, 5: 6, 6: 7, 7: 8, 8: 9}
SIZE = (416, 128)
PARTS = ("raw", "kitti2015", "odometry")
#: the parts that are in the repository; the others are rendered on first use
SHIPPED = ("kitti2015",)
MANIFEST = "manifest.json"
#: what each part is, for the message printed before it is rendered
DESCRIPTIONS = {"raw": "the 8 training drives of 25 frames, about 42 MB",
                "kitti2015": "the 20 held-out evaluation pairs, about 15 MB",
                "odometry": "the 900-frame odometry sequence, about 190 MB"}
#: CPU seconds to render one frame of a part (measured: raw/ 113 s and odometry/ 423 s on 2
#: cores of an AMD EPYC with other jobs running; the README's figures)
CORE_SECONDS_PER_FRAME = 1.1


def render_tasks(part: str, chunk: int = 30) -> list[tuple[str, dict, int]]:
    """The render calls of a part as ``(layout writer, arguments, frames)`` of at most ``chunk``
    frames each (the README's commands, split with ``only``)."""
    def split(count: int, chunk: int = chunk, **kw) -> list[tuple[str, dict, int]]:
        return [(writer, {**kw, "count": count, "only": list(range(i, min(i + chunk, count)))},
                 min(chunk, count - i)) for i in range(0, count, chunk)]
    if part == "raw":
        writer = "write_raw"
        return [t for drive, seed in RAW_SEEDS.items() for t in split(25, seed=seed,
                                                                       drive=drive)]
    if part == "kitti2015":
        writer = "write_kitti2015"
        return split(20, seed=1, chunk=10)
    if part == "odometry":
        writer = "write_odometry"
        return split(900, seed=2)
    raise ValueError(f"unknown data_samples part {part!r}; parts: {', '.join(PARTS)}")


def _cores() -> int:
    """The CPU cores this process may run on (its affinity where the platform tells it, else
    ``os.cpu_count()``)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def _processes(part: str, workers: int | None) -> int:
    """How many processes :func:`render_part` uses: ``workers`` (default one per available
    core), at most one per task."""
    return max(1, min(workers or _cores(), len(render_tasks(part))))


def render_estimate(part: str, workers: int | None = None) -> float:
    """About how many seconds rendering ``part`` takes on ``workers`` processes (default: one per
    core): its frames times :data:`CORE_SECONDS_PER_FRAME`, shared among the processes."""
    frames = sum(n for *_, n in render_tasks(part))
    return frames * CORE_SECONDS_PER_FRAME / _processes(part, workers)


def _announce(part: str, files: int, workers: int | None) -> str:
    """The line printed before ``part`` is rendered: what, how many files, about how long."""
    seconds = render_estimate(part, workers)
    took = f"{seconds / 60:.0f} min" if seconds >= 90 else f"{seconds:.0f} s"
    cores = _processes(part, workers)
    return (f"udf: rendering data_samples/{part} on first use: {DESCRIPTIONS[part]} ({files} "
            f"files, verified against {MANIFEST}); about {took} on {cores} "
            f"core{'s' if cores > 1 else ''} (longer while other programs run), once")


def _run(writer: str, out: str, kwargs: dict) -> None:
    getattr(layouts, writer)(out, size=SIZE, progress=False, **kwargs)


def render_part(part: str, out: Path, progress: bool = True, workers: int | None = None) -> None:
    """Render one part of ``data_samples/`` into ``out`` (the README's commands), in chunks of
    frames spread over ``workers`` processes (default: one per core; they are started with
    ``spawn``, so a script that calls this needs the ``if __name__ == "__main__":`` guard)."""
    tasks = render_tasks(part)
    workers = _processes(part, workers)
    bar = tqdm(total=sum(n for *_, n in tasks), desc=f"data_samples/{part}", unit="frame",
               disable=not progress, dynamic_ncols=True)
    with bar:
        if workers == 1:
            for writer, kwargs, n in tasks:
                _run(writer, str(out), kwargs)
                bar.update(n)
            return
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            jobs = {pool.submit(_run, writer, str(out), kwargs): n for writer, kwargs, n in tasks}
            for job in as_completed(jobs):
                job.result()
                bar.update(jobs[job])


def _numbers(path: Path) -> np.ndarray:
    out = []
    for token in path.read_text().split():
        try:
            out.append(float(token))
        except ValueError:
            continue
    return np.array(out)


def file_stats(path: Path) -> dict:
    """The statistics the manifest keeps of one file (module docstring)."""
    if path.suffix in (".png", ".npy"):
        a = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.suffix == ".png" \
            else np.load(path)
        if a is None:
            raise ValueError(f"{path}: not a readable PNG")
        x = a.astype(np.float64)
        h, w = x.shape[:2]
        quads = [x[:h // 2, :w // 2], x[:h // 2, w // 2:], x[h // 2:, :w // 2], x[h // 2:, w // 2:]]
        return {"shape": list(a.shape), "dtype": str(a.dtype),
                "stats": [round(float(v), 4) for v in [x.mean(), x.std()]
                          + [q.mean() for q in quads]]}
    v = _numbers(path)
    return {"numbers": [int(v.size), float(v.sum()), float(np.abs(v).sum())]}


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and not p.name.startswith("."))


def write_manifest(root: Path = SAMPLES_ROOT, parts: Iterable[str] = PARTS) -> Path:
    """Write ``root/manifest.json`` from the parts present (a maintainer's command, after
    rendering every part with this code)."""
    manifest = {part: {str(p.relative_to(root / part)): file_stats(p)
                       for p in _files(root / part)} for part in parts}
    path = root / MANIFEST
    atomic_write_text(path, json.dumps(manifest, indent=0, sort_keys=True))
    return path


def _differs(expected: dict, got: dict) -> str | None:
    if "numbers" in expected:
        a, b = np.array(expected["numbers"]), np.array(got.get("numbers", [np.nan] * 3))
        return None if np.allclose(a, b, rtol=1e-9, atol=1e-9) else f"numbers {b} != {a}"
    if expected["shape"] != got.get("shape") or expected["dtype"] != got.get("dtype"):
        return f"shape/dtype {got.get('shape')} {got.get('dtype')} != {expected['shape']} " \
               f"{expected['dtype']}"
    a, b = np.array(expected["stats"]), np.array(got["stats"])
    tol = 1e-5 * np.abs(a) + 1e-4 if expected["dtype"].startswith("float") else 0.5
    return None if np.all(np.abs(a - b) <= tol) else f"statistics {b} != {a}"


def verify_part(folder: Path, expected: dict[str, dict], part: str) -> None:
    """A ValueError naming the first file of ``folder`` that is missing, extra or differs from
    the manifest's ``expected`` entries of ``part``."""
    present = {str(p.relative_to(folder)) for p in _files(folder)}
    missing, extra = sorted(set(expected) - present), sorted(present - set(expected))
    if missing or extra:
        raise ValueError(f"data_samples/{part}: {len(missing)} files missing (first: "
                         f"{missing[:1]}), {len(extra)} unexpected (first: {extra[:1]})")
    for rel, stats in expected.items():
        why = _differs(stats, file_stats(folder / rel))
        if why:
            raise ValueError(f"data_samples/{part}/{rel} differs from the manifest: {why}")


def _marker_info(part: str) -> dict[str, str]:
    """The entries of a rendered part's completeness marker
    (:func:`udf_lib.folders.mark_complete`)."""
    return {"what": "udf samples",
            "redo": f"delete data_samples/{part}: udf renders it again on first use"}


def _check_part(part: str, root: Path, manifest_path: Path) -> None:
    """An existing rendered part, cheaply: every file of the size its marker records (a
    ``stat`` each: a truncated or missing file is refused,
    :func:`udf_lib.folders.check_complete`). A part without a marker (rendered before parts
    were marked) is verified against the manifest once, then marked. The shipped parts (the
    repository's files) and a folder made by hand, without a manifest, are trusted."""
    folder = root / part
    if part in SHIPPED or check_complete(folder) is not None or not manifest_path.is_file():
        return
    with _rendering_lock(manifest_path):
        if read_marker(folder) is None:
            verify_part(folder, json.loads(manifest_path.read_text())[part], part)
            mark_complete(folder, **_marker_info(part))


@contextmanager
def _rendering_lock(manifest_path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``manifest_path`` (POSIX ``flock``; nothing where there is
    none): two processes that need the same missing part (two test runs, a notebook and
    ``udf train``) render it one after the other instead of deleting each other's temporary
    folder as stale."""
    try:
        import fcntl
    except ImportError:   # Windows
        yield
        return
    with open(manifest_path, "rb") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _render_verified(part: str, root: Path, expected: dict, progress: bool,
                     workers: int | None) -> None:
    """Render ``part`` into a temporary folder of ``root`` (stale ones of a killed run removed),
    verify it against ``expected`` and rename it into place."""
    for stale in root.glob(f".{part}.*.tmp"):
        shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{part}.", suffix=".tmp"))
    os.chmod(tmp, 0o755)              # mkdtemp makes it private; data is world-readable
    try:
        render_part(part, tmp, progress=progress, workers=workers)
        verify_part(tmp, expected, part)
        if part not in SHIPPED:         # the shipped ones are the repository's files
            mark_complete(tmp, **_marker_info(part))
        os.replace(tmp, root / part)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def ensure_samples(parts: Iterable[str] = PARTS, root: Path = SAMPLES_ROOT,
                   progress: bool = True, log: Callable[[str], None] = print,
                   workers: int | None = None) -> Path:
    """Make sure the ``parts`` of ``root`` exist: a missing one is rendered into a temporary
    folder, verified against the manifest and renamed into place. Returns ``root``.

    A part that exists is checked against the sizes its marker recorded (:func:`_check_part`;
    ``udf samples --verify`` checks every file's content). Without a manifest
    (a folder made by hand), the parts must exist already. ``workers``: render processes
    (default one per core). Processes that render at the same time wait for each other
    (:func:`_rendering_lock`).
    """
    root = Path(root)
    manifest_path = root / MANIFEST
    for part in parts:
        if part not in PARTS:
            raise ValueError(f"unknown data_samples part {part!r}; parts: {', '.join(PARTS)}")
        if (root / part).is_dir():
            _check_part(part, root, manifest_path)
            continue
        if not manifest_path.is_file():
            raise FileNotFoundError(f"{root / part}: missing, and no {MANIFEST} to render it from")
        with _rendering_lock(manifest_path):
            if (root / part).is_dir():    # rendered by another process while this one waited
                continue
            expected = json.loads(manifest_path.read_text())[part]
            log(_announce(part, len(expected), workers))
            _render_verified(part, root, expected, progress, workers)
    return root
