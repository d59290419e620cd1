"""``udf render`` and ``udf samples``: the rendered world in KITTI's layouts."""
from __future__ import annotations

import argparse

from .args import (MAX_SEED, int_range, parse_indices, parse_mix, parse_size,
                   parse_world)


def _raw_calib(drive_dirs: list, size: tuple[int, int]) -> list:
    """The date's shared ``calib_cam_to_cam.txt`` where the render owns it (no drive but
    ``drive_dirs`` uses it: written, and removed again if the render fails), else ``[]``
    after checking that it is for this ``size``."""
    from ..data.kitti import read_calib_cam_to_cam
    from ..folders import FolderError

    calib = drive_dirs[0].parent / "calib_cam_to_cam.txt"
    others = [d for d in calib.parent.glob("*_drive_*_sync") if d not in drive_dirs]
    if not others:
        return [calib]
    if calib.is_file() and read_calib_cam_to_cam(calib).size != tuple(size):
        w, h = read_calib_cam_to_cam(calib).size or ("?", "?")
        raise FolderError(f"{calib}: the calibration of {len(others)} other drive(s), for "
                          f"{w}x{h} images; render this drive at --size {w}x{h} or into "
                          f"another folder")
    return []


def _render_owned(args: argparse.Namespace) -> list:
    """What the render writes in its OUT (udf_lib.data.layouts.owned_paths), OUT checked
    writable. A raw date's calib_cam_to_cam.txt, shared by its drives, is the render's own
    while no other drive uses it, and must be for this --size while others do."""
    from ..data import layouts
    from ..folders import check_output_folder

    out = check_output_folder(args.out, "OUT")
    owned = layouts.owned_paths(args.layout, out, args.drive, args.sequence)
    if args.layout == "raw":
        owned += _raw_calib(owned[:1], args.size)
    return owned


def _cmd_render(args: argparse.Namespace) -> int:
    """Render under udf_lib.folders.writing: OUT locked, what the layout writes there free (or
    cleared with --overwrite), marked complete at the end (raw: the drive folder; odometry: the
    sequence folder; kitti2015 / kitti2012: OUT), removed again if the render fails."""
    from ..data import layouts
    from ..folders import writing

    if args.worlds is not None or args.drives is not None:
        return _cmd_render_mix(args)
    defaults = {"raw": (0, 200), "kitti2015": (1, 20), "kitti2012": (1, 20),
                "odometry": (2, 1000)}[args.layout]
    seed = defaults[0] if args.seed is None else args.seed
    count = defaults[1] if args.count is None else args.count
    if args.only is not None and max(args.only) >= count:
        raise ValueError(f"--only: indices must lie in [0, {count - 1}] for --count {count}, got "
                         f"{max(args.only)}")
    owned = _render_owned(args)
    marker_at = args.out if args.layout.startswith("kitti") else owned[0]
    common = dict(seed=seed, count=count, size=args.size, only=args.only,
                  progress=not args.no_progress, world=args.world)
    with writing(args.out, owned, f"udf render {args.layout}", args.overwrite, marker_at,
                 layout=args.layout, seed=seed, count=count, size=list(args.size)):
        if args.layout == "raw":
            out = layouts.write_raw(args.out, drive=args.drive, **common)
        elif args.layout == "kitti2015":
            out = layouts.write_kitti2015(args.out, **common)
        elif args.layout == "kitti2012":
            out = layouts.write_kitti2012(args.out, **common)
        else:
            out = layouts.write_odometry(args.out, sequence=args.sequence, **common)
    print(f"udf render {args.layout}: wrote {out}")
    return 0


#: The record of a mix render's worlds, one entry per drive, in its OUT.
WORLDS_RECORD = "worlds.json"


def _mix_plan(args: argparse.Namespace) -> tuple:
    """``(mix, drives, owned)`` of ``udf render raw --worlds / --drives``, every input checked
    before anything is written (:mod:`udf_lib.data.synthetic.mix`)."""
    from ..data import layouts
    from ..data.synthetic.mix import mix_drives, one_world_mix
    from ..folders import FolderError, check_output_folder, read_marker

    if args.layout != "raw":
        raise ValueError(f"--worlds and --drives render KITTI raw drives, not {args.layout}; "
                         f"use `udf render raw OUT --worlds MIX --drives N`")
    if args.only is not None:
        raise ValueError("--only re-renders some frames of one drive; it does not go with "
                         "--worlds / --drives")
    if args.worlds is not None and args.world is not None:
        raise ValueError("--worlds gives each drive its world; --world goes without it (or put "
                         "the overrides on the lines of a mix file)")
    mix = args.worlds if args.worlds is not None else one_world_mix(args.world)
    seed = 0 if args.seed is None else args.seed
    drives = mix_drives(mix, 1 if args.drives is None else args.drives, seed, args.drive)
    out = check_output_folder(args.out, "OUT")
    marker = read_marker(out)
    if marker is not None and marker.get("written_by") != MIX_COMMAND:
        raise FolderError(f"{out}: a folder that {marker.get('written_by', 'udf')} wrote; "
                          f"render the mix into another folder")
    dirs = [layouts.owned_paths("raw", out, d.drive)[0] for d in drives]
    return mix, drives, dirs + _raw_calib(dirs, args.size) + [out / WORLDS_RECORD]


#: What a mix render's markers name as their writer.
MIX_COMMAND = "udf render raw --worlds"


def _cmd_render_mix(args: argparse.Namespace) -> int:
    """``udf render raw OUT --worlds MIX --drives N``: drive ``d`` the world ``MIX[d %
    len(MIX)]``, seed ``--seed + d``, number ``--drive + d``, under udf_lib.folders.writing
    with OUT's marker (and ``OUT/worlds.json``) recording each drive's world, and each drive
    folder marked complete with its own seed and world as ``udf render raw`` marks it."""
    import json

    from ..data import layouts
    from ..fileio import atomic_write_text
    from ..folders import mark_complete, mark_incomplete, writing

    mix, drives, owned = _mix_plan(args)
    count = 200 if args.count is None else args.count
    record = [{"drive": owned[i].name, "index": d.index, "seed": d.seed, "world": d.world,
               "text": d.text, "overrides": d.overrides} for i, d in enumerate(drives)]
    info = dict(layout="raw", mix=mix.name, count=count, size=list(args.size))
    with writing(args.out, owned, MIX_COMMAND, args.overwrite, args.out, **info,
                 drives=record):
        for d, entry in zip(drives, record):
            own = dict(layout="raw", seed=d.seed, count=count, size=list(args.size),
                       world=d.text, overrides=d.overrides, mix=mix.name)
            folder = owned[d.index]
            mark_incomplete(folder, MIX_COMMAND, **own)
            layouts.write_raw(args.out, seed=d.seed, count=count, size=args.size,
                              drive=d.drive, progress=not args.no_progress, world=d.overrides)
            mark_complete(folder, MIX_COMMAND, **own)
            print(f"udf render raw: drive {d.drive:04d}: seed {d.seed}, world {d.world} "
                  f"({d.text or 'the defaults'})", flush=True)
        atomic_write_text(owned[-1], json.dumps({**info, "drives": record}, indent=1) + "\n")
    print(f"udf render raw: wrote {len(drives)} drive(s) of {len(mix)} world(s) of "
          f"{mix.name} into {args.out} (each drive's world: {owned[-1]})")
    return 0


def add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="render the synthetic world in a KITTI layout",
                       description="Render the procedural stereo world (udf_lib.data.synthetic) in "
                                   "KITTI's raw, 2015 scene-flow, 2012 stereo/flow or odometry "
                                   "layout.")
    p.add_argument("layout", choices=["raw", "kitti2015", "kitti2012", "odometry"])
    p.add_argument("out", help="output folder")
    p.add_argument("--size", type=parse_size, default=(416, 128), help="WxH (default 416x128)")
    p.add_argument("--seed", type=int_range(0, MAX_SEED), default=None,
                   help="world seed (default: raw 0, kitti2015 and kitti2012 1, odometry 2)")
    p.add_argument("--count", type=int_range(1, 100_000), default=None,
                   help="frames (raw, odometry) or pairs (kitti2015, kitti2012); default 200 / "
                        "20 / 1000")
    p.add_argument("--only", type=parse_indices, default=None,
                   help="render only these frame / pair indices, e.g. 0,5,9 (others skipped)")
    p.add_argument("--drive", type=int_range(0, 9999), default=1,
                   help="raw: drive number (default 1)")
    p.add_argument("--sequence", type=int_range(0, 99), default=0,
                   help="odometry: sequence number (default 0)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace what this layout (and drive / sequence) already holds in OUT "
                        "(without it a used one is refused; other contents stay)")
    p.add_argument("--world", type=parse_world, default=None, metavar="NAME=VALUE;...",
                   help="WorldConfig overrides, e.g. 'cruise_speed=1.5,2.8;texture_contrast=1.0' "
                        "(ranges as lo,hi; default: the KITTI-like defaults)")
    p.add_argument("--worlds", type=parse_mix, default=None, metavar="MIX",
                   help="raw: a world mix, drive d of --drives rendered with the mix's world "
                        "d %% len(MIX) and seed --seed + d (numbered from --drive): a built-in "
                        "mix (varied) or a file of one --world text per line ('#' comments); "
                        "OUT/worlds.json records each drive's world")
    p.add_argument("--drives", type=int_range(1, 10000), default=None, metavar="N",
                   help="raw: render N drives (default 1) numbered from --drive, seeds --seed "
                        "+ d; with --worlds each its world of the mix, without it every one "
                        "the --world")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_render)


def _cmd_samples(args: argparse.Namespace) -> int:
    import json

    from ..data import samples

    root = samples.SAMPLES_ROOT
    if args.write_manifest:
        print(f"udf samples: wrote {samples.write_manifest(root)}")
        return 0
    samples.ensure_samples(samples.PARTS, root, progress=not args.no_progress)
    if args.verify:
        manifest = json.loads((root / samples.MANIFEST).read_text())
        for part in samples.PARTS:
            samples.verify_part(root / part, manifest[part], part)
            print(f"udf samples: data_samples/{part} verified ({len(manifest[part])} files)")
    print(f"udf samples: {root} holds {', '.join(samples.PARTS)}")
    return 0


def add_samples(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("samples", help="render the parts of data_samples/ not in the repository",
                       description="data_samples/ ships the evaluation set; the training drives "
                                   "(raw/) and the odometry sequence are rendered on first use "
                                   "(by this command, udf demo, udf train and the notebooks), "
                                   "verified against data_samples/manifest.json.")
    p.add_argument("--verify", action="store_true",
                   help="also check every file of every part against the manifest")
    p.add_argument("--write-manifest", action="store_true",
                   help="maintainers: write the manifest from the parts present")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_samples)
